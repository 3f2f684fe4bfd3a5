"""`flexlink analyze BAG [BAG ...]`: Table V of recorded runs side by side, offline re-estimation, report.

    flexlink analyze BAG [BAG ...] [--report DIR] [--json] [--eso omega0=LIST] [--b0 VALUE] [--namespace NS]

``--json`` prints ``{"runs": [{"bag", "law", "metrics": {"q_r": {"MAE", "RMSE", "OS", "ST", "SSE"},
"q_f1": {...}, "q_f2": {...}}, "samples": {...}[, "estimation": {...}]}]}``; progress and notes go to
stderr. Refused input raises AnalysisError (not a bag, a required topic absent, a damaged file; an
InputError) or ParameterError (a bad option): exit code 2. The `flexlink` CLI adds the subcommand with
:func:`register`; ``python -m flexlink.analysis.command BAG ...`` runs it on its own.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from flexlink.errors import ParameterError
from flexlink.progress import StatusLine

if TYPE_CHECKING:
    from flexlink.analysis.evaluate import Result

#: the paper's Table III bandwidths [rad/s] are 150, 200, 250; any positive list is accepted.
ESO_OPTION = "omega0="


def parse_omega0s(text: str) -> list[float]:
    """``omega0=150,200,250`` -> [150.0, 200.0, 250.0]; ParameterError for anything else."""
    if not text.startswith(ESO_OPTION):
        raise ParameterError(f"--eso: expected omega0=LIST (e.g. omega0=150,200,250), got {text!r}")
    try:
        values = [float(v) for v in text[len(ESO_OPTION):].split(",")]
    except ValueError:
        raise ParameterError(f"--eso: omega0 values must be numbers, got {text!r}") from None
    bad = [v for v in values if not v > 0 or v == float("inf")]
    if bad:
        raise ParameterError(f"--eso: omega0 must be finite and > 0 rad/s, got {bad[0]:g}")
    return values


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``analyze`` subcommand to ``subparsers`` (an argparse subparsers action)."""
    p = subparsers.add_parser(
        "analyze", help="Table V metrics, re-estimation and report of recorded runs (bags)",
        description=__doc__.splitlines()[0])
    p.add_argument("bags", nargs="+", metavar="BAG", help="rosbag2 bag directory (or .mcap file)")
    p.add_argument("--report", metavar="DIR", help="write figures and report.md into DIR")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of tables")
    p.add_argument("--eso", metavar="omega0=LIST",
                   help="re-run the paper's ESO (no modes' pull) offline for each bandwidth, e.g. "
                        "omega0=150,200,250")
    p.add_argument("--b0", type=float, help="b0 of the offline ESO (default: as recorded on eso/estimate)")
    p.add_argument("--namespace", metavar="NS",
                   help="analyse the graph in namespace NS when a bag holds several (e.g. /arm1)")
    p.set_defaults(func=cmd_analyze)
    return p


def _progress(status: StatusLine, bag: str) -> Any:
    """Progress of a long read or re-estimation on the terminal's status line; nothing off a terminal."""
    return lambda text: status.show(f"{bag}: {text}")


def _print_text(results: Sequence[Result]) -> None:
    from flexlink.analysis.report import fmt, labels
    from flexlink.metrics import print_table

    names = labels(results)
    for name, r in zip(names, results, strict=True):
        s = r.run.samples()
        print(f"{name}: {r.run.bag}, law {r.run.law or 'unknown'}, {r.run.t[-1]:.3f} s, "
              + ", ".join(f"{v} {k}" for k, v in s.items()))
        for c in r.run.parameter_changes:
            print(f"  t = {c.t:.3f} s: {c.node} set {c.name} = {c.value}")
        for note in r.run.notes:
            print(f"  note: {note}")
    print("\nMAE = max |e|, OS in % of the move, ST: 2 % band from the first sample, SSE = mean |e| over "
          "the last 1 s; modal coordinates in m of tip deflection")
    print_table(dict(zip(names, (r.metrics for r in results), strict=True)))
    if any(r.estimation is not None for r in results):
        print(f"\n{'estimation':<28}{'omega0 (rad/s)':>16}{'x1 RMSE (rad)':>16}{'x2 RMSE (rad/s)':>17}")
        for name, r in zip(names, results, strict=True):
            e = r.estimation
            for o in e["offline"]:
                print(f"{name + ' offline':<28}{o['omega0']:>16g}{fmt(o['x1']):>16}{fmt(o['x2']):>17}")
            on = e["online"]
            if on is not None:
                w = ", ".join(f"{v:g}" for v in on["omega0"])
                print(f"{name + ' online':<28}{w:>16}{fmt(on['x1']):>16}{fmt(on['x2']):>17}")


def cmd_analyze(args: argparse.Namespace) -> int:
    """Handler of `flexlink analyze`; returns the exit code (0), raises AnalysisError / ParameterError."""
    from flexlink.analysis.evaluate import analyze
    from flexlink.analysis.load import load_run
    from flexlink.analysis.report import write_report

    omega0s = parse_omega0s(args.eso) if args.eso is not None else []
    if args.b0 is not None and not 0 < args.b0 < float("inf"):
        raise ParameterError(f"--b0: must be finite and > 0 rad/(N m s^2), got {args.b0:g}")
    if args.b0 is not None and not omega0s:
        raise ParameterError("--b0: only used with --eso omega0=LIST")
    results = []
    status = StatusLine("flexlink analyze")
    for bag in args.bags:
        progress = _progress(status, bag)
        run = load_run(bag, namespace=args.namespace, progress=progress)
        if omega0s and run.t.size >= 200_000:
            progress(f"re-estimating with omega0 = {', '.join(f'{w:g}' for w in omega0s)} rad/s")
        results.append(analyze(run, omega0s, args.b0))
    status.clear()
    if args.report is not None:
        path = write_report(results, args.report)
        print(f"flexlink analyze: report written to {path}", file=sys.stderr)
    if args.json:
        for r in results:
            for note in r.run.notes:
                print(f"flexlink analyze: {r.run.bag}: note: {note}", file=sys.stderr)
        print(json.dumps({"runs": [r.to_json() for r in results]}))
    else:
        _print_text(results)
    return 0

