"""The paper's Sections 4-5 side by side with ours: Tables II-VI, Figs. 3-8 and 12, a verdict per claim.

Every simulated row is :func:`flexlink.sim.run` with the parameters printed next to it (``flexlink simulate
--preset P NAME=VALUE ...`` gives the same numbers), in three rows per quantity: the paper's printed value,
ours with the paper's parameters (the ``paper`` preset: the corrected law, eq. 24 as in
:mod:`flexlink.control.laws`) and ours with the default set. Runs go to a process pool (``jobs``); the
graph runs (the Table V check through the lockstep graph, Fig. 12 on the virtual rig) go one at a time
after it, through ``flexlink launch`` in a child process, so this module imports no ROS.

The paper's two simulated cases, as it describes them (Section 4):

- f = f_hat, b = b_hat (Tables II-V, Figs. 3-6, 8): the Table I arm, no disturbance, no noise.
- f != f_hat, b != b_hat (Table VI, Fig. 7): a random hub torque disturbance (the paper's ``randn``; its
  size is not printed: :data:`UNCERTAIN` takes 0.05 N m, seed 1) and a true b away from b_hat: the hub
  inertia I_M 15 % above Table I gives b = 41.2, 0.88 b_hat of the default set, inside its [b_min, b_max]
  (with the paper's set b_hat = 0.22 is 190 times too small anyway: A2 fails, DESIGN §3).

The paper's tables are transcribed in :data:`PAPER` with their scale factors (Table II x10^3 rad, Table IV
urad); its modal coordinates are in rad where ours are metres of tip deflection (docs/paper.md), so modal
rows compare only in trend. Verdicts are computed from the rows (:func:`verdicts`); the paper's own numbers
are checked against each other too (:func:`paper_contradictions`).
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
import tempfile
import textwrap
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flexlink.errors import ModelError, ParameterError
from flexlink.trajectory import TRAJECTORY_PARAMS

WHAT = ("table2", "table3", "table4", "table5", "table6", "fig8", "fig12")
TABLE_OF = {"table2": "II", "table3": "III", "table4": "IV", "table5": "V", "table6": "VI"}
COORDS = ("q_r", "q_f1", "q_f2")
PRESETS = ("paper", "default")

# the sweeps: the paper's columns, then ours beyond them (where chattering starts)
# Tables II and III print 13 cells under 12 column labels (0-20 or 0, 150, ..., 250): "No Tracking" and 12
# numbers. We read them as the text does ("above 260 the error started to increase"): No Tracking at 0-20,
# the numbers at 150 ... 260, the 260 label lost; 20 stands for the 0-20 column
OMEGA0_PAPER = (20.0, 150.0, 160.0, 170.0, 180.0, 190.0, 200.0, 210.0, 220.0, 230.0, 240.0, 250.0, 260.0)
OMEGA0_BEYOND = (280.0, 300.0, 350.0, 400.0)
KS_PAPER = (0.010, 0.012, 0.014, 0.016, 0.018, 0.020, 0.022, 0.024, 0.026, 0.194, 0.196, 0.198)
KS_BEYOND = (0.5, 1.0, 2.0)
KS_FIG4 = (0.002, 0.018, 0.198)  # the three curves of Fig. 4
OMEGA0_FIG3 = (20.0, 150.0, 250.0, 400.0)

UNCERTAIN: Mapping[str, float] = {"disturbance_std": 0.05, "seed": 1, "I_M": 0.023}
"""Table VI's f != f_hat, b != b_hat (module docstring)."""

_DEFAULTS = {s.name: s.default for s in TRAJECTORY_PARAMS}
CHATTER_WINDOW = 2.0  # s at the end of a run over which the torque's chatter is measured (the arm at rest)

# --- the paper's printed values ----------------------------------------------------------------------------
_NO_TRACKING = None  # Table II prints "No Tracking" for omega0 0-20, Table III for 0
PAPER: dict[str, Any] = {
    # Table II: RMSE(desired - measured) x 10^3 in rad; columns omega0 = 0-20 (printed as one), 150 ... 260
    "II": {
        "q_r": dict(
            zip(
                OMEGA0_PAPER,
                (
                    _NO_TRACKING,
                    183.2,
                    183.2,
                    183.1,
                    183.1,
                    183.1,
                    183.0,
                    183.0,
                    183.0,
                    182.9,
                    182.9,
                    182.8,
                    1267.7,
                ),
                strict=True,
            )
        ),
        "q_f1": dict(
            zip(
                OMEGA0_PAPER,
                (_NO_TRACKING, 8.7, 8.7, 8.7, 8.6, 8.6, 8.5, 8.5, 8.5, 8.5, 8.5, 8.4, 64.5),
                strict=True,
            )
        ),
        "q_f2": dict(
            zip(
                OMEGA0_PAPER,
                (_NO_TRACKING, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 0.2, 1.4),
                strict=True,
            )
        ),
    },
    # Table III: RMSE(estimated - measured) of q_r in rad; columns omega0 = 0 (printed as 0), 150 ... 260
    "III": {
        "q_r": dict(
            zip(
                OMEGA0_PAPER,
                (
                    _NO_TRACKING,
                    31e-6,
                    24e-6,
                    19e-6,
                    15e-6,
                    12e-6,
                    5.3e-6,
                    12e-6,
                    7e-6,
                    5.1e-6,
                    3.5e-6,
                    1.1e-6,
                    0.28e-6,
                ),
                strict=True,
            )
        )
    },
    # Table IV: RMSE(desired - measured) in urad, omega0 = 250
    "IV": {
        "q_r": dict(
            zip(
                KS_PAPER,
                (35.48, 35.53, 35.49, 35.49, 35.25, 35.39, 35.56, 35.35, 35.60, 51.78, 50.02, 49.91),
                strict=True,
            )
        ),
        "q_f1": dict(
            zip(
                KS_PAPER,
                (77.74, 77.74, 77.75, 77.78, 77.88, 77.80, 77.81, 77.80, 77.89, 84.15, 84.45, 85.07),
                strict=True,
            )
        ),
        "q_f2": dict(
            zip(
                KS_PAPER,
                (1.640, 1.650, 1.650, 1.660, 1.660, 1.660, 1.680, 1.670, 1.680, 3.410, 3.180, 3.330),
                strict=True,
            )
        ),
    },
    # Table V (rad, %, s) and Table VI
    "V": {
        "robust_adrc": {
            "q_r": {"MAE": 9e-3, "RMSE": 4e-5, "OS": 0.0, "ST": 6.02, "SSE": 2e-4},
            "q_f1": {"MAE": 1.7e-2, "RMSE": 7e-5, "SSE": 1e-4},
            "q_f2": {"MAE": 4e-4, "RMSE": 1.7e-6, "SSE": 3e-5},
        },
        "ladrc": {
            "q_r": {"MAE": 0.9, "RMSE": 5e-1, "OS": 0.1, "ST": 6.4, "SSE": 3e-5},
            "q_f1": {"MAE": 6e-2, "RMSE": 1e-2, "SSE": 2e-5},
            "q_f2": {"MAE": 1e-3, "RMSE": 2e-4, "SSE": 1e-7},
        },
    },
    "VI": {
        "robust_adrc": {
            "q_r": {"MAE": 7e-3, "RMSE": 4e-5, "OS": 0.0, "ST": 6.02, "SSE": 2e-5},
            "q_f1": {"MAE": 1.6e-2, "RMSE": 7e-5, "SSE": 8e-4},
            "q_f2": {"MAE": 3e-4, "RMSE": 1.7e-6, "SSE": 4e-5},
        },
    },
}
TABLE_SCALE = {"II": 1e3, "III": 1.0, "IV": 1e6}  # printed value = RMSE in rad x scale
TABLE_UNIT = {"II": "x10^3 rad", "III": "rad", "IV": "urad"}
LAW_TITLE = {
    "robust_adrc": "robust ADRC",
    "ladrc": "traditional ADRC (ours: linear ADRC)",
    "computed_torque": "computed torque (Kp 80, Kd 20)",
}


# --- runs --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Run:
    """One simulated run: ``params`` are what differs from ``preset`` (``flexlink simulate`` arguments)."""

    table: str
    law: str
    preset: str
    params: tuple[tuple[str, Any], ...] = ()
    figure: bool = False  # keep the time series for a figure

    @property
    def values(self) -> dict[str, Any]:
        return dict(self.params)

    def command(self) -> str:
        words = ["flexlink simulate", f"--law {self.law}", f"--preset {self.preset}"]
        return " ".join(
            words + [f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in self.params]
        )


def chatter(tau: np.ndarray, h: float) -> float:
    """Mean |tau_k - tau_k-1| [N m] over the last CHATTER_WINDOW s: what a switching law adds per sample
    once the arm is at rest (0 for a smooth law)."""
    n = max(2, int(round(CHATTER_WINDOW / h)))
    return float(np.mean(np.abs(np.diff(tau[-n:]))))


def execute(run: Run) -> dict[str, Any]:
    """The run's result in the JSON shape of ``flexlink simulate --json`` (+ chatter, the series). A run
    whose state left the model's range is a result too: every error infinite, ``diverged`` says when."""
    try:
        from flexlink.sim import run as simulate_run  # (here: `flexlink --help` needs no simulation)

        r = simulate_run(run.law, run.preset, **run.values)
    except ModelError as err:
        inf = math.inf
        return {
            "metrics": {c: {"MAE": inf, "RMSE": inf, "OS": None, "ST": None, "SSE": inf} for c in COORDS},
            "estimation": {"x1": inf, "x2": inf, "f": inf},
            "saturated_fraction": None,
            "chatter_Nm": inf,
            "diverged": str(err),
        }
    h = r.config.sim["h"]
    out: dict[str, Any] = {
        "metrics": r.metrics(),
        "estimation": r.estimation(),
        "saturated_fraction": float(np.mean(r.saturated)),
        "chatter_Nm": chatter(r.tau, h),
    }
    if run.figure:
        step = max(1, int(round(0.005 / h)))  # 200 points per second are plenty for a figure
        out["series"] = {
            "t": r.t[::step].tolist(),
            "q_d": r.ref[::step, 0].tolist(),
            **{c: r.q[::step, i].tolist() for i, c in enumerate(COORDS) if i < r.q.shape[1]},
            "tau": r.tau[::step].tolist(),
        }
    return out


def plan(what: Sequence[str]) -> list[Run]:
    """The runs ``what`` needs (shared runs once: Table III reads Table II's)."""
    runs: list[Run] = []
    if {"table2", "table3"} & set(what):
        for preset in PRESETS:
            for w in OMEGA0_PAPER + OMEGA0_BEYOND:
                runs.append(Run("II", "robust_adrc", preset, (("omega0", w),), figure=w in OMEGA0_FIG3))
    if "table4" in what:
        for preset in PRESETS:
            for ks in sorted(set(KS_PAPER + KS_BEYOND + KS_FIG4)):
                runs.append(Run("IV", "robust_adrc", preset, (("Ks", ks),), figure=ks in KS_FIG4))
    if {"table5", "table6", "fig8"} & set(what):  # Table V is what VI and Fig. 8 compare with
        for preset in PRESETS:
            runs.append(Run("V", "robust_adrc", preset, figure=True))
            runs.append(Run("V", "ladrc", preset, figure=True))
        runs.append(Run("V", "robust_adrc", "default", (("kf", 0.0),)))  # where the modal damping matters
        # here: the observer's module loads the arm model (numba), which `flexlink --help` does not need
        from flexlink.control.state_observer import SRV02_COUNTS

        for preset in PRESETS:  # beyond the paper: the SRV02's encoder, where the paper's ESO is loud
            for law in ("robust_adrc", "ladrc"):
                runs.append(Run("V", law, preset, (("encoder_counts", SRV02_COUNTS),)))
    if "table6" in what:
        for preset in PRESETS:
            runs.append(Run("VI", "robust_adrc", preset, tuple(UNCERTAIN.items()), figure=True))
    if "fig8" in what:  # Kp = 80, Kd = 20 are the paper's and the default: one run for both sets
        runs.append(Run("fig8", "computed_torque", "paper", figure=True))
    return runs


def run_all(
    runs: Sequence[Run], jobs: int, progress: Callable[[int, int], None] | None = None
) -> dict[Run, dict[str, Any]]:
    """Every run in a process pool of ``jobs`` workers (1: in this process)."""
    results: dict[Run, dict[str, Any]] = {}
    if jobs <= 1:
        for k, r in enumerate(runs):
            results[r] = execute(r)
            if progress:
                progress(k + 1, len(runs))
        return results
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(execute, r): r for r in runs}
        for k, future in enumerate(as_completed(futures)):
            results[futures[future]] = future.result()
            if progress:
                progress(k + 1, len(runs))
    return {r: results[r] for r in runs}  # in plan order


# --- graph runs (child processes: flexlink launch) --------------------------------------------------------
@dataclass
class GraphRun:
    """A run through the node graph: its metrics, or why it could not be made."""

    name: str
    command: str
    params: dict[str, Any]
    metrics: dict[str, Any] | None = None
    error: str = ""
    extra: dict[str, Any] = field(default_factory=dict)


def _launch(graph: str | Path, args: Sequence[str], timeout: float) -> tuple[dict[str, Any] | None, str]:
    command = [
        sys.executable,
        "-m",
        "flexlink",
        "launch",
        str(graph),
        *args,
        "--metrics",
        "--json",
        "--timeout",
        f"{timeout:g}",
    ]
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=timeout + 30)
    except subprocess.TimeoutExpired:
        return None, f"no result within {timeout + 30:g} s"
    if done.returncode != 0:
        tail = (done.stderr.strip().splitlines() or ["(no output)"])[-1]
        return None, f"flexlink launch exit {done.returncode}: {tail}"
    try:
        return json.loads(done.stdout.strip().splitlines()[-1]), ""
    except (json.JSONDecodeError, IndexError):
        return None, "flexlink launch printed no metrics"


def lockstep_check(duration: float = 10.0) -> GraphRun:
    """The default robust ADRC run through the lockstep graph (plant, ESO, controller, trajectory nodes)."""
    g = GraphRun(
        "lockstep graph, robust ADRC, default set",
        f"flexlink launch sim_robust_adrc --duration {duration:g} --metrics",
        {},
    )
    result, g.error = _launch("sim_robust_adrc", ["--duration", f"{duration:g}"], timeout=300)
    if result is not None:
        g.metrics = result["metrics"]
    return g


#: Section 5's experiment: the paper's parameters on the virtual FLEXGAGE rig (its b = 435), relay law
FIG12_PAPER = {"epsilon": 0.8, "b_min": 5e-3, "b_max": 10.0, "lambda": 0.2, "Ks": 0.04, "phi": 0.0, "kf": 0.0}


def fig12(duration: float = 12.0) -> list[GraphRun]:
    """Fig. 12 on the virtual rig through the real graph: the paper's experiment set, then the default
    (shipped) virtual graph. The ESO's b0 follows the set's b_hat = sqrt(b_min b_max) (corrected eq. 15).
    Each run is recorded to a temporary bag, from which the figure's series are read."""
    import yaml

    from flexlink.control.laws import b_hat

    runs = []
    with tempfile.TemporaryDirectory(prefix="flexlink-fig12-") as tmp:
        source = _installed_graph("virtual_robust_adrc")
        shipped = yaml.safe_load(source.read_text())
        paper = yaml.safe_load(source.read_text())
        paper["parameters"]["controller"]["ros__parameters"].update(FIG12_PAPER)
        eso = paper["parameters"]["eso"]["ros__parameters"]
        eso["b0"] = b_hat(FIG12_PAPER["b_min"], FIG12_PAPER["b_max"])
        sets = (("paper experiment set (Section 5)", paper), ("default virtual rig set", shipped))
        for name, graph in sets:
            path = Path(tmp) / f"fig12_{len(runs)}.yaml"
            bag = Path(tmp) / f"fig12_{len(runs)}_bag"
            path.write_text(yaml.safe_dump(graph))
            params = dict(graph["parameters"]["controller"]["ros__parameters"])
            params["eso.b0"] = graph["parameters"]["eso"]["ros__parameters"]["b0"]
            g = GraphRun(
                f"virtual rig, {name}",
                f"flexlink launch virtual_robust_adrc --duration {duration:g} (controller as listed)",
                params,
            )
            args = ["--duration", f"{duration:g}", "--record", str(bag)]
            result, g.error = _launch(path, args, timeout=120 + duration)
            if result is not None:
                g.metrics = result["metrics"]
                g.extra["series"] = _bag_series(bag)
            runs.append(g)
    return runs


def _bag_series(bag: Path) -> dict[str, list[float]]:
    from flexlink.analysis.load import load_run

    run = load_run(bag)
    a = run.aligned
    step = 5  # 200 points per second
    return {
        "t": run.t[a][::step].tolist(),
        "q_d": run.reference["position"][a][::step].tolist(),
        **{c: run.q[a][::step, i].tolist() for i, c in enumerate(COORDS) if i < run.q.shape[1]},
        "tau": run.tau[a][::step].tolist(),
    }


def _installed_graph(name: str) -> Path:
    from flexlink.ros.launcher import resolve_graph  # the launcher module imports no rclpy

    return resolve_graph(name)


# --- verdicts ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Verdict:
    claim: str
    source: str
    verdict: str  # "holds", "does not hold", "contradiction", "not run"
    evidence: str


def _holds(ok: bool) -> str:
    return "holds" if ok else "does not hold"


def _rmse(result: Mapping[str, Any], coord: str = "q_r") -> float:
    return float(result["metrics"][coord]["RMSE"])


def _g(x: float, unit: str = "") -> str:
    """``x`` to 3 digits with its unit, or "diverged" (a diverged run's errors are infinite), unitless."""
    return "diverged" if x == math.inf else f"{x:.3g}{' ' + unit if unit else ''}"


def sweep(results: Mapping[Run, dict[str, Any]], table: str, preset: str, name: str) -> dict[float, dict]:
    """{value of ``name``: result} of one sweep."""
    return {
        r.values[name]: res
        for r, res in results.items()
        if r.table == table and r.preset == preset and name in r.values
    }


def verdicts(results: Mapping[Run, dict[str, Any]], graph: Sequence[GraphRun] = ()) -> list[Verdict]:
    """A verdict per numbered claim of Sections 4-5 that the runs cover, for ours with the paper's set
    (the claims are about it); the default set's figures are in the evidence."""
    out: list[Verdict] = []
    for preset in PRESETS:
        tag = f"[{preset} set] "
        w = sweep(results, "II", preset, "omega0")
        if set(OMEGA0_PAPER + OMEGA0_BEYOND) <= set(w):  # a whole sweep, or no verdict on it
            rm = {k: _rmse(v) for k, v in w.items()}
            ch = {k: v["chatter_Nm"] for k, v in w.items()}
            est = {k: v["estimation"]["x1"] for k, v in w.items()}
            band = [rm[k] for k in OMEGA0_PAPER[1:-1]]  # 150 ... 250
            falls = rm[250.0] < rm[150.0] and all(b <= a * 1.02 for a, b in zip(band, band[1:], strict=False))
            out.append(
                Verdict(
                    tag + "RMSE falls as omega0 rises from 150 to 250 rad/s",
                    "Sec. 4, Table II, Fig. 3",
                    _holds(falls),
                    f"q_r RMSE {_g(rm[150.0], 'rad')} at 150, {_g(rm[200.0])} at 200, {_g(rm[250.0])} at 250",
                )
            )
            out.append(
                Verdict(
                    tag + "omega0 < 100: smooth but with high error",
                    "Sec. 4, Table II",
                    _holds(rm[20.0] > 2 * rm[250.0]),
                    f"q_r RMSE {_g(rm[20.0], 'rad')} at 20 vs {_g(rm[250.0])} at 250",
                )
            )
            top = max(OMEGA0_BEYOND, key=lambda k: rm[k])
            rises = rm[top] > rm[250.0] and ch[400.0] > ch[250.0]
            out.append(
                Verdict(
                    tag + "above omega0 ~ 260 the error increases and chattering appears",
                    "Sec. 4, Tables II-III",
                    _holds(rises),
                    f"q_r RMSE {_g(rm[250.0], 'rad')} at 250, {_g(rm[top])} at {top:g} (largest beyond "
                    f"250); torque chatter {_g(ch[250.0])} -> {_g(ch[400.0], 'N m/sample')} at 400",
                )
            )
            best = min(rm, key=rm.get)
            out.append(
                Verdict(
                    tag + "the best omega0 is 250 rad/s",
                    "Sec. 4",
                    _holds(240.0 <= best <= 260.0),
                    f"smallest q_r RMSE at omega0 = {best:g} ({_g(rm[best], 'rad')})",
                )
            )
            out.append(
                Verdict(
                    tag + "the estimate converges faster (smaller error) as omega0 rises",
                    "Sec. 4, Table III",
                    _holds(est[250.0] < est[150.0] and est[400.0] < est[250.0]),
                    f"x1 estimation RMSE {_g(est[150.0], 'rad')} at 150, {_g(est[250.0])} at 250, "
                    f"{_g(est[400.0])} at 400",
                )
            )
        k = sweep(results, "IV", preset, "Ks")
        if set(KS_PAPER + KS_BEYOND + KS_FIG4) <= set(k):
            rm = {x: _rmse(v) for x, v in k.items()}
            ch = {x: v["chatter_Nm"] for x, v in k.items()}
            out.append(
                Verdict(
                    tag + "errors are reduced as Ks rises up to 0.018",
                    "Sec. 4, Table IV, Fig. 4",
                    _holds(rm[0.018] <= rm[0.010] and rm[0.018] <= rm[0.002]),
                    f"q_r RMSE {_g(rm[0.002], 'rad')} at Ks 0.002, {_g(rm[0.010])} at 0.010, "
                    f"{_g(rm[0.018])} at 0.018",
                )
            )
            worse = rm[0.198] > rm[0.018] and ch[0.198] > ch[0.018]
            out.append(
                Verdict(
                    tag + "beyond Ks = 0.018 chattering appears and the performance worsens",
                    "Sec. 4, Table IV, Fig. 4",
                    _holds(worse),
                    f"q_r RMSE {_g(rm[0.018])} -> {_g(rm[0.198], 'rad')} (0.198), {_g(rm[2.0])} (2); "
                    f"chatter {_g(ch[0.018])} -> {_g(ch[0.198])} -> {_g(ch[2.0], 'N m/sample')}",
                )
            )
        v = {
            r.law: res for r, res in results.items() if r.table == "V" and r.preset == preset and not r.params
        }
        if "robust_adrc" in v and "ladrc" in v:
            rob, lad = v["robust_adrc"]["metrics"]["q_r"], v["ladrc"]["metrics"]["q_r"]
            better = [
                m
                for m in ("MAE", "RMSE", "OS", "ST")
                if rob[m] is not None and (lad[m] is None or rob[m] < lad[m])
            ]
            out.append(
                Verdict(
                    tag + "robust ADRC beats traditional ADRC in MAE, RMSE, OS and ST",
                    "Sec. 4, Table V, Figs. 5-6",
                    _holds(len(better) == 4),
                    "robust better in " + (", ".join(better) or "none") + "; " + _pair(rob, lad),
                )
            )
            out.append(
                Verdict(
                    tag + "traditional ADRC has the lower SSE (the switching term chatters)",
                    "Sec. 4, Table V",
                    _holds(lad["SSE"] < rob["SSE"]),
                    f"SSE robust {_g(rob['SSE'])}, traditional {_g(lad['SSE'], 'rad')}",
                )
            )
            vi = [res for r, res in results.items() if r.table == "VI" and r.preset == preset]
            if vi:
                u, base = vi[0], v["robust_adrc"]
                ru, rb = _rmse(u), _rmse(base)
                out.append(
                    Verdict(
                        tag + "with f != f_hat, b != b_hat the performance is not affected much",
                        "Sec. 4, Table VI, Fig. 7",
                        _holds(ru <= 2 * rb),
                        f"q_r RMSE {_g(rb)} -> {_g(ru, 'rad')}",
                    )
                )
                out.append(
                    Verdict(
                        tag + "... and chattering is reduced, the errors smaller",
                        "Sec. 4, Table VI",
                        _holds(ru < rb and u["chatter_Nm"] < base["chatter_Nm"]),
                        f"q_r RMSE {_g(rb)} -> {_g(ru, 'rad')}; chatter {_g(base['chatter_Nm'])} -> "
                        f"{_g(u['chatter_Nm'], 'N m/sample')}",
                    )
                )
            ct = [res for r, res in results.items() if r.table == "fig8"]
            if ct:
                rc, rr = _rmse(ct[0]), _rmse(v["robust_adrc"])
                out.append(
                    Verdict(
                        tag + "computed torque tracks well, with larger errors than robust ADRC",
                        "Sec. 4, Fig. 8",
                        _holds(rc < 0.01 * _MOVE and rc > rr),
                        f"q_r RMSE computed torque {_g(rc)}, robust ADRC {_g(rr, 'rad')} "
                        f"(move {_MOVE:.3g} rad)",
                    )
                )
    for g in graph:
        if g.name.startswith("virtual rig, paper"):
            if g.metrics is None:
                out.append(
                    Verdict(
                        "[rig] robust ADRC tracks the desired trajectories on the rig",
                        "Sec. 5, Fig. 12",
                        "not run",
                        g.error,
                    )
                )
            else:
                r = g.metrics["q_r"]
                out.append(
                    Verdict(
                        "[rig, paper experiment set] robust ADRC tracks the desired trajectories",
                        "Sec. 5, Fig. 12",
                        _holds(r["RMSE"] < 0.05 * _MOVE),
                        f"virtual rig q_r RMSE {_g(r['RMSE'], 'rad')}, MAE {_g(r['MAE'], 'rad')} (move "
                        f"{_MOVE:.3g} rad); not hardware tested",
                    )
                )
    return out


_MOVE = abs(_DEFAULTS["q1"] - _DEFAULTS["q0"])  # the default move [rad] (flexlink.trajectory)


def _pair(rob: Mapping[str, Any], lad: Mapping[str, Any]) -> str:
    return ", ".join(
        f"{m} {_g(rob[m]) if rob[m] is not None else '-'} vs {_g(lad[m]) if lad[m] is not None else '-'}"
        for m in ("MAE", "RMSE", "OS", "ST")
    )


def paper_contradictions(duration: float = 10.0, window: float = 1.0) -> list[Verdict]:
    """Where the paper's printed numbers contradict each other (computed from :data:`PAPER`).

    The RMSE bound: over a run of ``duration`` s whose last ``window`` s have mean |e| = SSE,
    RMSE^2 >= (window/duration) mean(e^2 over the window) >= (window/duration) SSE^2 (Jensen), so
    RMSE >= SSE sqrt(window/duration). The paper does not state its run length; Figs. 5-7 span 10 s."""
    out = []
    t2, t4 = PAPER["II"]["q_r"][250.0] / TABLE_SCALE["II"], PAPER["IV"]["q_r"][0.018] / TABLE_SCALE["IV"]
    out.append(
        Verdict(
            "Table II and Table IV report the same run (omega0 = 250, Ks = 0.018) alike",
            "Tables II, IV",
            "contradiction",
            f"q_r RMSE {t2:.4g} rad in Table II, {t4:.4g} rad in Table IV: {t2 / t4:.0f} times apart",
        )
    )
    row = PAPER["II"]["q_r"]
    numbers = [v for v in row.values() if v is not None]
    labels = [w for w in OMEGA0_PAPER if w != 260.0]  # as printed: 0-20, 150, ..., 250
    literal = dict(zip(labels, numbers, strict=True))
    best = min(literal, key=literal.get)
    out.append(
        Verdict(
            "Tables II and III have one cell per printed column",
            "Tables II, III",
            "contradiction",
            f"13 cells ('No Tracking' and 12 numbers) under 12 labels (0-20, 150 ... 250). Read as printed, "
            f"Table II's smallest q_r RMSE is at omega0 = {best:g} and omega0 = 250 has {literal[250.0]:g} "
            "x10^-3 rad, against the text's 'best value 250'; read with the numbers shifted to 150 ... 260 "
            "(what flexlink assumes), 250 is the best and 260 the first with chattering, as the text says",
        )
    )
    for table, law in (("V", "robust_adrc"), ("V", "ladrc"), ("VI", "robust_adrc")):
        for coord, m in PAPER[table][law].items():
            bound = m["SSE"] * math.sqrt(window / duration)
            if m["RMSE"] < bound:
                longest = (m["SSE"] / m["RMSE"]) ** 2 * window
                out.append(
                    Verdict(
                        f"Table {table} {LAW_TITLE[law]} {coord}: RMSE and SSE are consistent",
                        f"Table {table}",
                        "contradiction",
                        f"RMSE {m['RMSE']:g} < SSE sqrt({window:g} s/{duration:g} s) = {bound:.2g}: "
                        f"impossible for any run shorter than {longest:.0f} s",
                    )
                )
    return out


# --- tables ------------------------------------------------------------------------------------------------
def _printed(x: float | None) -> str:
    """A value as the paper prints it."""
    return "No Tracking" if x is None else f"{x:g}"


def _cell(x: float | None, scale: float = 1.0) -> str:
    if x is None:
        return "No Tracking"
    if x == math.inf:
        return "diverged"
    return f"{x * scale:.4g}" if scale != 1.0 else f"{x:.3g}"


def sweep_table(results: Mapping[Run, dict[str, Any]], table: str) -> tuple[str, list[str], list[list[str]]]:
    """(title, header, rows) of Table II, III or IV: per coordinate the paper's row and ours per preset."""
    name = "Ks" if table == "IV" else "omega0"
    swept = KS_PAPER + KS_BEYOND if table == "IV" else OMEGA0_PAPER + OMEGA0_BEYOND
    src = "IV" if table == "IV" else "II"
    scale = TABLE_SCALE[table]
    coords = ("q_r",) if table == "III" else COORDS
    title = {
        "II": "Table II: RMSE desired - measured",
        "III": "Table III: RMSE estimated - measured",
        "IV": "Table IV: RMSE desired - measured, omega0 = 250",
    }[table] + f" ({TABLE_UNIT[table]})"
    header = ["q_i", "row", *(f"{name} {v:g}" for v in swept)]
    rows = []
    for coord in coords:
        paper = PAPER[table][coord]
        rows.append([coord, "paper", *("" if v not in paper else _printed(paper[v]) for v in swept)])
        for preset in PRESETS:
            res = sweep(results, src, preset, name)
            if not res:
                continue
            vals = [
                res[v]["estimation"]["x1"] if table == "III" else res[v]["metrics"][coord]["RMSE"]
                for v in swept
            ]
            rows.append(["", f"ours, {preset} set", *(_cell(x, scale) for x in vals)])
    return title, header, rows


def metric_table(results: Mapping[Run, dict[str, Any]], table: str) -> tuple[str, list[str], list[list[str]]]:
    """Table V, VI or the Fig. 8 comparison: MAE, RMSE, OS, ST, SSE per coordinate and row."""
    title = {
        "V": "Table V: robust ADRC vs traditional ADRC, f = f_hat, b = b_hat",
        "VI": "Table VI: robust ADRC, f != f_hat, b != b_hat ("
        + ", ".join(f"{k}={v:g}" for k, v in UNCERTAIN.items())
        + ")",
        "fig8": "Fig. 8: computed torque (eq. 28 corrected, on its state observer)",
    }[table]
    header = ["q_i", "row", "MAE", "RMSE", "OS (%)", "ST (s)", "SSE", "chatter (N m)"]
    rows = []
    for coord in COORDS:
        first = True
        for law in ("robust_adrc", "ladrc", "computed_torque"):
            printed = PAPER.get(table, {}).get(law)
            ours = [(r, res) for r, res in results.items() if r.table == table and r.law == law]
            if not printed and not ours:
                continue
            if printed:
                m = printed[coord]
                rows.append(
                    [
                        coord if first else "",
                        f"paper, {LAW_TITLE[law]}",
                        *(_cell(m.get(k)) if k in m else "-" for k in ("MAE", "RMSE", "OS", "ST", "SSE")),
                        "",
                    ]
                )
                first = False
            for r, res in ours:
                m = res["metrics"][coord]
                label = f"ours, {LAW_TITLE[law]}, {r.preset} set" + "".join(
                    f", {k}={v:g}" for k, v in r.params if k not in UNCERTAIN
                )
                rows.append(
                    [
                        coord if first else "",
                        label,
                        *(
                            _cell(m.get(k)) if m.get(k) is not None else "-"
                            for k in ("MAE", "RMSE", "OS", "ST", "SSE")
                        ),
                        _cell(res["chatter_Nm"]) if coord == "q_r" else "",
                    ]
                )
                first = False
    return title, header, rows


def graph_table(
    graph: Sequence[GraphRun], batch: Mapping[str, Any] | None
) -> tuple[str, list[str], list[list[str]]]:
    title = (
        "Graph runs (child `flexlink launch`): the lockstep check of Table V and Fig. 12 on the virtual rig"
    )
    header = ["run", "q_r MAE", "q_r RMSE", "q_r SSE", "q_f1 RMSE", "note"]
    rows = []
    if batch is not None:
        m = batch["metrics"]
        rows.append(
            [
                "batch, robust ADRC, default set",
                _cell(m["q_r"]["MAE"]),
                _cell(m["q_r"]["RMSE"]),
                _cell(m["q_r"]["SSE"]),
                _cell(m["q_f1"]["RMSE"]),
                "flexlink simulate",
            ]
        )
    for g in graph:
        if g.metrics is None:
            rows.append([g.name, "-", "-", "-", "-", g.error])
            continue
        m = g.metrics
        note = g.command
        if batch is not None and g.name.startswith("lockstep"):
            rel = abs(m["q_r"]["RMSE"] - batch["metrics"]["q_r"]["RMSE"]) / batch["metrics"]["q_r"]["RMSE"]
            note = f"q_r RMSE within {rel:.1e} of the batch run"
        rows.append(
            [
                g.name,
                _cell(m["q_r"]["MAE"]),
                _cell(m["q_r"]["RMSE"]),
                _cell(m["q_r"]["SSE"]),
                _cell(m["q_f1"]["RMSE"]),
                note,
            ]
        )
    return title, header, rows


TEXT_WIDTH = 110  # characters: the last column of a text table wraps to keep its lines within this


def text_table(title: str, header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows, strict=True)]
    widths[-1] = max(len(header[-1]), min(widths[-1], TEXT_WIDTH - sum(w + 2 for w in widths[:-1])))
    line = "  ".join
    out = [title, line(h.ljust(w) for h, w in zip(header, widths, strict=True)).rstrip()]
    for row in rows:
        last = textwrap.wrap(str(row[-1]), widths[-1]) or [""]
        cells = [str(c).ljust(w) for c, w in zip(row[:-1], widths, strict=False)]
        out.append(line([*cells, last[0]]).rstrip())
        out += [line([" " * w for w in widths[:-1]] + [more]) for more in last[1:]]
    return "\n".join(out) + "\n"


# --- the command -------------------------------------------------------------------------------------------
@dataclass
class Reproduction:
    what: tuple[str, ...]
    runs: dict[Run, dict[str, Any]]
    graph: list[GraphRun]
    seconds: float

    def tables(self) -> list[tuple[str, list[str], list[list[str]]]]:
        out = []
        for key, table in (("table2", "II"), ("table3", "III"), ("table4", "IV")):
            if key in self.what:
                out.append(sweep_table(self.runs, table))
        for key, table in (("table5", "V"), ("table6", "VI"), ("fig8", "fig8")):
            if key in self.what:
                out.append(metric_table(self.runs, table))
        if self.graph:
            out.append(graph_table(self.graph, self.batch_default()))
        return out

    def batch_default(self) -> dict[str, Any] | None:
        return next(
            (
                res
                for r, res in self.runs.items()
                if r.table == "V" and r.law == "robust_adrc" and r.preset == "default" and not r.params
            ),
            None,
        )

    def verdicts(self) -> list[Verdict]:
        """The verdicts of the runs, and the paper's contradictions that involve a table reproduced."""
        tables = {TABLE_OF[w] for w in self.what if w in TABLE_OF}
        return verdicts(self.runs, self.graph) + [
            v for v in paper_contradictions() if tables & set(re.findall(r"\b[IVX]+\b", v.source))]

    def json_lines(self) -> list[str]:
        lines = []
        for table, rows in PAPER.items():
            if _wanted(table, self.what):
                for key, printed in rows.items():
                    lines.append(
                        _dump(
                            {
                                "table": table,
                                "source": "paper",
                                "preset": None,
                                "params": {"law": key} if table in ("V", "VI") else {},
                                "metrics": _printed_metrics(table, key, printed),
                            }
                        )
                    )
        for r, res in self.runs.items():
            lines.append(
                _dump(
                    {
                        "table": r.table,
                        "source": "ours",
                        "preset": r.preset,
                        "params": {"law": r.law, **r.values},
                        "command": r.command(),
                        **{k: v for k, v in res.items() if k != "series"},
                    }
                )
            )
        for g in self.graph:
            lines.append(
                _dump(
                    {
                        "table": "fig12" if "rig" in g.name else "V",
                        "source": "ours",
                        "preset": None,
                        "params": g.params,
                        "graph": g.name,
                        "metrics": g.metrics,
                        "error": g.error or None,
                    }
                )
            )
        for v in self.verdicts():
            lines.append(
                _dump({"verdict": v.verdict, "claim": v.claim, "source": v.source, "evidence": v.evidence})
            )
        return lines


def _wanted(table: str, what: Sequence[str]) -> bool:
    return {"II": "table2", "III": "table3", "IV": "table4", "V": "table5", "VI": "table6"}[table] in what


def _printed_metrics(table: str, key: str, printed: Mapping) -> dict:
    if table in ("V", "VI"):
        return printed  # type: ignore[return-value]
    scale = TABLE_SCALE[table]  # a sweep row: {value: printed} -> RMSE in rad by column
    name = "Ks" if table == "IV" else "omega0"
    return {key: {f"{name}={v:g}": (None if x is None else x / scale) for v, x in printed.items()}}


def _dump(obj: Any) -> str:
    return json.dumps(_finite(obj), default=_plain, allow_nan=False)


def _finite(x: Any) -> Any:
    """JSON has no infinity: a diverged run's errors are null (its ``diverged`` field says why)."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _plain(x: Any) -> Any:
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.bool_):
        return bool(x)
    raise TypeError(f"not JSON: {type(x).__name__}")


def reproduce(
    what: Iterable[str] = WHAT,
    jobs: int | None = None,
    graph: bool = True,
    progress: Callable[[str], None] | None = None,
) -> Reproduction:
    """Run what ``what`` needs; ``graph`` False leaves out the graph runs (the lockstep check, Fig. 12)."""
    what = tuple(what) or WHAT
    unknown = [w for w in what if w not in WHAT]
    if unknown:
        raise ParameterError(f"reproduce: unknown {', '.join(unknown)}; choose among {', '.join(WHAT)}")
    jobs = jobs or os.cpu_count() or 1
    if jobs < 1:
        raise ParameterError(f"--jobs: must be >= 1, got {jobs}")
    start = time.monotonic()
    runs = plan(what)

    def tick(done: int, total: int) -> None:
        if progress:
            elapsed = time.monotonic() - start
            eta = elapsed / done * (total - done)
            progress(f"runs {done}/{total}, {elapsed:.0f} s, ETA {eta:.0f} s")

    results = run_all(runs, jobs, tick)
    graph_runs: list[GraphRun] = []
    if graph and "table5" in what:
        if progress:
            progress("the lockstep graph (Table V check)")
        graph_runs.append(lockstep_check())
    if graph and "fig12" in what:
        if progress:
            progress("Fig. 12 on the virtual rig (two realtime runs)")
        graph_runs += fig12()
    return Reproduction(what, results, graph_runs, time.monotonic() - start)


# --- report ------------------------------------------------------------------------------------------------
def _series_runs(rep: Reproduction, table: str, preset: str | None = None) -> list[tuple[Run, dict]]:
    return [
        (r, res)
        for r, res in rep.runs.items()
        if r.table == table and "series" in res and (preset is None or r.preset == preset)
    ]


def _label(r: Run) -> str:
    extra = ", ".join(f"{k}={v:g}" for k, v in r.params if k not in UNCERTAIN)
    return f"{LAW_TITLE[r.law]}, {r.preset} set" + (f", {extra}" if extra else "")


def _errors_figure(title: str, curves: Sequence[tuple[str, dict]], path: Path) -> Path:
    """Errors of q_r, q_f1, q_f2 (rows) for each curve, as Figs. 3-4 lay them out."""
    from flexlink.analysis.report import new_figure, save_figure

    fig, axes = new_figure(3, 1, title)
    for label, s in curves:
        t = np.asarray(s["t"])
        axes[0, 0].plot(t, np.asarray(s["q_r"]) - np.asarray(s["q_d"]), lw=0.8, label=label)
        for i, c in enumerate(COORDS[1:], start=1):
            if c in s:
                axes[i, 0].plot(t, s[c], lw=0.8, label=label)
    for i, c in enumerate(COORDS):
        axes[i, 0].set_ylabel(f"e {c} ({'rad' if c == 'q_r' else 'm'})")
    axes[0, 0].legend(fontsize=7, loc="upper right")
    save_figure(fig, path)
    return path


def _tracking_figure(title: str, s: dict, path: Path) -> Path:
    """Desired vs measured (left) and the error (right) of q_r, q_f1, q_f2, as Figs. 5-8 and 12."""
    from flexlink.analysis.report import new_figure, save_figure

    fig, axes = new_figure(3, 2, title)
    t = np.asarray(s["t"])
    for i, c in enumerate(COORDS):
        if c not in s:
            continue
        desired = np.asarray(s["q_d"]) if c == "q_r" else np.zeros_like(t)
        unit = "rad" if c == "q_r" else "m"
        axes[i, 0].plot(t, desired, "k--", lw=0.8, label="desired")
        axes[i, 0].plot(t, s[c], lw=0.9, label="measured")
        axes[i, 0].set_ylabel(f"{c} ({unit})")
        axes[i, 1].plot(t, np.asarray(s[c]) - desired, lw=0.8)
        axes[i, 1].set_ylabel(f"e {c} ({unit})")
    axes[0, 0].legend(fontsize=7)
    save_figure(fig, path)
    return path


def write_report(rep: Reproduction, directory: Path | str) -> Path:
    """``directory``/report.md: the tables, the verdicts and the figures (PNG) laid out like the paper's."""
    from flexlink.analysis.report import md_table

    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    figs: list[tuple[str, Path]] = []
    for preset in PRESETS:  # Figs. 3 and 4: the errors for a few values of the swept parameter
        for fig_no, table, name, what in (("3", "II", "omega0", "omega0"), ("4", "IV", "Ks", "Ks")):
            swept = _series_runs(rep, table, preset)
            if swept:
                curves = [(f"{name} = {r.values[name]:g}", res["series"]) for r, res in swept]
                title = f"Fig. {fig_no}: the effect of {what}, robust ADRC, {preset} set"
                path = _errors_figure(title, curves, out / f"fig{fig_no}_{preset}.png")
                figs.append((f"Fig. {fig_no}, {preset} set", path))
    for table, number in (("V", None), ("VI", "7"), ("fig8", "8")):
        for r, res in _series_runs(rep, table):
            fig_no = number or ("5" if r.law == "robust_adrc" else "6")
            name = f"fig{fig_no}_{r.law}_{r.preset}.png"
            figs.append(
                (
                    f"Fig. {fig_no}, {_label(r)}",
                    _tracking_figure(f"Fig. {fig_no}: {_label(r)}", res["series"], out / name),
                )
            )
    for k, g in enumerate(rep.graph):
        if "series" in g.extra:
            figs.append(
                (
                    f"Fig. 12, {g.name}",
                    _tracking_figure(
                        f"Fig. 12: {g.name} (not hardware tested)", g.extra["series"], out / f"fig12_{k}.png"
                    ),
                )
            )
    lines = [
        "# flexlink reproduce: Fareh et al., Robotica 2019, Sections 4-5",
        "",
        f"{len(rep.runs)} simulated runs and {len(rep.graph)} graph runs in {rep.seconds:.0f} s. Three rows "
        "per quantity: the paper's printed value, ours with the paper's parameters (`--preset paper`, the "
        "corrected law), ours with the default set. Every row is `flexlink simulate` with the parameters "
        "listed (`flexlink reproduce --json` prints the command of each). Modal coordinates: the paper's "
        "in rad, ours in m of tip deflection.",
        "",
        "## Verdicts",
        "",
    ]
    lines += md_table(
        ["claim", "source", "verdict", "evidence"],
        [[v.claim, v.source, f"**{v.verdict}**", v.evidence] for v in rep.verdicts()],
    )
    for title, header, rows in rep.tables():
        lines += [f"## {title}", ""] + md_table(header, rows)
    lines += ["## Figures", ""]
    for caption, path in figs:
        lines += [f"### {caption}", "", f"![{caption}]({path.name})", ""]
    report = out / "report.md"
    report.write_text("\n".join(lines) + "\n")
    return report
