"""Generate the parameter tables of docs/nodes.md from the nodes' ParamSpecs (the one declaration).

    .venv/bin/python tools/param_table.py          rewrite the tables in docs/nodes.md
    .venv/bin/python tools/param_table.py --check  exit 1 if docs/nodes.md is out of date

Each table sits between ``<!-- BEGIN params:NODE -->`` and ``<!-- END params:NODE -->``.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Iterable
from pathlib import Path

from flexlink.control import ESO_PARAMS
from flexlink.params import ParamSpec
from flexlink_control import controller_node, eso_node, trajectory_node
from flexlink_hw import bridge_node
from flexlink_sim import plant_node

DOC = Path(__file__).resolve().parents[1] / "docs" / "nodes.md"

NODES: dict[str, tuple[tuple[ParamSpec, ...], Iterable[str]]] = {
    "plant": (plant_node.PLANT_PARAMS, plant_node.READ_ONLY),
    "eso": (ESO_PARAMS + eso_node.NODE_PARAMS, eso_node.READ_ONLY),
    "controller": (controller_node.CONTROLLER_PARAMS, controller_node.READ_ONLY),
    "trajectory": (trajectory_node.NODE_PARAMS, ()),
    "hardware_bridge": (bridge_node.BRIDGE_PARAMS, bridge_node.READ_ONLY),
}


def _number(value: float) -> str:
    return f"{value:g}"


def admissible(spec: ParamSpec) -> str:
    """The admissible values of ``spec`` in words: choices or bounds."""
    if spec.choices:
        return ", ".join(f"`{c}`" for c in spec.choices)
    low, high = spec.low, spec.high
    if low is not None and high is not None:
        left, right = "(" if spec.low_open else "[", ")" if spec.high_open else "]"
        return f"{left}{_number(low)}, {_number(high)}{right}"
    if low is not None:
        return f"{'>' if spec.low_open else '>='} {_number(low)}"
    if high is not None:
        return f"{'<' if spec.high_open else '<='} {_number(high)}"
    return "any finite" if isinstance(spec.default, float) else ""


def _default(spec: ParamSpec) -> str:
    d = spec.default
    if isinstance(d, str):
        return f"`{d}`"
    return _number(d) if isinstance(d, float) else str(d)


def table(specs: Iterable[ParamSpec], read_only: Iterable[str]) -> str:
    fixed = set(read_only)
    rows = ["| parameter | default | unit | admissible | at run time | description |",
            "|---|---|---|---|---|---|"]
    for s in specs:
        cells = (f"`{s.name}`", _default(s), s.unit, admissible(s),
                 "start-up only" if s.name in fixed else "retunable", s.description)
        rows.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(rows)


def render(text: str) -> str:
    for node, (specs, read_only) in NODES.items():
        pattern = re.compile(rf"(<!-- BEGIN params:{node} -->\n)(?:.*?\n)?(<!-- END params:{node} -->)", re.S)
        if not pattern.search(text):
            raise SystemExit(f"{DOC}: no <!-- BEGIN params:{node} --> ... <!-- END params:{node} --> block")
        rows = table(specs, read_only)
        text = pattern.sub(lambda m, rows=rows: m.group(1) + rows + "\n" + m.group(2), text)
    return text


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="fail if the tables are out of date")
    args = parser.parse_args(argv)
    current = DOC.read_text()
    wanted = render(current)
    if args.check:
        if wanted != current:
            print(f"{DOC} is out of date: run .venv/bin/python tools/param_table.py", file=sys.stderr)
            return 1
        return 0
    DOC.write_text(wanted)
    return 0


if __name__ == "__main__":
    sys.exit(main())
