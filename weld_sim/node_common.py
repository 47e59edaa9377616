"""Shared by the sim nodes: start-up (parameters, scene, true calibration, clear failures), pacing."""

from __future__ import annotations

from typing import Any

import numpy as np
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from std_msgs.msg import Header

from weld_core.conversions import ConversionError, msg_to_pose, seconds_to_stamp
from weld_core.errors import WeldError
from weld_core.frames import Pose
from weld_core.qos import COMMAND_QOS
from weld_sim.calibration import CellCalibration, load_cell
from weld_sim.pacing import PaceHorizon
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


def node_rng(seed: int, salt: int) -> np.random.Generator:
    """A noise generator of one node, reproducible from the scene seed."""
    return np.random.default_rng([int(seed), int(salt)])


def pose_from_msg(node: Node, msg) -> Pose | None:
    """Pure TCP pose (base, mm) of a /sim/tcp_pose_true message, or None (logged) if invalid."""
    try:
        return msg_to_pose(msg.pose)
    except (ConversionError, WeldError) as exc:
        node.get_logger().warning(f'ignoring /sim/tcp_pose_true: {exc}',
                                  throttle_duration_sec=5.0)
        return None


class PacePublisher:
    """A sim node's horizons on ``/sim/pace`` (see :mod:`weld_sim.pacing`).

    Args:
        node: The sim node; its name is the source's name.
        lead_s: Sim time the controller may run ahead of what the node has
            processed, s (0: the node does not pace).
    """

    def __init__(self, node: Node, lead_s: float) -> None:
        self._name = node.get_name()
        self._horizon = PaceHorizon(lead_s)
        self._publisher = node.create_publisher(Header, '/sim/pace', COMMAND_QOS)

    def processed(self, sim_s: float) -> None:
        """The node has processed everything up to ``sim_s`` (sim time, s)."""
        horizon_s = self._horizon.after(sim_s)
        if horizon_s is not None:
            self._publish(horizon_s)

    def release(self) -> None:
        """The node stops pacing (e.g. its transfer stopped)."""
        if self._horizon.release():
            self._publish(0.0)

    def _publish(self, horizon_s: float) -> None:
        self._publisher.publish(Header(stamp=seconds_to_stamp(horizon_s), frame_id=self._name))
