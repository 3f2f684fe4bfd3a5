"""`flexlink identify`: the rig's arm and motor from recorded identification runs (flexlink.identify)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from flexlink.cli.args import parse_assignments
from flexlink.errors import ParameterError


def start_parameters(graph: str | None, assignments: list[str]) -> dict[str, Any]:
    """The bridge's parameters the fit starts from: its defaults, the graph's ``hardware_bridge`` values
    (if a graph is named), then NAME=VALUE assignments."""
    from flexlink.hw.bridge import CORE_PARAMS
    from flexlink.params import validate

    names = {s.name for s in CORE_PARAMS}
    values: dict[str, Any] = {}
    if graph is not None:
        from flexlink.ros.tools.launcher import load_graph  # a graph file is YAML: no ROS is imported

        loaded = load_graph(graph).parameters.get("hardware_bridge", {}).get("ros__parameters", {})
        values.update({k: v for k, v in loaded.items() if k in names})
    given = parse_assignments(assignments)
    unknown = sorted(set(given) - names)
    if unknown:
        raise ParameterError(f"unknown rig parameter(s) {', '.join(unknown)} (the bridge's: "
                             f"{', '.join(sorted(names))})")
    return validate(CORE_PARAMS, {**values, **given})


def cmd_identify(args: argparse.Namespace) -> int:
    import yaml

    from flexlink.identify import report
    from flexlink.identify.fit import identify
    from flexlink.identify.record import read_record
    from flexlink.provenance import calibration_s, provenance

    bags = [a for a in args.inputs if "=" not in a]
    if not bags:
        raise ParameterError("identify: name at least one bag (and optionally NAME=VALUE rig parameters)")
    start = start_parameters(args.graph, [a for a in args.inputs if "=" in a])
    before = calibration_s()
    records = [read_record(bag, start["h"], args.namespace) for bag in bags]
    if sys.stderr.isatty():
        print(f"identify: fitting {sum(r.volts.size for r in records)} samples (about a minute)",
              file=sys.stderr)
    res = identify(records, start)
    made = provenance((before, calibration_s()))
    if args.json:
        print(json.dumps(report.as_json(res)))
    else:
        print(report.text(res))
    if args.write is not None:
        header = (f"# the rig identified by `flexlink identify {' '.join(args.inputs)}`: {made}\n"
                  "# load it over a graph: flexlink launch GRAPH --params-file THIS_FILE\n")
        args.write.write_text(header + yaml.safe_dump(report.params_file(res), sort_keys=False))
        print(f"wrote {args.write}", file=sys.stderr)
    if args.report is not None:
        print(f"wrote {report.write_report(res, args.report, made)}", file=sys.stderr)
    return 0


def add_identify(sub: Any) -> None:
    p = sub.add_parser("identify", help="fit the rig's arm and motor model to recorded identification runs",
                       epilog="exit status: 0 identified, 2 a bag refused (the reason is printed)")
    p.add_argument("inputs", nargs="+", metavar="BAG|NAME=VALUE",
                   help="recorded rig runs (hardware_bridge/status at every board sample), and the bridge "
                        "parameters the fit starts from or holds, e.g. L=0.419 C1=0.1284 (default: its "
                        "defaults, the FLEXGAGE/SRV02)")
    p.add_argument("--graph", help="take the starting parameters from this graph's hardware_bridge")
    p.add_argument("--namespace", help="the rig's namespace in the bags, if several")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.add_argument("--report", type=Path, metavar="DIR",
                   help="write DIR/report.md with measured against predicted response (time, frequency)")
    p.add_argument("--write", type=Path, metavar="PARAMS.yaml",
                   help="write the identified rig as a params file for flexlink launch --params-file")
    p.set_defaults(func=cmd_identify)
