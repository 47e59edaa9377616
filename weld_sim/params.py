"""Parameter declaration for the sim nodes: one descriptor per parameter, range-checked updates.

Every sim node takes the same ``scene_file`` (path to a scene YAML) and
``seed`` (int, -1: the scene file's seed), so one parameter file serves all of
them; ``cell_truth_dir`` points at the TRUE calibration the simulator renders
with (default config/cell/sim_truth).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.node import Node

from weld_sim.calibration import config_dir


@dataclass(frozen=True)
class Param:
    """One declared parameter.

    Attributes:
        name: Parameter name.
        default: Default value (its type is the parameter's type).
        description: What it is, with unit.
        low: Lower bound (numbers), or None.
        high: Upper bound (numbers), or None.
        read_only: Cannot change after start-up.
        choices: Allowed string values, or None.
    """

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    read_only: bool = False
    choices: tuple[str, ...] | None = None


def common_params() -> list[Param]:
    """scene_file, seed, cell_truth_dir: the same in every sim node."""
    return [
        Param('scene_file', str(config_dir() / 'scenes' / 'paper_three_joints.yaml'),
              'Scene YAML (true joints, grooves, QR codes); the same file for all sim nodes',
              read_only=True),
        Param('seed', -1, 'Seed of the scene and the sensor noise; -1 uses the scene file seed',
              -1, 2 ** 31 - 1, read_only=True),
        Param('cell_truth_dir', str(config_dir() / 'cell' / 'sim_truth'),
              'Folder of the TRUE cell calibration the simulator uses', read_only=True),
    ]


def violation(p: Param, value: Any) -> str | None:
    """Why a value is not acceptable for a parameter, or None when it is."""
    if p.choices and value not in p.choices:
        return f'{p.name}={value!r}: must be one of {list(p.choices)}'
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if (p.low is not None and value < p.low) or (p.high is not None and value > p.high):
            return f'{p.name}={value!r}: out of range [{p.low}, {p.high}]'
    return None


def declare(node: Node, params: list[Param]) -> dict[str, Any]:
    """Declare parameters with descriptors and install a range check; return their values.

    Args:
        node: The node.
        params: The parameters.
    """
    by_name = {p.name: p for p in params}
    for p in params:
        descriptor = ParameterDescriptor(description=p.description, read_only=p.read_only)
        if isinstance(p.default, bool):
            descriptor.type = ParameterType.PARAMETER_BOOL
        elif isinstance(p.default, int):
            descriptor.type = ParameterType.PARAMETER_INTEGER
            if p.low is not None and p.high is not None:
                descriptor.integer_range = [IntegerRange(from_value=int(p.low),
                                                         to_value=int(p.high), step=1)]
        elif isinstance(p.default, float):
            descriptor.type = ParameterType.PARAMETER_DOUBLE
            if p.low is not None and p.high is not None:
                descriptor.floating_point_range = [FloatingPointRange(
                    from_value=float(p.low), to_value=float(p.high), step=0.0)]
        else:
            descriptor.type = ParameterType.PARAMETER_STRING
            if p.choices:
                descriptor.additional_constraints = f'one of {list(p.choices)}'
        node.declare_parameter(p.name, p.default, descriptor)

    def check(updates) -> SetParametersResult:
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
