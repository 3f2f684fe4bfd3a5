"""`flexlink`: the project's command line (ros2 run/launch/param equivalents, model data, batch simulation).

Exit codes: 0 success, 1 runtime failure, 2 bad usage or refused parameter values (the message says which),
130 interrupted. ROS modules are imported only by the commands that need them.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

# light imports only: every command's parser is built at each start (the ROS commands start in ~0.6 s, not
# 2 s); the model, the simulation, scipy and matplotlib load in the commands that use them
from flexlink.analysis.command import register as register_analyze
from flexlink.cli.args import Parser
from flexlink.cli.batch import add_model, add_reproduce, add_simulate, add_stability
from flexlink.cli.graph import add_bag, add_launch, add_run, add_view
from flexlink.cli.identify import add_identify
from flexlink.cli.tools import add_bridge, add_node, add_param, add_topic
from flexlink.errors import FlexlinkError, InputError, ParameterError
from flexlink.proc import install_signal_handlers


def build_parser() -> argparse.ArgumentParser:
    """The one parser of every command, in the order `flexlink --help` lists them."""
    parser = Parser(prog="flexlink", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    add_run(sub)
    add_launch(sub)
    add_bag(sub)
    add_view(sub)
    register_analyze(sub)
    add_param(sub)
    add_bridge(sub)
    add_model(sub)
    add_simulate(sub)
    add_topic(sub)
    add_node(sub)
    add_reproduce(sub)
    add_stability(sub)
    add_identify(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    # SIGINT and SIGTERM raise KeyboardInterrupt whatever was inherited (a background job of a script
    # starts with SIGINT ignored): every command stops on either (flexlink.proc)
    install_signal_handlers()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        print("flexlink: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `flexlink bag info B | head`: the reader left; no traceback, as other tools
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # the exit flush must not raise again
        return 141
    except (ParameterError, InputError) as exc:
        print(f"flexlink: error: {exc}", file=sys.stderr)
        return 2
    except FlexlinkError as exc:
        print(f"flexlink: {exc}", file=sys.stderr)
        return 1



if __name__ == "__main__":
    sys.exit(main())
