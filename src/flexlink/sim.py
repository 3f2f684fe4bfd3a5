"""Batch closed loop without ROS: the plant, ESO, law and trajectory objects that the nodes use, in one loop.

One control period of h seconds (default 1 ms, the paper's and the rig's rate):

    y_k      = Q(q_r(t_k) + noise)                   encoder reading (Q: rounding to the encoder's step)
    est_k    = ESO.update(y_k, tau_{k-1}, q_k, dq_k) current-observer form, fed the applied torque (and,
                                                     with observer_modes, the modes' measured state)
    ref_k    = trajectory.sample(t_k)
    tau_k    = law.compute(ref_k, est_k, q_k, dq_k)  saturated; q_k = [y_k, q_f], what joint_states carries
    x_{k+1}  = plant.advance(tau_k, d_k)             torque held over the period, d_k = sigma_d randn

The parameters of one run are validated in one place (:class:`RunConfig`), so `flexlink simulate`, the
benchmarks and the tests refuse the same bad values with the same messages.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from flexlink import metrics
from flexlink.control import ESO, ESO_PARAMS, make_law
from flexlink.control.eso import modal_pull
from flexlink.control.laws import CORE_NAMES, LAW_NAMES, LAW_PARAMS, b_hat, check_law_params, public_name
from flexlink.control.presets import PRESETS
from flexlink.control.state_observer import StateObserver
from flexlink.errors import ModelError, ParameterError
from flexlink.model.arm import ARM_PARAMS, ArmModel, ArmParameters, model_params
from flexlink.model.plant import Plant
from flexlink.params import ParamSpec, validate
from flexlink.trajectory import TRAJECTORY_PARAMS, make_trajectory

SIM_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("duration", 10.0, "simulated time", "s", low=0.0, low_open=True),
    ParamSpec("h", 1e-3, "control period", "s", low=1e-5, high=0.1),
    ParamSpec(
        "substeps", 0, "RK4 sub-steps per period (0: automatic, omega_max dt <= 0.05)", low=0, high=1000
    ),
    ParamSpec(
        "disturbance_std",
        0.0,
        "standard deviation of the random hub torque disturbance, held over each period (the paper's randn)",
        "N m",
        low=0.0,
    ),
    ParamSpec("noise_std", 0.0, "standard deviation of the hub angle measurement noise", "rad", low=0.0),
    ParamSpec("encoder_counts", 0, "hub encoder resolution: the measured hub angle (noise included) is "
              "rounded to a multiple of 2 pi / encoder_counts (0: not quantised; the SRV02 has 4096)", low=0),
    ParamSpec("seed", 0, "seed of the disturbance and noise generator", low=0),
    ParamSpec("payload_time", 0.0, "time of a payload change (0: none)", "s", low=0.0),
    ParamSpec("payload_Mc", 0.3, "payload mass after the change", "kg", low=0.0),
)
LAWS = LAW_NAMES


def hub_measurement(q_r: float, noise: float, encoder_counts: int) -> float:
    """The measured hub angle: q_r plus noise, rounded to the encoder's step 2 pi / encoder_counts (the
    nearest count, i.e. a centred quantiser: RMS error step / sqrt(12) = 0.44 mrad for 4096 counts)."""
    y = q_r + noise
    if encoder_counts:
        step = 2.0 * math.pi / encoder_counts
        y = round(y / step) * step
    return y


MODEL_PARAMS = model_params("laws' and observers'")  # default: the plant's arm (RunConfig.believed)
_MODEL = {s.name: s for s in MODEL_PARAMS}
_MODES = next(s.default for s in ARM_PARAMS if s.name == "modes")


@dataclass(frozen=True)
class RunConfig:
    """Everything one closed-loop run needs, validated. Build it with :meth:`from_values`."""

    law: str
    arm: ArmParameters
    law_params: dict[str, Any]
    eso: dict[str, Any]
    trajectory: dict[str, Any]
    sim: dict[str, Any]
    preset: str = "default"
    model: dict[str, Any] = field(default_factory=dict)  # model.* given: the laws' and observers' arm

    @property
    def believed(self) -> ArmParameters:
        """The arm the laws and observers believe: the plant's ``arm`` with the ``model.*`` given (a true arm
        that is not the model: issue 19's model error)."""
        return self.arm.replace(**{k.removeprefix("model."): v for k, v in self.model.items()})

    def belief(self, plant_model: ArmModel) -> ArmModel:
        """The laws' and observers' ArmModel: ``plant_model`` itself without ``model.*``; else the believed
        arm in the plant's mode basis (same coordinates, other parameters)."""
        return plant_model if not self.model else ArmModel(self.believed, basis=self.arm)

    @classmethod
    def from_values(cls, law: str = "robust_adrc", preset: str = "default", /, **values: Any) -> RunConfig:
        """Route NAME=VALUE pairs to the arm, ESO, law, trajectory and run parameters and validate them.

        Law parameters start from the named preset; a name that no group knows is refused. A law
        parameter goes by its public name (``lambda``) or the core's keyword (``lam``).
        """
        for name in ("law", "preset"):
            if name in values:
                raise ParameterError(f"{name}={values[name]!r}: the {name} is not a parameter; choose it "
                                     f"with --{name} {values[name]} (flexlink simulate, stability)")
        values = {CORE_NAMES.get(k, k): v for k, v in values.items()}
        if law not in LAW_PARAMS:
            raise ParameterError(f"law: unknown law {law!r}; known: {', '.join(LAWS)}")
        if preset not in PRESETS:
            raise ParameterError(f"preset: {preset!r} is not one of {', '.join(PRESETS)}")
        groups: dict[str, tuple[ParamSpec, ...]] = {
            "law": LAW_PARAMS[law],
            "eso": ESO_PARAMS,
            "arm": ARM_PARAMS,
            "trajectory": TRAJECTORY_PARAMS,
            "sim": SIM_PARAMS,
            "model": MODEL_PARAMS,
        }
        names = {g: {s.name for s in specs} for g, specs in groups.items()}
        base = PRESETS[preset]
        chosen: dict[str, dict[str, Any]] = {
            "law": {k: v for k, v in base.items() if k in names["law"]},
            "eso": {k: v for k, v in base.items() if k in names["eso"]},
        }
        for g in ("arm", "trajectory", "sim", "model"):
            chosen[g] = {}
        for name, value in values.items():
            owners = [g for g in groups if name in names[g]]
            if not owners:
                known = sorted(public_name(n) for n in set().union(*names.values()))
                raise ParameterError(f"unknown parameter {name!r} for law {law}; known: {', '.join(known)}")
            for g in owners:  # b0 is shared by the ESO and LADRC, and means the same in both
                chosen[g][name] = value
        if law == "robust_adrc" and "b0" not in values:
            # the observer uses the nominal gain b_hat = sqrt(b_min b_max) of eq. (23) (corrected eq. 15)
            p = check_law_params(law, chosen["law"])
            chosen["eso"]["b0"] = b_hat(p["b_min"], p["b_max"])
        law_params = check_law_params(law, chosen["law"])
        model = {k: _MODEL[k].check(v) for k, v in chosen["model"].items()}
        if model.get("model.modes", None) not in (None, chosen["arm"].get("modes", _MODES)):
            raise ParameterError("model.modes: the model's coordinates are the plant's; set modes instead")
        config = cls(
            law=law,
            arm=ArmParameters.from_values(**chosen["arm"]),
            law_params=law_params,
            eso=validate(groups["eso"], chosen["eso"]),
            trajectory=validate(groups["trajectory"], chosen["trajectory"]),
            sim=validate(groups["sim"], chosen["sim"]),
            preset=preset,
            model=model,
        )
        if model:
            try:
                config.belief(ArmModel(config.arm))
            except ModelError as err:  # the model's modes must be the plant's coordinates
                raise ParameterError(f"model.*: {err} (model.L, model.modes: the plant's L, modes)") from err
        return config


@dataclass
class SimResult:
    """Sampled signals of one run; arrays have one row per control period (t_k = k h)."""

    config: RunConfig
    t: NDArray[np.float64]
    q: NDArray[np.float64]  # (N, n) generalised coordinates
    dq: NDArray[np.float64]
    ref: NDArray[np.float64]  # (N, 3) desired position, velocity, acceleration
    est: NDArray[np.float64]  # (N, 3) x1_hat, x2_hat, f_hat
    f_true: NDArray[np.float64]  # total disturbance of eq. (13) as the ESO models it: ddq_r - b0 tau
    tau: NDArray[np.float64]
    tau_unsaturated: NDArray[np.float64]
    s: NDArray[np.float64]
    saturated: NDArray[np.bool_]

    def metrics(self) -> dict[str, dict[str, float | None]]:
        """Table V metrics of q_r, q_f1, q_f2 (see :mod:`flexlink.metrics`)."""
        return metrics.table_v(self.t, self.ref[:, 0], self.q)

    def estimation(self) -> dict[str, float]:
        """Table III style estimation RMSE of x1, x2 and f."""
        return {
            "x1": metrics.estimation_rmse(self.est[:, 0], self.q[:, 0]),
            "x2": metrics.estimation_rmse(self.est[:, 1], self.dq[:, 0]),
            "f": metrics.estimation_rmse(self.est[:, 2], self.f_true),
        }


PROGRESS_STEPS = 1000  # samples between calls of simulate's ``progress``


def simulate(config: RunConfig, progress: Callable[[float], None] | None = None) -> SimResult:
    """Run the closed loop of the module docstring for ``config``; ``progress(t)`` is called every
    PROGRESS_STEPS samples with the simulated time t [s] (a terminal's status line)."""
    sim = config.sim
    h = sim["h"]
    steps = math.ceil(sim["duration"] / h - 1e-9) + 1
    plant = Plant(config.arm, h, sim["substeps"] or None)
    n = plant.model.n
    belief = config.belief(plant.model)
    law = make_law(
        config.law,
        **config.law_params,
        **(
            {"hub_dynamics": lambda q, dq: (belief if config.model else plant.model).hub_dynamics(q, dq)}
            if config.law == "computed_torque"
            else {"coupling": belief.coupling}
        ),
    )
    traj = make_trajectory(**config.trajectory)
    b0 = config.eso["b0"]
    eso = ESO(config.eso["omega0"], b0, h, x1=float(plant.q[0]),
              pull=modal_pull(belief, config.eso["observer_modes"], config.eso["pull_gain"]))
    rng = np.random.default_rng(sim["seed"])
    # plain floats: numpy scalars in the per-sample arithmetic cost more than the observer update
    disturbance = (sim["disturbance_std"] * rng.standard_normal(steps)).tolist()
    noise = (sim["noise_std"] * rng.standard_normal(steps)).tolist()
    payload_step = round(sim["payload_time"] / h) if sim["payload_time"] > 0 else -1
    counts = sim["encoder_counts"]
    # computed torque acts on its own estimate of the state from the measured hub angle (issue 9)
    observer = StateObserver(belief, h) if config.law == "computed_torque" else None

    states, refs, ests, outs, f_true = [], [], [], [], []
    u_prev = 0.0
    for k in range(steps):
        if progress is not None and k % PROGRESS_STEPS == 0:
            progress(k * h)
        if k == payload_step:
            plant.set_payload(Mc=sim["payload_Mc"])
            if observer is not None and not config.model:  # computed torque knows the model, payload too
                observer = observer.for_model(plant.model)
        x = plant.x.tolist()  # floats: numpy scalars in the law's arithmetic cost more than the law
        q, dq = x[:n], x[n:]
        q[0] = hub_measurement(x[0], noise[k], counts)
        e = eso.update(q[0], u_prev, 1, q, dq)
        r = traj.sample(k * h)
        if observer is None:
            out = law.compute(r, e, q, dq)
        else:
            out = law.compute(r, e, *observer.update(q[0], u_prev))
        plant.advance(out.tau, disturbance[k])
        states.append(x)
        refs.append(r)
        ests.append(e)
        outs.append((out.tau, out.tau_unsaturated, out.s, out.saturated))
        f_true.append(plant.hub_acceleration - b0 * out.tau)
        u_prev = out.tau
    X = _rows(states, 2 * n)
    tau, tau_u, s, saturated = _rows(outs, 4).T
    return SimResult(
        config,
        np.arange(steps) * h,
        X[:, :n],
        X[:, n:],
        _rows(refs, 3),
        _rows(ests, 3),
        np.array(f_true),
        tau,
        tau_u,
        s,
        saturated.astype(bool),
    )


def _rows(rows: list[Sequence[float]], width: int) -> NDArray[np.float64]:
    """The samples' rows as a (len(rows), width) array: np.array on the four lists of tuples cost 2.5 µs
    per sample, a fifth of the loop's own."""
    return np.fromiter(itertools.chain.from_iterable(rows), float, len(rows) * width).reshape(-1, width)


def run(law: str = "robust_adrc", preset: str = "default", /, progress: Callable[[float], None] | None = None,
        **values: Any) -> SimResult:
    """Validate NAME=VALUE pairs and simulate: ``run("ladrc", omega_c=20, duration=5)``."""
    return simulate(RunConfig.from_values(law, preset, **values), progress)

