"""Declaring node parameters: one described, ranged descriptor per parameter, checked updates.

The node-side helper of every node (it imports rclpy): list the parameters as
:class:`Param` and call :func:`declare` once. The parameter's type is the type
of its default (``5.0`` a double, ``5`` an integer, ``[0.0, 1.0]`` a double
array, ``['a']`` a string array); numbers get their range into the
descriptor, and an on-set-parameters callback rejects out-of-range or
not-allowed values with the reason. Node-specific checks (several parameters
together, list lengths) stay in the node's own callback beside it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.node import Node
from rclpy.parameter import Parameter


@dataclass(frozen=True)
class Param:
    """One declared parameter.

    Attributes:
        name: Parameter name.
        default: Default value; its type is the parameter's type (bool, int,
            float, str or a list of one of them).
        description: What it is, with unit.
        low: Lower bound (numbers), or None; ignored for lists.
        high: Upper bound (numbers), or None; ignored for lists.
        read_only: Cannot change after start-up.
        choices: Allowed string values, or None.
        step: Integer step from ``low`` (integers with both bounds only).
    """

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    read_only: bool = False
    choices: tuple[str, ...] | None = None
    step: int = 1


def violation(p: Param, value: Any) -> str | None:
    """Why a value is not acceptable for a parameter, or None when it is.

    Args:
        p: The parameter.
        value: The proposed value.

    Returns:
        The reason (names the parameter and the value), or None.
    """
    if p.choices and value not in p.choices:
        return f'{p.name}={value!r}: must be one of {list(p.choices)}'
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if (p.low is not None and value < p.low) or (p.high is not None and value > p.high):
            return f'{p.name}={value!r}: out of range [{p.low}, {p.high}]'
    return None


def descriptor(p: Param) -> ParameterDescriptor:
    """The ParameterDescriptor of a parameter: type, description, read-only flag, range.

    Args:
        p: The parameter.

    Returns:
        The descriptor; a range only for a number with both bounds.
    """
    d = ParameterDescriptor(description=p.description, read_only=p.read_only,
                            type=Parameter.Type.from_parameter_value(p.default).value)
    bounded = p.low is not None and p.high is not None
    if isinstance(p.default, bool):
        pass
    elif isinstance(p.default, int) and bounded:
        d.integer_range = [IntegerRange(from_value=int(p.low), to_value=int(p.high),
                                        step=p.step)]
    elif isinstance(p.default, float) and bounded:
        d.floating_point_range = [FloatingPointRange(from_value=float(p.low),
                                                     to_value=float(p.high), step=0.0)]
    elif isinstance(p.default, str) and p.choices:
        d.additional_constraints = f'one of {list(p.choices)}'
    return d


def declare(node: Node, params: list[Param]) -> dict[str, Any]:
    """Declare parameters with descriptors and install a range check; return their values.

    Args:
        node: The node.
        params: The parameters.

    Returns:
        Parameter name -> value at start-up (overrides applied).

    Raises:
        ValueError: A start-up value violates its parameter's bounds or choices.
        rclpy.exceptions.InvalidParameterValueException: A start-up value is
            outside a descriptor range (rclpy's own check).
    """
    by_name = {p.name: p for p in params}
    for p in params:
        node.declare_parameter(p.name, p.default, descriptor(p))

    def check(updates: list[Parameter]) -> SetParametersResult:
        for update in updates:
            p = by_name.get(update.name)
            reason = None if p is None else violation(p, update.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(check)
    values = {p.name: node.get_parameter(p.name).value for p in params}
    # values given at start-up bypass the callback: check them here too
    for p in params:
        reason = violation(p, values[p.name])
        if reason:
            raise ValueError(reason)
    return values

