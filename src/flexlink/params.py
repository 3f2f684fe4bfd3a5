"""Parameter schema: one declaration per parameter (default, range, unit, description), shared by the
core, the CLI and the ROS nodes so that every entry point validates the same way."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from flexlink.errors import ParameterError


@dataclass(frozen=True)
class ParamSpec:
    """One scalar parameter. ``low``/``high`` are inclusive unless ``low_open``/``high_open``."""

    name: str
    default: float | int | str | bool
    description: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] = ()

    def check(self, value: Any) -> float | int | str | bool:
        """Return ``value`` coerced to this parameter's type, or raise ParameterError saying why."""
        if isinstance(self.default, str):
            if not isinstance(value, str):
                raise ParameterError(f"{self.name}: expected a string, got {value!r}")
            if self.choices and value not in self.choices:
                raise ParameterError(f"{self.name}: {value!r} is not one of {', '.join(self.choices)}")
            return value
        if isinstance(self.default, bool):
            if not isinstance(value, bool):
                raise ParameterError(f"{self.name}: expected true or false, got {value!r}")
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            hint = ""
            if isinstance(value, str) and value.strip().lower().lstrip("+-.") in ("nan", "inf", "infinity"):
                hint = " (YAML spells them .nan and .inf; a non-finite value is refused anyway)"
            raise ParameterError(f"{self.name}: expected a number, got {value!r}{hint}")
        if isinstance(self.default, int):
            if not float(value).is_integer():
                raise ParameterError(f"{self.name}: expected an integer, got {value!r}")
            value = int(value)
        else:
            value = float(value)
            if not math.isfinite(value):
                raise ParameterError(f"{self.name}: must be finite, got {value!r}")
        if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
            op = ">" if self.low_open else ">="
            raise ParameterError(f"{self.name}: must be {op} {self.low:g}{self._unit()}, got {value!r}")
        if self.high is not None and (value > self.high or (self.high_open and value == self.high)):
            op = "<" if self.high_open else "<="
            raise ParameterError(f"{self.name}: must be {op} {self.high:g}{self._unit()}, got {value!r}")
        return value

    def _unit(self) -> str:
        return f" {self.unit}" if self.unit else ""


def validate(specs: Iterable[ParamSpec], values: Mapping[str, Any]) -> dict[str, Any]:
    """Check ``values`` against ``specs``; unknown names and bad values raise ParameterError.

    Returns the full parameter set: defaults overlaid with the coerced ``values``.
    """
    by_name = {spec.name: spec for spec in specs}
    unknown = sorted(set(values) - set(by_name))
    if unknown:
        raise ParameterError(
            f"unknown parameter(s) {', '.join(unknown)}; known: {', '.join(sorted(by_name))}"
        )
    out = {name: spec.default for name, spec in by_name.items()}
    for name, value in values.items():
        out[name] = by_name[name].check(value)
    return out
