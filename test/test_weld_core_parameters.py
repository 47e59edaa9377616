"""weld_core.parameters.declare: descriptors, list types, range and read-only checks."""

from __future__ import annotations

import pytest
from rcl_interfaces.msg import ParameterType
from rclpy.exceptions import InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from weld_core.parameters import Param, declare, violation

PARAMS = [
    Param('speed_mm_s', 5.0, 'Speed, mm/s', 0.5, 50.0),
    Param('taps', 5, 'Median taps (odd)', 1, 15, step=2),
    Param('margin_mm', 1.0, 'Margin, mm (no upper bound)', low=0.0),
    Param('mode', 'a', 'Mode', choices=('a', 'b')),
    Param('fixed', 3, 'A read-only count', 0, 10, read_only=True),
    Param('flag', True, 'A switch'),
    Param('xyz_mm', [1.0, 2.0, 3.0], 'A point, mm'),
    Param('names', ['x', 'y'], 'Some names'),
]


@pytest.fixture
def node(ros_context):
    n = Node('parameters_test', context=ros_context)
    yield n
    n.destroy_node()


def _set(node: Node, name: str, value):
    return node.set_parameters([Parameter(name, value=value)])[0]


def test_declare_types_ranges_and_values(node):
    values = declare(node, PARAMS)
    assert values['speed_mm_s'] == 5.0 and isinstance(values['speed_mm_s'], float)
    assert values['taps'] == 5 and isinstance(values['taps'], int)
    assert list(values['xyz_mm']) == [1.0, 2.0, 3.0]
    assert list(values['names']) == ['x', 'y']
    d = {p.name: node.describe_parameter(p.name) for p in PARAMS}
    assert d['speed_mm_s'].type == ParameterType.PARAMETER_DOUBLE
    assert d['speed_mm_s'].description == 'Speed, mm/s'
    r = d['speed_mm_s'].floating_point_range[0]
    assert (r.from_value, r.to_value, r.step) == (0.5, 50.0, 0.0)
    assert d['taps'].type == ParameterType.PARAMETER_INTEGER
    r = d['taps'].integer_range[0]
    assert (r.from_value, r.to_value, r.step) == (1, 15, 2)
    assert not d['margin_mm'].floating_point_range      # one bound: checked by the callback
    assert d['flag'].type == ParameterType.PARAMETER_BOOL
    assert d['mode'].type == ParameterType.PARAMETER_STRING
    assert d['xyz_mm'].type == ParameterType.PARAMETER_DOUBLE_ARRAY
    assert not d['xyz_mm'].floating_point_range
    assert d['names'].type == ParameterType.PARAMETER_STRING_ARRAY
    assert d['fixed'].read_only and not d['speed_mm_s'].read_only


def test_updates_in_range_accepted_out_of_range_rejected_with_reason(node):
    declare(node, PARAMS)
    assert _set(node, 'speed_mm_s', 20.0).successful
    assert node.get_parameter('speed_mm_s').value == 20.0
    result = _set(node, 'speed_mm_s', 60.0)
    assert not result.successful and 'speed_mm_s' in result.reason
    result = _set(node, 'margin_mm', -1.0)
    assert not result.successful
    assert result.reason == 'margin_mm=-1.0: out of range [0.0, None]'
    result = _set(node, 'mode', 'c')
    assert not result.successful and result.reason == "mode='c': must be one of ['a', 'b']"
    assert _set(node, 'mode', 'b').successful
    assert not _set(node, 'taps', 4).successful          # off the step
    assert _set(node, 'xyz_mm', [4.0, 5.0, 6.0]).successful
    assert list(node.get_parameter('xyz_mm').value) == [4.0, 5.0, 6.0]
    assert _set(node, 'names', ['z']).successful
    assert not _set(node, 'speed_mm_s', 5).successful    # an int for a double: wrong type


def test_read_only_rejected_with_reason(node):
    declare(node, PARAMS)
    result = _set(node, 'fixed', 4)
    assert not result.successful and 'read-only' in result.reason
    assert node.get_parameter('fixed').value == 3


def test_start_up_values_are_checked(ros_context):
    half = Node('parameters_half', context=ros_context,
                parameter_overrides=[Parameter('margin_mm', value=-2.0)])
    with pytest.raises(ValueError, match='margin_mm'):
        declare(half, PARAMS)
    half.destroy_node()
    ranged = Node('parameters_ranged', context=ros_context,
                  parameter_overrides=[Parameter('speed_mm_s', value=99.0)])
    with pytest.raises(InvalidParameterValueException):
        declare(ranged, PARAMS)
    ranged.destroy_node()


def test_violation():
    p = Param('n', 2, 'count', 1, 3)
    assert violation(p, 2) is None
    assert violation(p, 4) == 'n=4: out of range [1, 3]'
    assert violation(p, True) is None                     # bools are not numbers here
    assert violation(Param('s', 'a', 'text', choices=('a',)), 'b') is not None
