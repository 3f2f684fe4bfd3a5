"""`flexlink reproduce`: the plan run, the tables, the verdicts and the JSON lines of one reproduction."""

from __future__ import annotations

import json
import math
import os
import re
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from flexlink.errors import ParameterError
from flexlink.provenance import calibration_s
from flexlink.reproduce.claims import Verdict, paper_contradictions, verdicts
from flexlink.reproduce.paper import PAPER, TABLE_OF, TABLE_SCALE, WHAT
from flexlink.reproduce.runs import GraphRun, Run, fig12, lockstep_check, plan, run_all
from flexlink.reproduce.tables import graph_table, metric_table, sweep_table


@dataclass
class Reproduction:
    what: tuple[str, ...]
    runs: dict[Run, dict[str, Any]]
    graph: list[GraphRun]
    seconds: float
    calibrations: tuple[float, float] | None = None  # the machine's speed before and after (provenance)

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
    before = calibration_s()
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
    return Reproduction(what, results, graph_runs, time.monotonic() - start, (before, calibration_s()))


