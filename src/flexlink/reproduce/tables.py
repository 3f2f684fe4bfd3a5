"""The tables as the paper lays them out (same rows, columns, units and scale factors), and as text."""

from __future__ import annotations

import math
import textwrap
from collections.abc import Mapping, Sequence
from typing import Any

from flexlink.reproduce.claims import sweep
from flexlink.reproduce.paper import (
    COORDS,
    KS_BEYOND,
    KS_PAPER,
    LAW_TITLE,
    OMEGA0_BEYOND,
    OMEGA0_PAPER,
    PAPER,
    PRESETS,
    TABLE_SCALE,
    TABLE_UNIT,
    UNCERTAIN,
)
from flexlink.reproduce.runs import GraphRun, Run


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
    header = ["run", "q_r MAE", "q_r RMSE", "q_r SSE", "q_f1 RMSE", "torque change per sample, RMS (N m)",
              "chatter (N m)", "note"]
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
                "-",
                _cell(batch["chatter_Nm"]),
                "flexlink simulate",
            ]
        )
    for g in graph:
        if g.metrics is None:
            rows.append([g.name, "-", "-", "-", "-", "-", "-", g.error])
            continue
        torque = g.extra.get("torque")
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
                _cell(torque["step_rms"]) if torque else "-",
                _cell(torque["chatter"]) if torque else "-",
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


