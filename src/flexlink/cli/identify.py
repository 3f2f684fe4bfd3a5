"""`flexlink identify`: the rig's arm and motor from recorded identification runs (flexlink.identify)."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

from flexlink.cli.args import parse_assignments
from flexlink.cli.batch import UNSTABLE
from flexlink.errors import ParameterError


def graph_values(graph: str) -> dict[str, dict[str, Any]]:
    """node -> the graph's parameters of it (a graph file is YAML: no ROS is imported)."""
    from flexlink.ros.tools.launcher import load_graph

    return {node: dict(v["ros__parameters"] or {}) for node, v in load_graph(graph).parameters.items()}


def start_parameters(bridge: dict[str, Any], assignments: list[str]) -> dict[str, Any]:
    """The bridge's parameters the fit starts from: its defaults, the graph's ``hardware_bridge`` values,
    then NAME=VALUE assignments."""
    from flexlink.hw.bridge import CORE_PARAMS
    from flexlink.params import validate

    names = {s.name for s in CORE_PARAMS}
    values = {k: v for k, v in bridge.items() if k in names}
    given = parse_assignments(assignments)
    unknown = sorted(set(given) - names)
    if unknown:
        raise ParameterError(f"unknown rig parameter(s) {', '.join(unknown)} (the bridge's: "
                             f"{', '.join(sorted(names))})")
    return validate(CORE_PARAMS, {**values, **given})


def cmd_identify(args: argparse.Namespace) -> int:
    import yaml

    from flexlink.identify import report
    from flexlink.identify.design import design, design_text
    from flexlink.identify.fit import identify
    from flexlink.identify.record import read_record
    from flexlink.identify.subspace import subspace_modes
    from flexlink.provenance import calibration_s, provenance

    bags = [a for a in args.inputs if "=" not in a]
    if not bags:
        raise ParameterError("identify: name at least one bag (and optionally NAME=VALUE rig parameters)")
    graph = graph_values(args.graph)
    start = start_parameters(graph.get("hardware_bridge", {}), [a for a in args.inputs if "=" in a])
    before = calibration_s()
    records = [read_record(bag, start["h"], args.namespace) for bag in bags]
    if sys.stderr.isatty():
        print(f"identify: fitting {sum(r.volts.size for r in records)} samples (about a minute)",
              file=sys.stderr)
    res = identify(records, start)
    gains = design(res, graph.get("eso", {}), graph.get("controller", {}), report.b_bracket(res))
    rows = report.crosscheck_rows(res, subspace_modes(records[0]))
    crosscheck = report.crosscheck_text(rows)
    made = provenance((before, calibration_s()))
    if args.json:
        print(json.dumps({**report.as_json(res), "design": report.design_json(gains),
                          "crosscheck": [[asdict(m), asdict(s) if s else None] for m, s in rows]}))
    else:
        print(report.text(res) + "\n" + crosscheck + "\n" + design_text(gains))
    if args.report is not None:
        print(f"wrote {report.write_report(res, gains, crosscheck, args.report, made)}", file=sys.stderr)
    if not gains.certified:
        print("identify: the designed gains are not certified over the identification's uncertainty: no "
              "params file written", file=sys.stderr)
        return UNSTABLE
    if args.write is not None:
        header = (f"# the rig identified by `flexlink identify {' '.join(args.inputs)}`: {made}\n"
                  "# load it over a graph: flexlink launch GRAPH --params-file THIS_FILE\n")
        args.write.write_text(header + yaml.safe_dump(report.params_file(res, gains), sort_keys=False))
        print(f"wrote {args.write}", file=sys.stderr)
    return 0


def add_identify(sub: Any) -> None:
    p = sub.add_parser(
        "identify", help="fit the rig's model to recorded identification runs, design its gains",
        epilog=f"exit status: 0 identified and the gains certified, 2 a bag refused (the reason is printed), "
               f"{UNSTABLE} the gains not certified")
    p.add_argument("inputs", nargs="+", metavar="BAG|NAME=VALUE",
                   help="recorded rig runs (hardware_bridge/status at every board sample), and the bridge "
                        "parameters the fit starts from or holds, e.g. L=0.419 C1=0.1284 (default: its "
                        "defaults, the FLEXGAGE/SRV02)")
    p.add_argument("--graph", default="virtual_robust_adrc",
                   help="the rig's graph: the fit starts from its hardware_bridge parameters, the design "
                        "keeps its eso and controller gains (default: virtual_robust_adrc)")
    p.add_argument("--namespace", help="the rig's namespace in the bags, if several")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.add_argument("--report", type=Path, metavar="DIR",
                   help="write DIR/report.md with measured against predicted response (time, frequency)")
    p.add_argument("--write", type=Path, metavar="PARAMS.yaml",
                   help="write the identified rig as a params file for flexlink launch --params-file")
    p.set_defaults(func=cmd_identify)
