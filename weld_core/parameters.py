"""Declaring node parameters with a described, ranged ParameterDescriptor, in one call."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node


def declare_ranged(node: Node, name: str, default: Any, description: str,
                   read_only: bool = False, value_range: Sequence[float] | None = None):
    """Declare a parameter with its description, read-only flag and range.

    Args:
        node: The node.
        name: Parameter name.
        default: Default value; a float default gets a floating-point range, an
            int default an integer range.
        description: What it is, with its unit.
        read_only: True when it must not change after start.
        value_range: ``(low, high)``, inclusive; None for no range.

    Returns:
        The declared rclpy Parameter.
    """
    descriptor = ParameterDescriptor(description=description, read_only=read_only)
    if value_range is not None:
        if isinstance(default, float):
            descriptor.floating_point_range = [FloatingPointRange(
                from_value=float(value_range[0]), to_value=float(value_range[1]))]
        else:
            descriptor.integer_range = [IntegerRange(
                from_value=int(value_range[0]), to_value=int(value_range[1]), step=1)]
    return node.declare_parameter(name, default, descriptor)
