"""The analysis report: PNG figures in the manner of the paper's Figs. 5-7 and a Markdown file with tables.

Per run: ``<run>_tracking.png`` (desired vs measured and error for q_r, q_f1, q_f2, a 3x2 grid),
``<run>_torque.png`` (unsaturated and applied hub torque), ``<run>_disturbance.png`` (f_hat) and
``<run>_sliding.png`` (s); a figure whose topic is not in the bag is skipped and the report says so.
Parameter changes from /parameter_events and law switches are drawn as labelled vertical lines.
``report.md`` has one table per coordinate with a row per run, the estimation table (``--eso``), the
sample counts, the parameter changes, the notes of the loader and the figures. matplotlib runs headless
(Agg backend); it is imported only when a report is written.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from flexlink.analysis.errors import AnalysisError
from flexlink.analysis.evaluate import Result
from flexlink.scene import ArmScene
from flexlink.viewer import write_scene_mcap

METRICS = ("MAE", "RMSE", "OS", "ST", "SSE")
_UNITS = {"q_r": "rad"}  # modal coordinates: m of tip deflection (tip-normalised shape functions)
_MARK = {"color": "tab:red", "linestyle": "--", "linewidth": 0.8, "alpha": 0.8}
TREND_S = 0.02  # window of the torque's trend line [s]
SCENE_MAGNIFICATION = 20.0  # the scene's drawn deflection over the true one (as flexlink view's default)


def fmt(value: float | None) -> str:
    """Three significant digits; "-" for a missing value (as `flexlink simulate` prints)."""
    return "-" if value is None or (isinstance(value, float) and np.isnan(value)) else f"{value:.3g}"


def moving_mean(y: np.ndarray, window: int) -> np.ndarray:
    """Centred mean over ``window`` samples, ignoring NaN (the switching torque chatters per sample)."""
    ok = np.isfinite(y)
    kernel = np.ones(window)
    total = np.convolve(np.where(ok, y, 0.0), kernel, mode="same")
    count = np.convolve(ok.astype(float), kernel, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / count, np.nan)


def _slug(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", label)


def _marks(result: Result) -> list[tuple[float, str]]:
    """Vertical marks: parameter changes ("node: name = value") and law switches after the first law."""
    marks = [(c.t, f"{c.node.lstrip('/')}: {c.name} = {c.value:g}" if isinstance(c.value, float)
              else f"{c.node.lstrip('/')}: {c.name} = {c.value}") for c in result.run.parameter_changes]
    marks += [(t, f"law -> {law}") for t, law in result.run.laws[1:]]
    return marks


def _mark(axes: Sequence[Any], marks: list[tuple[float, str]], labelled: Any) -> None:
    for ax in axes:
        for t, _ in marks:
            ax.axvline(t, **_MARK)
    for t, text in marks:
        labelled.annotate(text, xy=(t, 1.0), xycoords=("data", "axes fraction"), xytext=(-2, -3),
                          textcoords="offset points", rotation=90, ha="right", va="top", fontsize=7,
                          color=_MARK["color"], bbox={"facecolor": "white", "alpha": 0.7, "edgecolor": "none",
                                                      "pad": 1})


def new_figure(rows: int, cols: int, title: str) -> tuple[Any, np.ndarray]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(rows, cols, figsize=(11, 2.6 * rows + 0.6), sharex=True, squeeze=False)
    fig.suptitle(title, fontsize=11)
    return fig, axes


def save_figure(fig: Any, path: Path) -> None:
    import matplotlib.pyplot as plt

    for ax in fig.axes:
        ax.grid(True, alpha=0.3)
    fig.axes[-1].set_xlabel("t (s)")
    if len(fig.axes) > 1 and fig.axes[-2].get_subplotspec().is_last_row():
        fig.axes[-2].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def scene_file(label: str) -> str:
    """The name of a run's scene MCAP in the report directory."""
    return f"{_slug(label)}_scene.mcap"


def figures(result: Result, label: str, directory: Path) -> tuple[list[Path], list[str]]:
    """Write the figures of one run; returns their paths and what was skipped (and why)."""
    run, slug = result.run, _slug(label)
    marks = _marks(result)
    written, skipped = [], []
    coords = ["q_r"] + [f"q_f{i}" for i in range(1, min(run.q.shape[1], 3))]
    fig, axes = new_figure(len(coords), 2, f"{label}: desired vs measured, and error e = measured - desired")
    desired = np.where(run.aligned, run.reference["position"], np.nan)
    for i, name in enumerate(coords):
        unit = _UNITS.get(name, "m")
        d = desired if i == 0 else np.where(run.aligned, 0.0, np.nan)
        axes[i, 0].plot(run.t, d, label="desired", color="black", linewidth=1.0, linestyle="--")
        axes[i, 0].plot(run.t, run.q[:, i], label="measured", color="tab:blue", linewidth=1.0)
        axes[i, 0].set_ylabel(f"{name} ({unit})")
        axes[i, 1].plot(run.t, run.q[:, i] - d, color="tab:orange", linewidth=0.8)
        axes[i, 1].set_ylabel(f"e {name} ({unit})")
    axes[0, 0].legend(loc="lower right", fontsize=8)
    _mark(axes.flat, marks, axes[0, 0])
    written.append(directory / f"{slug}_tracking.png")
    save_figure(fig, written[-1])

    fig, axes = new_figure(1, 1, f"{label}: hub torque")
    ax = axes[0, 0]
    ax.plot(run.t, run.tau, label="applied (joint_states effort)", color="tab:blue", linewidth=0.6)
    window = max(1, round(TREND_S / float(np.median(np.diff(run.t)))))
    ax.plot(run.t, moving_mean(run.tau, window), label=f"applied, {TREND_S * 1e3:g} ms mean", color="black",
            linewidth=1.0)
    if run.status is not None:
        limited = np.where(run.status["saturated"], run.status["tau_unsaturated"], np.nan)
        ax.plot(run.t, limited, ".", label="unsaturated, where the limit acted (controller/status)",
                color="tab:red", markersize=2)
    ax.set_ylabel("tau (N m)")
    ax.legend(loc="lower right", fontsize=8)
    _mark([ax], marks, ax)
    written.append(directory / f"{slug}_torque.png")
    save_figure(fig, written[-1])
    # the arm for Foxglove (flexlink.viewer): linked from report.md, not drawn in it
    write_scene_mcap(directory / scene_file(label), ArmScene.of(run.arm()), run.stamp_ns, run.q, desired,
                     magnification=SCENE_MAGNIFICATION)

    for series, role, column, ylabel, what, stem in (
        (run.eso, "eso/estimate", "f_hat", "f_hat (rad/s^2)", "estimated total disturbance", "disturbance"),
        (run.status, "controller/status", "s", "s (rad/s)", "sliding variable s = de + lambda e", "sliding"),
    ):
        if series is None:
            skipped.append(f"{stem} figure skipped: no {role} in the bag")
            continue
        fig, axes = new_figure(1, 1, f"{label}: {what}")
        axes[0, 0].plot(run.t, series[column], color="tab:green", linewidth=0.8)
        axes[0, 0].set_ylabel(ylabel)
        _mark([axes[0, 0]], marks, axes[0, 0])
        written.append(directory / f"{slug}_{stem}.png")
        save_figure(fig, written[-1])
    return written, skipped


def md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header),
            *("| " + " | ".join(row) + " |" for row in rows), ""]


def labels(results: Sequence[Result]) -> list[str]:
    """A distinct label per run: the bag's directory name (numbered when two runs share one)."""
    names = [Path(r.run.bag).name or r.run.bag for r in results]
    return [n if names.count(n) == 1 else f"{n} ({i + 1})" for i, n in enumerate(names)]


def markdown(results: Sequence[Result], figs: dict[str, list[Path]], skipped: dict[str, list[str]]) -> str:
    """The text of report.md; ``figs`` and ``skipped`` are keyed by run label."""
    names = labels(results)
    lines = ["# flexlink run analysis", "",
             "Table V metrics of each recorded run (errors e = measured - desired; desired modal coordinates "
             "0): MAE = max |e|, RMSE, OS = overshoot in % of the move, ST = time from the first sample "
             "after which q_r stays within 2 % of the move, SSE = mean |e| over the last 1 s. Modal "
             "coordinates in m of tip deflection. Definitions: docs/analysis.md.", "", "## Runs", ""]
    lines += md_table(
        ["run", "bag", "law", "duration (s)", "samples", "with reference", "with eso/estimate",
         "with controller/status"],
        [[n, f"`{r.run.bag}`", r.run.law or "-", f"{r.run.t[-1]:.3f}",
          *(str(r.run.samples().get(k, "-")) for k in ("joint_states", "reference", "eso/estimate",
                                                       "controller/status"))]
         for n, r in zip(names, results, strict=True)])
    lines += ["## Table V", ""]
    coords = list(dict.fromkeys(c for r in results for c in r.metrics))
    for coord in coords:
        unit = _UNITS.get(coord, "m")
        lines += [f"### {coord}", ""]
        lines += md_table(["run", f"MAE ({unit})", f"RMSE ({unit})", "OS (%)", "ST (s)", f"SSE ({unit})"],
                          [[n, *(fmt(r.metrics.get(coord, {}).get(m)) for m in METRICS)]
                           for n, r in zip(names, results, strict=True)])
    est = [(n, r.estimation) for n, r in zip(names, results, strict=True) if r.estimation is not None]
    if est:
        lines += ["## Estimation (offline ESO on the recorded q_r and applied torque)", "",
                  "RMSE of x1_hat vs the recorded q_r and of x2_hat vs the recorded dq_r, for the core ESO "
                  "run offline at each bandwidth (b0 as shown), and for the online ESO as recorded.", ""]
        rows = []
        for n, e in est:
            b0 = ", ".join(f"{v:.4g}" for v in e["b0"])
            rows += [[n, "offline", f"{o['omega0']:g}", b0, fmt(o["x1"]), fmt(o["x2"]), str(e["samples"])]
                     for o in e["offline"]]
            if e["online"] is not None:
                on = e["online"]
                rows.append([n, "online (recorded)", ", ".join(f"{w:g}" for w in on["omega0"]), "-",
                             fmt(on["x1"]), fmt(on["x2"]), str(on["samples"])])
        lines += md_table(["run", "estimate", "omega0 (rad/s)", "b0", "x1 RMSE (rad)", "x2 RMSE (rad/s)",
                           "samples"], rows)
    changes = [[n, f"{c.t:.3f}", c.node, c.name, str(c.value)]
               for n, r in zip(names, results, strict=True) for c in r.run.parameter_changes]
    lines += ["## Parameter changes (/parameter_events)", ""]
    header = ["run", "t (s)", "node", "parameter", "new value"]
    lines += md_table(header, changes) if changes else ["none", ""]
    notes = [f"- {n}: {note}" for n, r in zip(names, results, strict=True)
             for note in (*r.run.notes, *skipped.get(n, []))]
    if notes:
        lines += ["## Notes", "", *notes, ""]
    for n, r in zip(names, results, strict=True):
        lines += [f"## Figures: {n}", ""]
        lines += [line for p in figs.get(n, []) for line in (f"![{p.stem}]({p.name})", "")]
        lines += [f"3D scene of the arm (deflection drawn x{SCENE_MAGNIFICATION:g}), for the Foxglove app's "
                  f"Open local file: [{scene_file(n)}]({scene_file(n)})", ""]
        if r.run.summary:
            lines += [f"Run summary of the plant ({r.run.topics.get('diagnostics', 'diagnostics')}):", ""]
            lines += md_table(["key", "value"], [[k, v] for k, v in r.run.summary.items()])
    return "\n".join(lines).rstrip("\n") + "\n"


def write_report(results: Sequence[Result], directory: Path | str) -> Path:
    """Write the figures and report.md of ``results`` into ``directory`` (created); returns report.md."""
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
        figs, skipped = {}, {}
        for label, result in zip(labels(results), results, strict=True):
            figs[label], skipped[label] = figures(result, label, directory)
        path = directory / "report.md"
        path.write_text(markdown(results, figs, skipped))
    except OSError as exc:
        raise AnalysisError(f"--report {directory}: cannot write the report: {exc}") from None
    return path
