"""The answering loop of the RSI bridge: a UDP socket, never waiting on ROS.

The loop answers from a reply prepared ahead
(:meth:`~weld_rsi_bridge.controller.RsiController.prepare`): when a datagram
from the robot's address matches the expected layout exactly (one compiled
regex, :meth:`~weld_rsi_bridge.protocol.DatagramFormat.matcher`), has a new
IPOC and the same Delay (and RSol, and the inputs the controller reads) as
the last one, the IPOC's bytes are
spliced into the prepared reply and sent at once; the controller's
bookkeeping, the callbacks and the planning of the next reply come after the
send. Every other datagram from the robot takes the general path: the strict
parser and :meth:`~weld_rsi_bridge.controller.RsiController.step`.

Everything else is counted and dropped: datagrams from any other address
(``foreign``), and datagrams that are not valid ``<Rob>`` documents
(``malformed``: no reply, since there is no IPOC to echo; the controller
counts the cycle late). A watchdog notices when robot datagrams stop
(``connected`` false, a fault event) and tells the controller, which then
re-synchronises without a jump when they resume. A ROS-side heartbeat
(:meth:`RsiServer.heartbeat`) that stops for ``ros_timeout_s`` makes the loop
send the RSI stop signal, as do :meth:`RsiServer.shutdown` and
:meth:`RsiServer.request_exit`.

The loop runs on a thread of its own (:meth:`RsiServer.start`) or in the
calling thread (:meth:`RsiServer.serve`, as the loop process of
:mod:`weld_rsi_bridge.loop_process` does). Events for the log are queued in
:attr:`RsiServer.events` (this module does no logging).
"""

from __future__ import annotations

import collections
import socket
import struct
import threading
import time
from collections.abc import Callable

from weld_rsi_bridge.controller import RsiController
from weld_rsi_bridge.errors import MalformedDatagram
from weld_rsi_bridge.protocol import CARTESIAN_AXES, RsiConfig, parse_datagram, rob_format
from weld_rsi_bridge.safety import Watchdog

# Python hands the GIL over every 5 ms by default: a busy thread could then hold
# an in-process RSI thread past a 4 ms cycle.
SWITCH_INTERVAL_S = 0.0001
_BRIDGE_ELEMENTS = ('RIst', 'RSol', 'Delay')
_IDLE_TIMEOUT_S = 0.01


def set_receive_timeout(sock: socket.socket, timeout_s: float) -> None:
    """Make ``sock`` blocking with ``timeout_s`` as its kernel receive timeout (SO_RCVTIMEO).

    A read then is one ``recvfrom`` that raises BlockingIOError at the timeout;
    a Python socket timeout instead polls before every read, one more syscall a
    cycle (each costly on a VM). Linux ``struct timeval`` (two longs).

    Args:
        sock: A UDP socket.
        timeout_s: Receive timeout, s (> 0).
    """
    seconds, micros = divmod(max(int(timeout_s * 1e6), 1), 1_000_000)
    sock.settimeout(None)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO, struct.pack('ll', seconds, micros))


class RsiServer:
    """The PC side of RSI: answers every robot datagram (see the module docstring).

    Attributes:
        controller: The per-cycle controller.
        robot_address: (ip, port) of the robot being answered, None until the first datagram.
        received, replied, fast_replies, malformed, foreign, gaps: Counters
            (``fast_replies``: replies sent from the prepared reply).
        events: Messages for the log (deque of str; drained by the owner).
    """

    def __init__(self, config: RsiConfig, controller: RsiController, bind_ip: str = '0.0.0.0',
                 port: int | None = None, robot_ip: str = '', watchdog_s: float = 0.1,
                 ros_timeout_s: float = 3.0,
                 on_cycle: Callable[[RsiServer], None] | None = None,
                 on_cycle_every: int = 1,
                 on_idle: Callable[[RsiServer], None] | None = None,
                 sock: socket.socket | None = None):
        """Open the socket (not yet serving).

        Args:
            config: The RSI configuration (PORT is used unless ``port`` is given).
            controller: The controller to answer with.
            bind_ip: Local address to bind.
            port: Local port; None for the config's PORT, 0 for any free port.
            robot_ip: Only datagrams from this IP are answered; '' locks onto the first sender.
            watchdog_s: Silence after which the robot counts as disconnected, s.
            ros_timeout_s: Heartbeat silence after which the RSI stop is sent, s (0: off).
            on_cycle: Called on the loop's thread after every ``on_cycle_every``-th reply
                (after the send); exceptions are caught and queued as events.
            on_cycle_every: Decimation of ``on_cycle``.
            on_idle: Called when no datagram came for 10 ms (same thread, same care).
            sock: An already bound UDP socket to serve on (``bind_ip``/``port`` unused).

        Raises:
            OSError: The socket cannot be bound.
        """
        self.config = config
        self.controller = controller
        self.robot_ip = robot_ip
        self.robot_address: tuple[str, int] | None = None
        self.watchdog = Watchdog(watchdog_s)
        self.ros_timeout_s = float(ros_timeout_s)
        self.on_cycle = on_cycle
        self.on_cycle_every = max(1, int(on_cycle_every))
        self.on_idle = on_idle
        self.events: collections.deque[str] = collections.deque(maxlen=1000)
        self.received = 0
        self.replied = 0
        self.fast_replies = 0
        self.malformed = 0
        self.foreign = 0
        self.gaps = 0
        self.connected = False
        self.last_error = ''
        self._heartbeat_s = time.monotonic()
        self._ros_stop_sent = False
        self._exit_at: float | None = None
        self._running = threading.Event()
        if sock is None:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            sock.bind((bind_ip, config.port if port is None else port))
        self._socket = sock
        set_receive_timeout(self._socket, _IDLE_TIMEOUT_S)
        self._thread: threading.Thread | None = None
        # The fast path: the exact layout this controller's SEND section gives.
        rob = rob_format(config)
        keys = rob.keys
        self._match = rob.matcher().fullmatch if 'RIst.X' in keys else None
        self._rist_groups = tuple(keys.index(f'RIst.{a}') + 1 for a in CARTESIAN_AXES) \
            if 'RIst.X' in keys else ()
        self._delay_group = keys.index('Delay.D') + 1 if 'Delay.D' in keys else 0
        # Fields that must not change for a prepared reply to hold: Delay, and in
        # absolute mode RSol (the start pose the corrections refer to).
        watch = [self._delay_group] if self._delay_group else []
        if controller.mode == 'absolute':
            watch += [keys.index(f'RSol.{a}') + 1 for a in CARTESIAN_AXES if f'RSol.{a}' in keys]
        # the inputs the controller reads (the welder's): a change takes the general path
        watch += [keys.index(k) + 1 for k in controller.input_fields if k in keys]
        self._elements = _BRIDGE_ELEMENTS + tuple(
            dict.fromkeys(k.partition('.')[0] for k in controller.input_fields))
        self._watch = tuple(watch)
        self._ipoc_group = len(keys) + 1
        self._tail = controller.format.tail

    @property
    def port(self) -> int:
        """The local UDP port actually bound."""
        return self._socket.getsockname()[1]

    def start(self) -> None:
        """Start answering on a thread of its own."""
        self._running.set()
        self._thread = threading.Thread(target=self._run, name='rsi_udp', daemon=True)
        self._thread.start()

    def serve(self) -> None:
        """Answer in the calling thread until :meth:`request_exit`'s linger ends or :meth:`shutdown`."""
        self._running.set()
        self._run()

    def heartbeat(self) -> None:
        """Tell the loop the ROS side is alive (call from a ROS timer)."""
        self._heartbeat_s = time.monotonic()
        if self._ros_stop_sent:
            self._ros_stop_sent = False

    def request_exit(self, reason: str, send_stop: bool = True, linger_s: float = 0.1) -> None:
        """Answer ``linger_s`` more (with the RSI stop signal), then leave the loop (its own thread).

        Args:
            reason: Why, for the stop's fault text.
            send_stop: Send the stop signal while lingering.
            linger_s: How long to keep answering, s.
        """
        if send_stop:
            self.controller.submit(('stop', reason))
        self._exit_at = time.monotonic() + (linger_s if self.robot_address is not None else 0.0)

    def shutdown(self, send_stop: bool = True, linger_s: float = 0.1) -> None:
        """Stop the loop from another thread; first answer ``linger_s`` more with the stop signal.

        Args:
            send_stop: Send the stop signal before closing (the ROS side is going away).
            linger_s: How long to keep answering with it, s.
        """
        if send_stop and self._running.is_set() and self.robot_address is not None:
            self.controller.submit(('stop', 'the bridge is shutting down'))
            time.sleep(linger_s)
        self._running.clear()
        if self._thread is not None and self._thread.is_alive():
            self._thread.join(timeout=1.0)
        self._socket.close()

    def _event(self, message: str) -> None:
        self.events.append(message)

    def _run(self) -> None:
        sock = self._socket
        recvfrom, sendto = sock.recvfrom, sock.sendto
        controller = self.controller
        match, tail = self._match, self._tail
        ipoc_group, watch, rist_groups = self._ipoc_group, self._watch, self._rist_groups
        delay_group = self._delay_group
        watchdog = self.watchdog
        monotonic = time.monotonic
        last_ipoc = last_watch = None
        while self._running.is_set():
            try:
                data, address = recvfrom(65536)
            except (BlockingIOError, TimeoutError):   # EAGAIN at SO_RCVTIMEO
                self._idle()
                continue
            except OSError as exc:
                if not self._running.is_set():
                    break
                self._event(f'socket error: {exc}')
                continue
            now = monotonic()
            head = controller._prepared_head
            # Commands queued since the reply was prepared: the general path applies them now.
            if head is not None and address == self.robot_address and not controller._commands:
                m = match(data)
                if m is not None:
                    ipoc = m.group(ipoc_group)
                    if ipoc != last_ipoc and (m.group(*watch) if watch else None) == last_watch \
                            and now - watchdog.last_s <= watchdog.timeout_s:
                        sendto(head + ipoc + tail, address)
                        # The reply is out: everything below is bookkeeping for the next one.
                        last_ipoc = ipoc
                        self.received += 1
                        self.replied += 1
                        self.fast_replies += 1
                        controller.commit(int(ipoc), tuple(map(float, m.group(*rist_groups))),
                                          float(m.group(delay_group)) if delay_group else None)
                        self._after_reply(now)
                        continue
            # --- the general path ---
            if self.robot_address is None:
                if self.robot_ip and address[0] != self.robot_ip:
                    self.foreign += 1
                    continue
                self.robot_address = address
                self._event(f'answering the robot at {address[0]}:{address[1]}'
                            + ('' if self.robot_ip else ' (locked onto the first sender)'))
            elif address[0] != self.robot_address[0]:
                self.foreign += 1
                continue
            self.received += 1
            try:
                datagram = parse_datagram(data, 'Rob', self._elements)
                if watchdog.expired(now):
                    controller.mark_gap()
                reply = controller.step(datagram)
            except MalformedDatagram as exc:
                self.malformed += 1
                self.last_error = str(exc)
                continue
            sendto(reply, address)
            self.replied += 1
            if address != self.robot_address:
                self.robot_address = address
            m = match(data) if match is not None else None
            if m is not None:
                last_ipoc = m.group(ipoc_group)
                last_watch = m.group(*watch) if watch else None
            else:
                last_ipoc = last_watch = None
            self._after_reply(now)

    def _after_reply(self, now: float) -> None:
        self.watchdog.feed(now)
        if not self.connected:
            self.connected = True
            self._event('robot datagrams arriving')
        if self.ros_timeout_s > 0 and not self._ros_stop_sent and \
                now - self._heartbeat_s > self.ros_timeout_s:
            self._ros_stop_sent = True
            self.controller.submit(('stop', f'the ROS side was silent for more than '
                                            f'{self.ros_timeout_s:.1f} s'))
            self._event('ROS side unresponsive: RSI stop sent')
        if self.on_cycle is not None and self.replied % self.on_cycle_every == 0:
            try:
                self.on_cycle(self)
            except Exception as exc:  # noqa: BLE001 - a publisher error must not stop RSI
                self._event(f'on_cycle failed: {exc!r}')
        self.controller.prepare()
        if self._exit_at is not None and now >= self._exit_at:
            self._running.clear()

    def _idle(self) -> None:
        now = time.monotonic()
        if self.connected and self.watchdog.expired(now):
            self.connected = False
            self.gaps += 1
            self._event(f'robot datagrams stopped ({self.watchdog.silence_s(now) * 1e3:.0f} ms '
                        'without one)')
        if self.on_idle is not None:
            try:
                self.on_idle(self)
            except Exception as exc:  # noqa: BLE001 - as on_cycle
                self._event(f'on_idle failed: {exc!r}')
        if self._exit_at is not None and now >= self._exit_at:
            self._running.clear()
