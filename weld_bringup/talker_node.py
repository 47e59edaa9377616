"""A heartbeat publisher: the smallest live node, for checking a graph and its tools.

Publishes ``std_msgs/String`` on ``/chatter`` at ``rate_hz``; ``weld topic hz``
and ``weld topic echo`` are tested against it.
"""

from __future__ import annotations

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from std_msgs.msg import String

from weld_core.node_runner import run_node
from weld_core.parameters import Param, declare
from weld_core.qos import STATE_QOS


class Talker(Node):
    """Publishes a counted heartbeat at a fixed rate."""

    def __init__(self) -> None:
        super().__init__('talker')
        rate_hz = declare(self, [
            Param('rate_hz', 10.0, 'Publication rate, Hz.', 0.1, 1000.0, read_only=True),
            Param('text', 'weld cell alive', 'Text published before the counter.'),
        ])['rate_hz']
        self.add_on_set_parameters_callback(self._check_parameters)
        self._publisher = self.create_publisher(String, 'chatter', STATE_QOS)
        self._count = 0
        self._timer = self.create_timer(1.0 / rate_hz, self._publish)
        self.get_logger().info(f'publishing /chatter at {rate_hz:g} Hz')

    def _check_parameters(self, parameters) -> SetParametersResult:
        for parameter in parameters:
            if parameter.name == 'text' and not isinstance(parameter.value, str):
                return SetParametersResult(successful=False, reason='text must be a string')
        return SetParametersResult(successful=True)

    def _publish(self) -> None:
        self._count += 1
        self._publisher.publish(String(data=f'{self.get_parameter("text").value} {self._count}'))


def main(args: list[str] | None = None) -> None:
    """Run the talker node."""
    run_node(Talker, args)
