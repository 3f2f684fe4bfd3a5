"""The commands without ROS: `model`, `simulate`, `reproduce`, `stability`."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from flexlink import reproduce
from flexlink.cli.args import gt0, jsonable, loop_arguments, parse_assignments, positive_int
from flexlink.control.laws import LAW_NAMES as LAWS
from flexlink.control.presets import PAPER
from flexlink.progress import StatusLine, eta_text

UNSTABLE = 3  # flexlink stability's exit status when the certificate's verdict is unstable


def cmd_model(args: argparse.Namespace) -> int:
    import numpy as np

    from flexlink.control.laws import satisfies_a2
    from flexlink.model.arm import ArmModel, ArmParameters

    params = ArmParameters.from_values(**parse_assignments(args.assignments))
    m = ArmModel(params)
    K = np.zeros((m.n, m.n))
    K[1:, 1:] = m.K_ff
    a2 = satisfies_a2(m.b, PAPER["b_min"], PAPER["b_max"])
    data = {
        "params": params.__dict__,
        "lambda": m.lam,
        "omega_clamped": m.omega_clamped,
        "omega_free": m.omega_free,
        "I_t": m.I_t,
        "M_r_star": m.M_r_star,
        "b": m.b,
        "M": m.mass_matrix(np.zeros(m.n)),
        "K": K,
        "a2_paper_band": a2,
    }
    if args.json:
        print(json.dumps({k: jsonable(v) for k, v in data.items()}))
        return 0
    print("arm: " + ", ".join(f"{k}={v:g}" for k, v in params.__dict__.items()))
    print(f"{'mode':>4} {'lambda':>10} {'clamped rad/s':>14} {'Hz':>8} {'free rad/s':>11} {'Hz':>8}")
    for i, (lam, wc, wf) in enumerate(zip(m.lam, m.omega_clamped, m.omega_free, strict=True), 1):
        print(f"{i:>4} {lam:10.6f} {wc:14.4f} {wc / (2 * math.pi):8.3f} {wf:11.4f} {wf / (2 * math.pi):8.3f}")
    print(
        f"I_t = {m.I_t:.6g} kg m^2, M_r* = {m.M_r_star:.6g} kg m^2, "
        f"b = 1/M_r* = {m.b:.6g} 1/(kg m^2) (eq. 12)"
    )
    verdict = "contains" if a2 else "does NOT contain"
    print(
        f"the paper's [b_min, b_max] = [{PAPER['b_min']:g}, {PAPER['b_max']:g}] {verdict} b "
        "(assumption A2, eq. 23)"
    )
    return 0


def _sim_progress(status: StatusLine, label: str, duration: float) -> Callable[[float], None]:
    start = time.monotonic()

    def show(t: float) -> None:
        wall = time.monotonic() - start
        status.show(f"{label}: sim time {eta_text(t, duration, t / wall if t > 0 and wall > 0 else None)}")

    return show


def cmd_simulate(args: argparse.Namespace) -> int:
    import numpy as np

    from flexlink.metrics import print_table
    from flexlink.sim import SIM_PARAMS, run

    values = parse_assignments(args.assignments)
    if args.duration is not None:
        values["duration"] = args.duration
    if args.compare:
        runs = [(law, "default") for law in LAWS] + [("robust_adrc", "paper")]
    else:
        runs = [(args.law, args.preset)]
    status = StatusLine("simulate")
    duration = float(values.get("duration", next(p.default for p in SIM_PARAMS if p.name == "duration")))
    results = {}
    for law, preset in runs:
        label = f"{law}, {preset} set" if args.compare else law
        show = _sim_progress(status, label, duration) if status.active else None
        results[label] = run(law, preset, progress=show, **values)
    status.clear()
    if args.json:
        out = [
            {
                "law": r.config.law,
                "preset": r.config.preset,
                "metrics": r.metrics(),
                "estimation": r.estimation(),
                "saturated_fraction": float(np.mean(r.saturated)),
            }
            for r in results.values()
        ]
        print(json.dumps(out[0] if len(out) == 1 else {"runs": out}, default=jsonable))
        return 0
    first = next(iter(results.values()))
    print(
        f"default experiment: {first.config.trajectory['profile']} {first.config.trajectory['q0']:g} -> "
        f"{first.config.trajectory['q1']:.4g} rad, {first.config.sim['duration']:g} s at "
        f"{1 / first.config.sim['h']:g} Hz; MAE = max |error|, OS and ST (2 % band) of q_r, "
        "SSE = mean |error| "
        "over the last 1 s; modal coordinates in m of tip deflection"
    )
    rows = {name: r.metrics() for name, r in results.items()}
    if args.compare:
        rows.update({"paper Table V, robust ADRC": reproduce.PAPER["V"]["robust_adrc"],
                     "paper Table V, trad. ADRC": reproduce.PAPER["V"]["ladrc"]})
    print_table(rows)
    return 0


def _reproducible(name: str) -> str:
    """One WHAT of ``flexlink reproduce`` (a type, not choices: argparse checks an empty list of a nargs="*"
    positional against its choices, which then had to list [] among them)."""
    if name not in reproduce.WHAT:
        raise argparse.ArgumentTypeError(f"unknown {name!r}; known: {', '.join(reproduce.WHAT)}")
    return name


def cmd_reproduce(args: argparse.Namespace) -> int:
    status = StatusLine("reproduce")
    rep = reproduce.reproduce(args.what, jobs=args.jobs, graph=not args.no_graph,
                              progress=status.show if status.active else None)
    status.clear()
    if args.json:
        print("\n".join(rep.json_lines()))
    else:
        for title, header, rows in rep.tables():
            print(reproduce.text_table(title, header, rows))
        verdicts = rep.verdicts()
        print(reproduce.text_table("Verdicts", ["verdict", "claim", "source", "evidence"],
                                   [[v.verdict, v.claim, v.source, v.evidence] for v in verdicts]))
        print(f"{len(rep.runs)} simulated runs, {len(rep.graph)} graph runs, {rep.seconds:.0f} s")
    if args.report:
        report = reproduce.write_report(rep, args.report)
        print(f"report: {report}", file=sys.stderr)
    return 0  # a report: the verdicts are in the output, not in the exit code


def cmd_stability(args: argparse.Namespace) -> int:
    from flexlink.control.stability import certify
    from flexlink.sim import RunConfig

    config = RunConfig.from_values(args.law, args.preset, **parse_assignments(args.assignments))
    certificate = certify(config, args.delay)
    print(json.dumps(certificate.to_json()) if args.json else certificate.table())
    return 0 if certificate.stable else UNSTABLE  # a script can gate on the verdict


def add_model(sub: Any) -> None:
    p = sub.add_parser("model", help="modal data of the configured arm")
    p.add_argument(
        "assignments",
        nargs="*",
        metavar="NAME=VALUE",
        help="arm parameters: I_M, L, rho, EI, Mc, Ic, rc, modes, zeta (default: Table I)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_model)


def add_simulate(sub: Any) -> None:
    p = sub.add_parser("simulate", help="batch closed loop without ROS")
    loop_arguments(p, "any arm, ESO, law, trajectory or run parameter, e.g. Ks=0.02 Mc=0.5 noise_std=1e-4")
    p.add_argument("--duration", type=gt0, help="simulated time [s] (default 10)")
    p.add_argument(
        "--compare",
        action="store_true",
        help="run the three laws and robust ADRC with the paper's set, next to the paper's Table V",
    )
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_simulate)


def add_reproduce(sub: Any) -> None:
    p = sub.add_parser("reproduce", help="the paper's Tables II-VI, Figs. 3-8 and 12 next to ours, verdicts")
    p.add_argument("what", nargs="*", type=_reproducible, metavar="WHAT",
                   help=f"what to reproduce, among {', '.join(reproduce.WHAT)} (default: all)")
    p.add_argument("--report", type=Path, metavar="DIR", help="write DIR/report.md, the tables and figures")
    p.add_argument("--json", action="store_true", help="one JSON object per run, paper value and verdict")
    p.add_argument("--jobs", type=positive_int, help="processes for the simulated runs (default: the CPUs)")
    p.add_argument("--no-graph", action="store_true",
                   help="leave out the runs through the node graph (the Table V lockstep check, Fig. 12)")
    p.set_defaults(func=cmd_reproduce)


def add_stability(sub: Any) -> None:
    p = sub.add_parser("stability", help="closed-loop stability certificate of the linearised sampled loop",
                       epilog=f"exit status: 0 stable, {UNSTABLE} unstable, 2 refused input")
    loop_arguments(p, "any arm, ESO or law parameter, and h, as for simulate, e.g. kf=20 zeta=0.03 phi=0.05")
    p.add_argument(
        "--delay", type=int, default=0, help="extra samples of computation delay (0: the batch loop's timing)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.set_defaults(func=cmd_stability)
