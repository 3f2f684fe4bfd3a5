"""Grey-box identification of the rig: the project's own arm and motor model fitted to recorded samples.

The model is the project's arm (:mod:`flexlink.model.arm`) with the SRV02 in it; linearised at rest it is
the model the bridge's modal observer runs (:mod:`flexlink.hw.observer`),

    M0 ddq + D dq + K q = e1 (C1 V - (C2 + Beq) dq_r),    theta = q_r,    v_g = c . q_f / g + o,

V the motor voltage held over each board period (exact zero-order hold), theta the hub angle, v_g the gauge
volts with calibration g [m/V] (``gauge_m_per_volt``) and offset o. Free parameters: EI (hence the mode
frequencies), zeta, I_M (hence b = 1/M_r*), the payload Mc, Beq and g, plus per record the hub angle's
and the gauge's offsets; everything else (L, rho, Ic, rc, C1, C2) is held at the values given. A payload
the model lacks cannot be made up by EI: the modes' frequencies and shapes move differently. C1 scales every
torque, so what the hub's response measures is C1 b: with a wrong C1, I_M absorbs it.

Output error (the full arm model, as the virtual board integrates it, simulated from rest on the measured
voltage and compared with the measured angle and gauge): consistent in closed loop, since the voltage the
loop computed from past measurements is the input and the noise left is the measurement's (encoder
quantisation, step^2 / 12, and the gauge's). Each channel is weighted by its noise, first the encoder
step's and ``gauge_std``'s, then the residuals' own RMS of a first fit (scipy.optimize.least_squares). The
free parameters start at the values given and the payload at its own: a start far from the rig can end in
a local minimum, which the residual check (:func:`_check_fit`) refuses rather than report. Standard errors
come from the Jacobian at the optimum with the residuals' correlation in time (:func:`_covariance`); they
hold the measurement noise only, not model error (Ljung, System Identification, 2nd ed., section 9.3).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.optimize
from numpy.typing import NDArray

from flexlink.errors import ModelError, ParameterError
from flexlink.hw.board import ADC_RANGE, DAC_BITS
from flexlink.hw.rig import gauge_row
from flexlink.identify.record import IdentifyError, Record
from flexlink.model.arm import ARM_PARAMS, ArmModel, ArmParameters, zoh
from flexlink.model.plant import default_substeps

#: What a fit estimates (in this order), and what the rig's parameter files call them
FREE = ("EI", "zeta", "I_M", "Mc", "Beq", "gauge_m_per_volt")
#: Shortest record a fit takes [s], and the least variation of the applied voltage it needs [V rms]
MIN_SECONDS = 10.0
MIN_VOLTS_RMS = 0.05
#: Residual limits past which the model does not describe the record: the hub's RMS in encoder steps'
#: quantisation noise (step / sqrt 12), and the share of the gauge's variation left unexplained
MAX_HUB_NOISE = 4.0
#: Lags of the residuals' correlation the covariance accounts for [samples] (:func:`_covariance`)
LAGS = 100
MAX_GAUGE_UNEXPLAINED = 0.2
_ARM = tuple(s.name for s in ARM_PARAMS)
#: Free parameters that may start at 0, scaled by these (kg, N m s/rad, -) instead of their start values
_FIXED_SCALE = {"zeta": 0.01, "Mc": 0.01, "Beq": 0.001}


def arm_model(p: Mapping[str, float]) -> ArmModel:
    """The arm of parameters ``p`` (the bridge's names)."""
    return ArmModel(ArmParameters.from_values(**{k: p[k] for k in _ARM}))


def linear_system(p: Mapping[str, float], h: float) -> tuple[NDArray, NDArray, NDArray]:
    """(Ad, Bd, c): the rig linearised at rest and discretised (zero-order hold), the bridge observer's
    model: state x = [q, dq], input the motor voltage; c the gauge row (deflection c . q_f)."""
    model = arm_model(p)
    A, G = model.linear_at_rest(hub_damping=p["C2"] + p["Beq"])
    Ad, Bd = zoh(A, G[:, 0] * p["C1"], h)
    return Ad, Bd, gauge_row(model)


def respond(p: Mapping[str, float], h: float, volts: NDArray) -> tuple[NDArray, NDArray]:
    """(theta [rad], d_g [m]) at each sample of the rig of parameters ``p`` driven by ``volts`` (held over
    each period) from rest at 0: the full arm model, as the virtual board integrates it."""
    model = arm_model(p)
    x = model.respond(np.zeros(2 * model.n), p["C1"] * np.asarray(volts, dtype=float), h,
                      default_substeps(model, h), p["C2"] + p["Beq"])
    if not np.all(np.isfinite(x[-1])):
        raise ModelError("the deflection left the model's range")
    return x[:, 0], x[:, 1: model.n] @ gauge_row(model)


@dataclass(frozen=True)
class Channel:
    """How one record's measured channel is fitted: residual RMS and the share of its variation (about its
    mean) the model leaves unexplained."""

    rms: float
    unexplained: float


@dataclass(frozen=True)
class Identification:
    """A fit's result: ``params`` the full parameter set with the estimates in (``start`` before it),
    ``sigma`` the standard error of each free parameter and derived quantity, ``derived`` the figures a
    controller needs (mode frequencies, b), per record its offsets and channels, and the noise weights."""

    records: tuple[Record, ...]
    start: dict[str, float]
    params: dict[str, float]
    sigma: dict[str, float]
    derived: dict[str, float]
    start_derived: dict[str, float]
    offsets: tuple[tuple[float, float], ...]  # (theta offset [rad], gauge offset [V]) per record
    hub: tuple[Channel, ...]
    gauge: tuple[Channel, ...]
    noise: tuple[float, float]  # the weights: hub [rad], gauge [V]
    chi2: float  # reduced
    evaluations: int

    def interval(self, name: str, k: float = 3.0) -> tuple[float, float]:
        value = self.params[name] if name in self.params and name in FREE else self.derived[name]
        return value - k * self.sigma[name], value + k * self.sigma[name]


def derived(model: ArmModel) -> dict[str, float]:
    """What a fit reports beyond its parameters: the clamped modes' and the free hub's first mode
    frequencies [Hz] and b = 1/M_r* [1/(kg m^2)] (eq. 12)."""
    out = {f"f{i + 1}_clamped": float(w) / (2 * math.pi) for i, w in enumerate(model.omega_clamped)}
    out["f1_free"] = float(model.omega_free[0]) / (2 * math.pi)
    out["b"] = float(model.b)
    return out


class _Problem:
    """The scaled least-squares problem: z = free parameters over their start values (zeta and Beq over
    fixed scales, as either may start at 0), then per record the two offsets in noise units."""

    def __init__(self, records: Sequence[Record], start: Mapping[str, float]) -> None:
        self.records = records
        self.start = dict(start)
        self.h = records[0].h
        self.scale = np.array([_FIXED_SCALE.get(k, abs(start[k])) for k in FREE])
        if np.any(self.scale == 0):
            zero = [k for k, s in zip(FREE, self.scale, strict=True) if s == 0]
            raise ParameterError(f"identify: {', '.join(zero)} must start non-zero")
        step = 2.0 * math.pi / start["counts_per_rev"]
        self.theta = [start["encoder_sign"] * r.counts * step for r in records]
        self.noise = (step / math.sqrt(12.0), float(start["gauge_std"]))
        self.evaluations = 0

    def params(self, z: NDArray) -> dict[str, float]:
        p = dict(self.start)
        for k, s, v in zip(FREE, self.scale, z[: len(FREE)], strict=True):
            p[k] = float(s * v) if k in _FIXED_SCALE else float(math.copysign(s, self.start[k]) * v)
        return p

    def z0(self) -> NDArray:
        base = [self.start[k] / s if k in _FIXED_SCALE else 1.0
                for k, s in zip(FREE, self.scale, strict=True)]
        offsets = []
        for theta, r in zip(self.theta, self.records, strict=True):
            first = np.flatnonzero(r.measured)[0]
            offsets += [theta[first] / self.noise[0], r.gauge[first] / self.noise[1]]
        return np.array(base + offsets)

    def bounds(self) -> tuple[NDArray, NDArray]:
        low = {"EI": 0.05, "zeta": 0.0, "I_M": 0.05, "Mc": 0.0, "Beq": 0.0, "gauge_m_per_volt": 0.2}
        high = {"EI": 20.0, "zeta": 50.0, "I_M": 20.0, "Mc": np.inf, "Beq": np.inf, "gauge_m_per_volt": 5.0}
        n = 2 * len(self.records)
        return (np.array([low[k] for k in FREE] + [-np.inf] * n),
                np.array([high[k] for k in FREE] + [np.inf] * n))

    def predict(self, z: NDArray) -> list[tuple[NDArray, NDArray]]:
        """Predicted (theta, gauge volts) of every record."""
        p = self.params(z)
        out = []
        for j, r in enumerate(self.records):
            try:
                theta, dg = respond(p, self.h, r.volts)
            except (ModelError, ParameterError) as exc:
                raise IdentifyError(f"identify: the model failed at {p}: {exc}") from None
            t_off, g_off = z[len(FREE) + 2 * j: len(FREE) + 2 * j + 2]
            out.append((theta + t_off * self.noise[0], dg / p["gauge_m_per_volt"] + g_off * self.noise[1]))
        return out

    def channel_sizes(self) -> list[int]:
        """Rows of the residual vector per channel, in its order (hub, gauge of each record)."""
        return [int(r.measured.sum()) for r in self.records for _ in range(2)]

    def residuals(self, z: NDArray) -> NDArray:
        self.evaluations += 1
        parts = []
        for (theta, gauge), r, meas in zip(self.predict(z), self.records, self.theta, strict=True):
            m = r.measured
            parts += [(meas[m] - theta[m]) / self.noise[0], (r.gauge[m] - gauge[m]) / self.noise[1]]
        return np.concatenate(parts)


def _channels(problem: _Problem, z: NDArray) -> tuple[tuple[Channel, ...], tuple[Channel, ...]]:
    hub, gauge = [], []
    for (theta, g), r, meas in zip(problem.predict(z), problem.records, problem.theta, strict=True):
        m = r.measured
        for out, y, yhat in ((hub, meas[m], theta[m]), (gauge, r.gauge[m], g[m])):
            e = y - yhat
            spread = float(np.std(y))
            out.append(Channel(float(np.sqrt(np.mean(e * e))), float(np.std(e) / spread) if spread else 1.0))
    return tuple(hub), tuple(gauge)


def check_excitation(record: Record, adc_step: float) -> None:
    """Refuse a record too short, without excitation, saturated or without a gauge signal."""
    if record.duration < MIN_SECONDS:
        raise IdentifyError(f"{record.name}: {record.duration:.3g} s of samples; a fit needs at least "
                            f"{MIN_SECONDS:g} s (an identification run: profile multisine, about 60 s)")
    if record.saturated:
        raise IdentifyError(
            f"{record.name}: {record.saturated} samples were saturated (the command clipped at the bridge's "
            "voltage_limit): the loop was not the linear one the fit assumes; lower the excitation amplitude")
    spread = float(np.std(record.volts))
    if spread < MIN_VOLTS_RMS:
        raise IdentifyError(
            f"{record.name}: no excitation: the applied voltage varies by {spread:.3g} V rms (at least "
            f"{MIN_VOLTS_RMS:g} V needed); record an identification run (trajectory profile multisine)")
    gauge = record.gauge[record.measured]
    if float(np.std(gauge)) < 5 * adc_step:
        raise IdentifyError(
            f"{record.name}: the gauge reads {float(np.std(gauge)):.3g} V rms, within 5 ADC steps of none: "
            "the link was not excited, or the gauge is not connected (gauge_channel)")


def identify(records: Sequence[Record], start: Mapping[str, float]) -> Identification:
    """Fit FREE to ``records`` from the parameter set ``start`` (the bridge's names, with ``gauge_std``);
    raise IdentifyError when a record cannot be fitted or the model does not describe it."""
    if not records:
        raise IdentifyError("identify: no record")
    if len({r.h for r in records}) > 1:
        raise IdentifyError("identify: the records have different board periods")
    for r in records:
        check_excitation(r, 2 * ADC_RANGE / 2**DAC_BITS)  # the board's ADC step, its DAC's bits
    problem = _Problem(records, start)
    low, high = problem.bounds()
    nfree = len(FREE)
    z = problem.z0()
    for stage in range(2):  # weights from the noise models, then from the first fit's residuals
        fit = scipy.optimize.least_squares(problem.residuals, z, bounds=(low, high), x_scale="jac",
                                           method="trf", xtol=1e-10, ftol=1e-10)
        z = fit.x.copy()
        if stage == 0:
            hub, gauge = _channels(problem, z)
            old = problem.noise
            problem.noise = (float(np.sqrt(np.mean([c.rms**2 for c in hub]))),
                             float(np.sqrt(np.mean([c.rms**2 for c in gauge]))))
            z[nfree::2] *= old[0] / problem.noise[0]  # the offsets are in noise units
            z[nfree + 1::2] *= old[1] / problem.noise[1]
    return _result(problem, fit, low, high)


def _result(problem: _Problem, fit: scipy.optimize.OptimizeResult, low: NDArray, high: NDArray
            ) -> Identification:
    z = fit.x
    dof = max(fit.fun.size - z.size, 1)
    chi2 = float(2.0 * fit.cost / dof)
    try:
        cov = _covariance(fit.jac, fit.fun, problem.channel_sizes())
    except np.linalg.LinAlgError:
        raise IdentifyError("identify: the record does not determine the parameters (a singular Jacobian): "
                            "excite the band of the first mode") from None
    p = problem.params(z)
    at_bound = [k for k, v, lo, hi in zip(FREE, z, low, high, strict=False)
                if v <= lo * (1 + 1e-9) or v >= hi * (1 - 1e-9)]
    if at_bound:
        raise IdentifyError(f"identify: {', '.join(at_bound)} ran to the end of its range "
                            f"({', '.join(f'{k} = {p[k]:.4g}' for k in at_bound)}): the record is not of "
                            "an arm like the model (check L, rho, the payload and C1)")
    model = arm_model(p)
    grads = _derived_gradients(problem, z)
    nfree = len(FREE)
    sigma = {k: float(math.sqrt(cov[i, i]) * problem.scale[i]) for i, k in enumerate(FREE)}
    for name, g in grads.items():
        sigma[name] = float(math.sqrt(max(g @ cov[:nfree, :nfree] @ g, 0.0)))
    hub, gauge = _channels(problem, z)
    off = z[nfree:].reshape(-1, 2) * np.array(problem.noise)
    offsets = tuple((float(a), float(b)) for a, b in off)
    result = Identification(
        tuple(problem.records), dict(problem.start), p, sigma, derived(model),
        derived(arm_model(problem.start)), offsets, hub, gauge, problem.noise, chi2,
        problem.evaluations)
    _check_fit(result)
    return result


def _covariance(J: NDArray, e: NDArray, sizes: Sequence[int]) -> NDArray:
    """The fit's covariance with residuals correlated in time: Newey and West's estimator (Econometrica
    55, 1987), (J^T J)^-1 S (J^T J)^-1 with S the Bartlett-weighted sum of the residual-gradient products
    up to LAGS samples apart, within each channel. The encoder's quantisation error is far from white
    while the hub turns slowly (it stays on a count for many samples): the white-noise covariance
    (J^T J)^-1 chi^2 then claims several times the certainty the record holds."""
    inv = np.linalg.inv(J.T @ J)
    S = np.zeros_like(inv)
    start = 0
    for size in sizes:
        u = J[start: start + size] * e[start: start + size, None]
        S += u.T @ u
        for lag in range(1, LAGS + 1):
            c = u[:-lag].T @ u[lag:]
            S += (1.0 - lag / (LAGS + 1)) * (c + c.T)
        start += size
    return inv @ S @ inv


def _derived_gradients(problem: _Problem, z: NDArray) -> dict[str, NDArray]:
    """d(derived)/dz over the free parameters, by central differences."""
    nfree = len(FREE)
    grads: dict[str, NDArray] = {}
    for i in range(nfree):
        step = 1e-6 * max(abs(z[i]), 1e-3)
        hi, lo = z.copy(), z.copy()
        hi[i] += step
        lo[i] -= step
        d_hi = derived(arm_model(problem.params(hi)))
        d_lo = derived(arm_model(problem.params(lo)))
        for name in d_hi:
            grads.setdefault(name, np.zeros(nfree))[i] = (d_hi[name] - d_lo[name]) / (2 * step)
    return grads


def _check_fit(result: Identification) -> None:
    step = 2.0 * math.pi / result.start["counts_per_rev"]
    for r, hub, gauge in zip(result.records, result.hub, result.gauge, strict=True):
        if hub.rms > MAX_HUB_NOISE * step / math.sqrt(12.0) or gauge.unexplained > MAX_GAUGE_UNEXPLAINED:
            raise IdentifyError(
                f"{r.name}: the model does not describe this record: the hub angle is off by "
                f"{hub.rms / step:.3g} encoder steps rms (at most {MAX_HUB_NOISE / math.sqrt(12.0):.2g}: the "
                f"quantisation's {MAX_HUB_NOISE:g} times), the gauge leaves {100 * gauge.unexplained:.3g} % "
                f"of its variation unexplained (at most {100 * MAX_GAUGE_UNEXPLAINED:g} %). Another arm "
                "than L, rho and the payload given, a wiring change, a record that does not start at rest, "
                "or a nonlinearity (friction, backlash) the model lacks")
