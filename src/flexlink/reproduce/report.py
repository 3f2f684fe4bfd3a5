"""The report: report.md with the tables, the verdicts and Figs. 3-8, 12 as PNG."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from flexlink.reproduce.command import Reproduction
from flexlink.reproduce.paper import COORDS, LAW_TITLE, PRESETS, UNCERTAIN
from flexlink.reproduce.runs import Run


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
