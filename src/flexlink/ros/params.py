"""Declare a node's ParamSpecs as ROS parameters and validate every change through them.

:func:`declare_specs` gives each :class:`~flexlink.params.ParamSpec` a ParameterDescriptor (description
with the unit, FloatingPointRange / IntegerRange for bounds, additional_constraints for open bounds and
choices) and registers the callbacks that make the parameter services behave like the core:

- a pre-set callback turns an INTEGER sent for a double parameter into the same DOUBLE
  (``ros2 param set controller Ks 1`` sends an integer) and an integral DOUBLE sent for an integer
  parameter into an INTEGER, so the stored type is always the spec's;
- an on-set callback checks each value with ``spec.check`` (type, finiteness, bounds, choices), then an
  optional cross-parameter ``check(changes, merged)`` on the full set of values, then the node's
  ``apply(changes, merged)``; any :class:`~flexlink.errors.FlexlinkError` refuses the whole request with
  ``SetParametersResult(successful=False, reason=...)`` and nothing changes.

Parameters are declared with ``dynamic_typing`` so that an integer given for a double at start-up
(``-p Ks:=1`` or a params file) is accepted and normalised instead of failing the declaration; the spec
check enforces the type instead of rclpy's static typing. Parameters that can only be set at start-up
get ``read_only`` descriptors after the start-up values are normalised. rclpy checks descriptor ranges
before the on-set callback, so an out-of-range value is refused with rclpy's range message.

Note: the SetParameters service (``ros2 param set``) applies each parameter of a request on its own;
to change parameters that are only valid together (e.g. both ends of [b_min, b_max]) use
SetParametersAtomically.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection, Iterable, Iterator, Mapping
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from flexlink.errors import FlexlinkError
from flexlink.params import ParamSpec

Check = Callable[[Mapping[str, Any], Mapping[str, Any]], None]
"""``check(changes, merged)``: cross-parameter rules on the merged values (``changes`` says which may have
broken one: the unchanged ones passed before); raises ParameterError (or another FlexlinkError)."""
Apply = Callable[[Mapping[str, Any], Mapping[str, Any]], None]
"""``apply(changes, merged)``: put validated changes into effect; raising FlexlinkError refuses them."""

_INT64_MIN, _INT64_MAX = -(2**63), 2**63 - 1


def _kind(spec: ParamSpec) -> type:
    default = spec.default
    return bool if isinstance(default, bool) else type(default)


def descriptor(spec: ParamSpec, read_only: bool = False) -> ParameterDescriptor:
    """The ParameterDescriptor of ``spec`` (dynamically typed; see the module docstring)."""
    kind = _kind(spec)
    desc = ParameterDescriptor(
        name=spec.name,
        description=f"{spec.description} [{spec.unit}]" if spec.unit else spec.description,
        dynamic_typing=True,
        read_only=read_only,
    )
    constraints = []
    if kind in (int, float) and (spec.low is not None or spec.high is not None):
        if kind is int:
            low = _INT64_MIN if spec.low is None else math.ceil(spec.low)
            high = _INT64_MAX if spec.high is None else math.floor(spec.high)
            desc.integer_range = [IntegerRange(from_value=low, to_value=high, step=0)]
        else:
            low = -math.inf if spec.low is None else float(spec.low)
            high = math.inf if spec.high is None else float(spec.high)
            desc.floating_point_range = [FloatingPointRange(from_value=low, to_value=high, step=0.0)]
    if spec.low is not None and spec.low_open:
        constraints.append(f"> {spec.low:g}")
    if spec.high is not None and spec.high_open:
        constraints.append(f"< {spec.high:g}")
    if kind is float:
        constraints.append("finite; an integer is accepted as the same value")
    if spec.choices:
        constraints.append("one of: " + ", ".join(spec.choices))
    desc.additional_constraints = "; ".join(constraints)
    return desc


class NodeParameters(Mapping[str, Any]):
    """The current, validated values of the parameters declared by :func:`declare_specs` (read-only
    view; values change only through the parameter services or ``node.set_parameters``)."""

    def __init__(self, node: Node, specs: Iterable[ParamSpec], check: Check | None, apply: Apply | None):
        self._specs = {spec.name: spec for spec in specs}
        self._values: dict[str, Any] = {}
        self._check = check
        self._apply = apply
        self._starting = True  # while declaring: values are only checked, check/apply come at the end
        node.add_pre_set_parameters_callback(self._normalise)
        node.add_on_set_parameters_callback(self._on_set)

    def __getitem__(self, name: str) -> Any:
        return self._values[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    @property
    def specs(self) -> Mapping[str, ParamSpec]:
        return self._specs

    def _normalise(self, parameters: list[Parameter]) -> list[Parameter]:
        out = []
        for p in parameters:
            spec = self._specs.get(p.name)
            kind = _kind(spec) if spec else None
            if kind is float and p.type_ == Parameter.Type.INTEGER:
                p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
            elif (kind is int and p.type_ == Parameter.Type.DOUBLE and math.isfinite(p.value)
                  and float(p.value).is_integer()):
                p = Parameter(p.name, Parameter.Type.INTEGER, int(p.value))
            out.append(p)
        return out

    def _on_set(self, parameters: list[Parameter]) -> SetParametersResult:
        changes: dict[str, Any] = {}
        try:
            for p in parameters:
                spec = self._specs.get(p.name)
                if spec is not None:  # others (use_sim_time, ...) belong to rclpy
                    changes[p.name] = spec.check(p.value)
            if changes and not self._starting:
                merged = {**self._values, **changes}
                if self._check is not None:
                    self._check(changes, merged)
                if self._apply is not None:
                    self._apply(changes, merged)
        except FlexlinkError as err:
            return SetParametersResult(successful=False, reason=str(err))
        self._values.update(changes)
        return SetParametersResult(successful=True)

    def _finish_start(self, node: Node, read_only: Collection[str]) -> None:
        for name, spec in self._specs.items():
            normalised = Parameter(name, value=self._values[name])  # type from the spec-coerced value
            if node.get_parameter(name).type_ != normalised.type_:
                node.set_parameters([normalised])
            if name in read_only:
                node.set_descriptor(name, descriptor(spec, read_only=True))
        if self._check is not None:
            self._check(dict(self._values), dict(self._values))  # every value is new at start-up
        self._starting = False


def declare_specs(
    node: Node,
    specs: Iterable[ParamSpec],
    *,
    read_only: Collection[str] = (),
    check: Check | None = None,
    apply: Apply | None = None,
) -> NodeParameters:
    """Declare ``specs`` on ``node`` and return the live view of their validated values.

    Start-up values (``-p``, ``--params-file``, ``parameter_overrides``) replace the spec defaults. Names
    in ``read_only`` can only be set at start-up. After all parameters are declared, ``check`` runs once
    on the full set: a refused start-up configuration raises ParameterError (rclpy raises
    InvalidParameterValueException for a single bad value). ``apply`` is not called for the start-up
    values; the node builds its objects from the returned view.

    A start-up value for a name the node does not declare is ignored, as in every ROS 2 node, but not
    silently: it is logged as a warning with the names the node knows (a graph file's ``lam`` for the
    controller's ``lambda`` once went unnoticed).
    """
    specs = tuple(specs)
    values = NodeParameters(node, specs, check, apply)
    for spec in specs:
        node.declare_parameter(spec.name, spec.default, descriptor(spec))
    values._finish_start(node, read_only)
    # rclpy keeps the start-up values it was given in _parameter_overrides; it has no public accessor
    unknown = sorted(set(getattr(node, "_parameter_overrides", {})) - set(node._parameters))
    if unknown:
        node.get_logger().warning(
            f"ignored start-up parameter(s) {', '.join(unknown)}: {node.get_name()} has no such parameter "
            f"(known: {', '.join(sorted(s.name for s in specs))})"
        )
    return values
