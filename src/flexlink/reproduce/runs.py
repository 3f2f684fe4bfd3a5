"""The runs: one simulated run per row (:func:`execute`, in a process pool) and the graph runs through
``flexlink launch`` in a child process (the Table V check in the lockstep graph, Fig. 12 on the virtual
rig)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tempfile
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flexlink.errors import ModelError
from flexlink.reproduce.paper import (
    CHATTER_WINDOW,
    COORDS,
    KS_BEYOND,
    KS_FIG4,
    KS_PAPER,
    OMEGA0_BEYOND,
    OMEGA0_FIG3,
    OMEGA0_PAPER,
    PRESETS,
    UNCERTAIN,
)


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


#: Section 5's experiment: the paper's parameters on the virtual FLEXGAGE rig (its b = 435), relay law,
#: on the paper's ESO (no modes' pull; the rig graph's omega0)
FIG12_PAPER = {"epsilon": 0.8, "b_min": 5e-3, "b_max": 10.0, "lambda": 0.2, "Ks": 0.04, "phi": 0.0, "kf": 0.0}
FIG12_PAPER_ESO = {"observer_modes": 0}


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
        eso.update(FIG12_PAPER_ESO, b0=b_hat(FIG12_PAPER["b_min"], FIG12_PAPER["b_max"]))
        sets = (("paper experiment set (Section 5)", paper), ("default virtual rig set", shipped))
        for name, graph in sets:
            path = Path(tmp) / f"fig12_{len(runs)}.yaml"
            bag = Path(tmp) / f"fig12_{len(runs)}_bag"
            path.write_text(yaml.safe_dump(graph))
            params = dict(graph["parameters"]["controller"]["ros__parameters"])
            params.update({f"eso.{k}": graph["parameters"]["eso"]["ros__parameters"][k]
                           for k in ("b0", "observer_modes")})
            g = GraphRun(
                f"virtual rig, {name}",
                f"flexlink launch virtual_robust_adrc --duration {duration:g} (controller as listed)",
                params,
            )
            args = ["--duration", f"{duration:g}", "--record", str(bag)]
            result, g.error = _launch(path, args, timeout=120 + duration)
            if result is not None:
                from flexlink.analysis.load import load_run

                g.metrics = result["metrics"]
                run = load_run(bag)
                g.extra["series"] = _bag_series(run)
                g.extra["torque"] = torque_figures(run.tau[run.aligned],
                                                   graph["parameters"]["eso"]["ros__parameters"]["h"])
            runs.append(g)
    return runs


def torque_figures(tau: np.ndarray, h: float) -> dict[str, float]:
    """What a run asks of the motor, per sample of ``h`` [s]: the torque change per sample, RMS over the
    run (``step_rms``) and its mean absolute value at rest (``chatter``), the largest torque (N m)."""
    tau = tau[np.isfinite(tau)]
    return {"step_rms": float(np.sqrt(np.mean(np.diff(tau) ** 2))), "chatter": chatter(tau, h),
            "max_abs": float(np.max(np.abs(tau)))}


def _bag_series(run: Any) -> dict[str, list[float]]:
    a = run.aligned
    step = 5  # 200 points per second
    return {
        "t": run.t[a][::step].tolist(),
        "q_d": run.reference["position"][a][::step].tolist(),
        **{c: run.q[a][::step, i].tolist() for i, c in enumerate(COORDS) if i < run.q.shape[1]},
        "tau": run.tau[a][::step].tolist(),
    }


def _installed_graph(name: str) -> Path:
    from flexlink.ros.tools.launcher import resolve_graph  # the launcher module imports no rclpy

    return resolve_graph(name)


