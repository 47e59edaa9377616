"""Node ``angle_compensation``: service /angle_compensation/compensate (weld_interfaces/srv/Compensate).

Wraps :func:`weld_localization.angle_compensation.compensate`: the joint frame
{W} and the seam centre at the start and end of the specimen (base, m) in; the
corrected seam frame and the three angle errors (rad) out. Errors are
reported as ``success = false`` with the reason, never raised.
"""

from __future__ import annotations

import math

from rclpy.node import Node

from weld_core.conversions import msg_to_point, msg_to_pose, pose_to_msg
from weld_core.errors import WeldError
from weld_core.node_runner import run_node
from weld_core.parameters import Param, declare
from weld_interfaces.srv import Compensate
from weld_localization.angle_compensation import compensate

_LIMIT_RANGE = (0.5, 45.0)


class AngleCompensationNode(Node):
    """Serves the laser-based angle compensation of a joint frame."""

    def __init__(self, **kwargs) -> None:
        """Create the node; ``kwargs`` go to :class:`rclpy.node.Node` (e.g. ``context``)."""
        super().__init__('angle_compensation', **kwargs)
        # the descriptor's range and type reject a bad update with the reason
        declare(self, [Param('max_correction_deg', 20.0,
                             'Largest accepted correction about any axis, deg; larger ones '
                             'are refused as a wrong joint frame or bad inspection points.',
                             *_LIMIT_RANGE)])
        self._service = self.create_service(Compensate, '/angle_compensation/compensate',
                                            self._on_compensate)

    def _on_compensate(self, request: Compensate.Request,
                       response: Compensate.Response) -> Compensate.Response:
        try:
            joint = msg_to_pose(request.joint_pose)
            points = [msg_to_point(request.start_point), msg_to_point(request.end_point)]
            result = compensate(joint, points, math.degrees(request.top_tilt),
                                self.get_parameter('max_correction_deg').value)
        except WeldError as exc:
            self.get_logger().error(f'compensation refused: {exc}')
            response.success = False
            response.message = str(exc)
            return response
        response.success = True
        response.message = (f'corrected: about Z {result.error_about_z_deg:+.3f} deg, '
                            f'about X {result.error_about_x_deg:+.3f} deg, '
                            f'about Y {result.error_about_y_deg:+.3f} deg')
        response.seam_frame = pose_to_msg(result.seam_frame)
        response.error_about_z = math.radians(result.error_about_z_deg)
        response.error_about_x = math.radians(result.error_about_x_deg)
        response.error_about_y = math.radians(result.error_about_y_deg)
        self.get_logger().info(response.message)
        return response


def main(args: list[str] | None = None) -> None:
    """Entry point of the ``angle_compensation`` console script."""
    run_node(AngleCompensationNode, args)


if __name__ == '__main__':
    main()
