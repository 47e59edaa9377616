"""welder_io: the welder's interface over the robot's I/O, on a real cell and the simulated one.

The power source is wired to the robot controller; its signals travel in the
RSI datagrams (the bridge's ``welder_io_file``). This node serves the welder's
interface the rest of the graph uses on top of the bridge's I/O, so a real
cell and the simulated one differ only in what answers the bridge's UDP.

Interfaces:
    service ``/welder/set_arc`` (weld_interfaces/SetArc): arc on switches the
        outputs arc on and gas with the set-points and answers once the robot
        reports the arc established; not established within
        ``arc_start_timeout_s`` (counted in the I/O's stamps) after the outputs
        went out: refused, and the arc switched off again. Arc off answers once
        a reply carried it, and is never turned away; other requests one at a
        time. A stalled link (no I/O for
        ``response_timeout_s`` of wall time) fails a request.
    service ``/welder/touch_sensing`` (std_srvs/SetBool): the touch-sensing
        voltage on or off (off leaves the other outputs as they are); on answers
        with the touch input of the first datagram read with the voltage on.
    topic ``/welder/state`` (weld_interfaces/WelderState): from every
        ``/rsi/welder_io``, stamped as it (the RSI cycle).
Uses:
    service ``/rsi/set_welder_io`` (weld_interfaces/SetWelderIO), topic
    ``/rsi/welder_io`` (weld_interfaces/WelderIO) of ``rsi_bridge``.

A move that welds or touches switches the outputs itself in the RSI loop
(``/rsi/move_linear``); this interface is for the welder outside such moves
and for the operator.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from std_srvs.srv import SetBool

from weld_core.async_wait import await_future, wait_until
from weld_core.conversions import stamp_to_seconds
from weld_core.node_runner import run_node
from weld_core.parameters import Param, declare
from weld_core.qos import STATE_QOS
from weld_interfaces.msg import WelderIO, WelderState
from weld_interfaces.srv import SetArc, SetWelderIO


def _parameters() -> list[Param]:
    return [
        Param('arc_start_timeout_s', 1.0, 'set_arc on is refused, and the arc switched off, '
              'when the robot does not report the arc established this long (of the RSI '
              "cycles' clock) after the outputs went out, s", 0.01, 10.0),
        Param('response_timeout_s', 5.0, 'longest wall-clock wait for the bridge to answer, '
              'and for its I/O to show a request applied or a new cycle (a stalled link), s',
              0.1, 60.0),
    ]


def _state_from_io(io: WelderIO) -> WelderState:
    """The welder's state from the bridge's I/O of a cycle (same stamp)."""
    msg = WelderState(touching=io.wire_touch, arc_on=io.arc_established,
                      wire_feed_speed=io.wire_feed_speed, current=io.current,
                      voltage=io.voltage)
    msg.header.stamp = io.header.stamp
    msg.header.frame_id = 'tcp'
    return msg


class WelderIoNode(Node):
    """The welder's interface over the bridge's welder channels (see the module docstring)."""

    def __init__(self, **kwargs) -> None:
        """Create the node; ``kwargs`` go to :class:`rclpy.node.Node` (context, parameter_overrides)."""
        super().__init__('welder_io', **kwargs)
        declare(self, _parameters())
        self._io: WelderIO | None = None
        self._received = 0                  # /rsi/welder_io messages so far
        self._io_wall_s = 0.0               # when the latest came (steady clock)
        self._busy = False                  # one request at a time: they switch the same outputs
        group = ReentrantCallbackGroup()
        self._set_io = self.create_client(SetWelderIO, '/rsi/set_welder_io',
                                          callback_group=group)
        self._state_pub = self.create_publisher(WelderState, '/welder/state', STATE_QOS)
        self.create_subscription(WelderIO, '/rsi/welder_io', self._on_io, STATE_QOS,
                                 callback_group=group)
        self.create_service(SetArc, '/welder/set_arc', self._on_set_arc, callback_group=group)
        self.create_service(SetBool, '/welder/touch_sensing', self._on_touch_sensing,
                            callback_group=group)
        self.get_logger().info('welder interface over /rsi/set_welder_io and /rsi/welder_io')

    def _on_io(self, msg: WelderIO) -> None:
        self._io = msg
        self._received += 1
        self._io_wall_s = time.monotonic()
        self._state_pub.publish(_state_from_io(msg))

    # --- requests ----------------------------------------------------------------------

    async def _apply(self, request: SetWelderIO.Request,
                     applied: Callable[[WelderIO], bool]) -> tuple[WelderIO | None, str]:
        """Send outputs to the bridge; the first I/O after it that shows them, or why not."""
        timeout_s = self.get_parameter('response_timeout_s').value
        if not self._set_io.service_is_ready():
            return None, 'the bridge\'s /rsi/set_welder_io is not available: is rsi_bridge up ' \
                         'with a welder_io_file?'
        after = self._received
        answer = await await_future(self, self._set_io.call_async(request), timeout_s)
        if answer is None:
            return None, f'the bridge did not answer within {timeout_s:g} s'
        if not answer.success:
            return None, answer.message
        if not await wait_until(self, lambda: self._received > after and applied(self._io),
                                timeout_s):
            return None, (f'the robot\'s I/O did not show the outputs within {timeout_s:g} s: '
                          'is the controller cycling?')
        return self._io, ''

    async def _switch_off(self) -> str:
        """All outputs off; '' once applied, else why not."""
        io, reason = await self._apply(SetWelderIO.Request(), lambda m: not (
            m.arc_on or m.gas or m.wire_inch or m.touch_sense))
        return reason if io is None else ''

    def _stalled(self) -> bool:
        """No /rsi/welder_io for response_timeout_s of wall time: the link is not cycling."""
        return time.monotonic() - self._io_wall_s > self.get_parameter('response_timeout_s').value

    async def _on_set_arc(self, request: SetArc.Request,
                          response: SetArc.Response) -> SetArc.Response:
        if not request.arc_on:
            # off is never turned away: it is the safe state, whatever else runs
            reason = await self._switch_off()
            return self._answer(response, not reason, reason or 'arc off')
        return await self._one_at_a_time(self._set_arc, request, response)

    async def _set_arc(self, request: SetArc.Request, response: SetArc.Response):
        if not request.wire_feed_speed > 0.0:
            return self._answer(response, False, f'arc refused: a wire feed of '
                                f'{request.wire_feed_speed} m/s (it must be > 0)')
        outputs = SetWelderIO.Request(arc_on=True, gas=True,
                                      wire_feed_speed=request.wire_feed_speed,
                                      current=request.current, voltage=request.voltage)
        io, reason = await self._apply(outputs, lambda m: m.arc_on)
        if io is None:
            return self._answer(response, False, f'arc refused: {reason}')
        start_s = stamp_to_seconds(io.header.stamp)
        limit_s = self.get_parameter('arc_start_timeout_s').value

        def decided() -> bool:
            # by the RSI cycles' stamps; wall time only tells a stalled link
            m = self._io
            return m.arc_established or stamp_to_seconds(m.header.stamp) - start_s >= limit_s \
                or self._stalled()

        await wait_until(self, decided, 3600.0)
        if self._io.arc_established:
            return self._answer(response, True, f'arc on: {request.wire_feed_speed * 1e3:.1f} '
                                f'mm/s, {request.current:.0f} A, {request.voltage:.1f} V')
        off = await self._switch_off()
        return self._answer(response, False, f'arc not established within {limit_s:g} s of '
                            'arc on: arc off' + (f' (not confirmed: {off})' if off else ''))

    async def _on_touch_sensing(self, request: SetBool.Request,
                                response: SetBool.Response) -> SetBool.Response:
        return await self._one_at_a_time(self._touch_sensing, request, response)

    async def _one_at_a_time(self, handler, request, response):
        """Run a request's handler unless another one runs (they switch the same outputs)."""
        if self._busy:
            return self._answer(response, False, 'refused: another welder request is in '
                                'progress')
        self._busy = True
        try:
            return await handler(request, response)
        finally:
            self._busy = False

    async def _touch_sensing(self, request: SetBool.Request, response: SetBool.Response):
        if not request.data:
            io = self._io
            if io is not None and (io.arc_on or io.gas or io.wire_inch):
                # only the sensing voltage goes off: the arc is the arc's own request
                kept = SetWelderIO.Request(arc_on=io.arc_on, gas=io.gas, wire_inch=io.wire_inch,
                                           wire_feed_speed=io.wire_feed_speed,
                                           current=io.current, voltage=io.voltage)
                applied, reason = await self._apply(kept, lambda m: not m.touch_sense)
                return self._answer(response, applied is not None, reason or 'touch sensing off')
            reason = await self._switch_off()
            return self._answer(response, not reason, reason or 'touch sensing off')
        if self._io is not None and (self._io.arc_on or self._io.arc_established):
            return self._answer(response, False, 'touch sensing not switched on: the arc is on')
        io, reason = await self._apply(SetWelderIO.Request(touch_sense=True),
                                       lambda m: m.touch_sense)
        if io is None:
            return self._answer(response, False, f'touch sensing not switched on: {reason}')
        # the first datagram after the one that carried the voltage reads it
        stamp_s = stamp_to_seconds(io.header.stamp)
        await wait_until(self, lambda: stamp_to_seconds(self._io.header.stamp) > stamp_s
                         or self._stalled(), 3600.0)
        if not stamp_to_seconds(self._io.header.stamp) > stamp_s:
            return self._answer(response, False, 'touch sensing on, but no datagram read it: '
                                'the link stalled')
        touching = self._io.wire_touch
        return self._answer(response, True, 'touch sensing on: ' +
                            ('touching' if touching else 'not touching'))

    def _answer(self, response, success: bool, message: str):
        response.success, response.message = success, message
        if success:
            self.get_logger().info(message)
        else:
            self.get_logger().warning(message)
        return response


def main(args: list[str] | None = None) -> None:
    """Run welder_io."""
    run_node(WelderIoNode, args)


if __name__ == '__main__':
    main()
