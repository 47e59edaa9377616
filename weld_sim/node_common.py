"""The sim node's start-up: parameters, scene, true calibration, clear failures."""

from __future__ import annotations

from typing import Any

from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node

from weld_core.errors import WeldError
from weld_sim.calibration import CellCalibration, load_cell
from weld_sim.params import Param, common_params, declare
from weld_sim.scene import Scene, load_scene


def start_sim_node(node: Node, extra: list[Param]) -> tuple[dict[str, Any], Scene,
                                                             CellCalibration, int]:
    """Declare the common and the node's parameters, load the scene and the true cell.

    A bad parameter, scene file or calibration is logged with its reason and
    ends the process with exit code 2 (no traceback: it is a user error).

    Returns:
        (parameter values, scene, true calibration, seed).
    """
    try:
        values = declare(node, common_params() + extra)
        seed = values['seed']
        scene = load_scene(values['scene_file'], None if seed < 0 else seed)
        truth = load_cell(values['cell_truth_dir'])
    except (WeldError, ValueError, InvalidParameterValueException,
            InvalidParameterTypeException) as exc:
        node.get_logger().fatal(f'cannot start: {exc}')
        raise SystemExit(2) from None
    return values, scene, truth, scene.seed
