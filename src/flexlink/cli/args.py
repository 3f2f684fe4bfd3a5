"""Argument types and the parser class every `flexlink` command shares: refusals on one line, at parse
time."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

from flexlink.control.laws import LAW_NAMES as LAWS
from flexlink.control.presets import PRESETS
from flexlink.errors import ParameterError


class Parser(argparse.ArgumentParser):
    """Refusals on one line (argparse prints its usage first): what, why, and where the help is."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def real(minimum: float, strict: bool) -> Callable[[str], float]:
    """An argparse type: a finite number above ``minimum`` (``strict``) or at least it; refused at parse
    time, so a bad value stops the command before it starts anything."""

    def number(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(value) or value < minimum or (strict and value == minimum):
            raise argparse.ArgumentTypeError(f"must be finite and {'>' if strict else '>='} {minimum:g}, "
                                             f"got {text}")
        return value

    return number


gt0 = real(0.0, strict=True)  # durations, timeouts, rates, factors


ge0 = real(0.0, strict=False)


def port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number, got {text!r}") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"must be in 0..65535 (0: any free port), got {value}")
    return value


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def loop_arguments(p: argparse.ArgumentParser, assignments: str) -> None:
    """--law, --preset and NAME=VALUE: the closed loop as flexlink.sim.RunConfig.from_values takes it."""
    p.add_argument("--law", choices=LAWS, default="robust_adrc")
    p.add_argument(
        "--preset",
        choices=tuple(PRESETS),
        default="default",
        help="parameter set: 'default' (designed for the modelled arm), 'paper' (Section 4) or "
        "'paper_experiment' (Section 5)",
    )
    p.add_argument("assignments", nargs="*", metavar="NAME=VALUE", help=assignments)


def parse_assignments(items: Sequence[str]) -> dict[str, Any]:
    """NAME=VALUE words -> dict; values are numbers where they parse as numbers, otherwise strings."""
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name:
            raise ParameterError(f"expected NAME=VALUE, got {item!r}")
        try:
            value: Any = int(text)
        except ValueError:
            try:
                value = float(text)
            except ValueError:
                value = text
        out[name] = value
    return out

def jsonable(value: Any) -> Any:
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return value.tolist()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
