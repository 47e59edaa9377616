"""The answering loop of the RSI bridge: its own thread, a UDP socket, never waiting on ROS.

Every robot datagram from the robot's address is parsed and answered at once
by :class:`~weld_rsi_bridge.controller.RsiController`; everything else is
counted and dropped: datagrams from any other address (``foreign``), and
datagrams that are not valid ``<Rob>`` documents (``malformed``: no reply,
since there is no IPOC to echo; the controller counts the cycle late). A
watchdog notices when robot datagrams stop (``connected`` false, a fault
event) and tells the controller, which then re-synchronises without a jump
when they resume. A ROS-side heartbeat (:meth:`RsiServer.heartbeat`) that stops
for ``ros_timeout_s`` makes the loop send the RSI stop signal, as does
:meth:`RsiServer.shutdown`.

Events for the log are queued in :attr:`RsiServer.events` (the node logs them;
this module does no logging).
"""

from __future__ import annotations

import collections
import socket
import threading
import time
from collections.abc import Callable

from weld_rsi_bridge.controller import RsiController
from weld_rsi_bridge.errors import MalformedDatagram
from weld_rsi_bridge.protocol import RsiConfig, parse_datagram
from weld_rsi_bridge.safety import Watchdog

# Python hands the GIL over every 5 ms by default: a busy ROS thread could then
# hold the RSI thread past a 4 ms cycle. The bridge process uses 0.1 ms.
SWITCH_INTERVAL_S = 0.0001
_BRIDGE_ELEMENTS = ('RIst', 'RSol', 'Delay')


class RsiServer:
    """The PC side of RSI on a thread of its own.

    Attributes:
        controller: The per-cycle controller.
        robot_address: (ip, port) of the robot being answered, None until the first datagram.
        received, replied, malformed, foreign, gaps: Counters.
        events: Messages for the log (deque of str; drained by the node).
    """

    def __init__(self, config: RsiConfig, controller: RsiController, bind_ip: str = '0.0.0.0',
                 port: int | None = None, robot_ip: str = '', watchdog_s: float = 0.1,
                 ros_timeout_s: float = 3.0,
                 on_cycle: Callable[[RsiServer], None] | None = None,
                 on_cycle_every: int = 1):
        """Open the socket (not yet serving).

        Args:
            config: The RSI configuration (PORT is used unless ``port`` is given).
            controller: The controller to answer with.
            bind_ip: Local address to bind.
            port: Local port; None for the config's PORT, 0 for any free port.
            robot_ip: Only datagrams from this IP are answered; '' locks onto the first sender.
            watchdog_s: Silence after which the robot counts as disconnected, s.
            ros_timeout_s: Heartbeat silence after which the RSI stop is sent, s (0: off).
            on_cycle: Called on the RSI thread after every ``on_cycle_every``-th reply
                (for publishing); exceptions are caught and queued as events.
            on_cycle_every: Decimation of ``on_cycle``.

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
        self.events: collections.deque[str] = collections.deque(maxlen=1000)
        self.received = 0
        self.replied = 0
        self.malformed = 0
        self.foreign = 0
        self.gaps = 0
        self.connected = False
        self.last_error = ''
        self._heartbeat_s = time.monotonic()
        self._ros_stop_sent = False
        self._running = threading.Event()
        self._socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self._socket.bind((bind_ip, config.port if port is None else port))
        self._socket.settimeout(0.01)
        self._thread = threading.Thread(target=self._run, name='rsi_udp', daemon=True)

    @property
    def port(self) -> int:
        """The local UDP port actually bound."""
        return self._socket.getsockname()[1]

    def start(self) -> None:
        """Start answering on the RSI thread."""
        self._running.set()
        self._thread.start()

    def heartbeat(self) -> None:
        """Tell the loop the ROS side is alive (call from a ROS timer)."""
        self._heartbeat_s = time.monotonic()
        if self._ros_stop_sent:
            self._ros_stop_sent = False

    def shutdown(self, send_stop: bool = True, linger_s: float = 0.1) -> None:
        """Stop the loop; first answer ``linger_s`` more with the RSI stop signal.

        Args:
            send_stop: Send the stop signal before closing (the ROS side is going away).
            linger_s: How long to keep answering with it, s.
        """
        if send_stop and self._running.is_set() and self.robot_address is not None:
            self.controller.submit(('stop', 'the bridge is shutting down'))
            time.sleep(linger_s)
        self._running.clear()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)
        self._socket.close()

    def _event(self, message: str) -> None:
        self.events.append(message)

    def _run(self) -> None:
        sock = self._socket
        controller = self.controller
        count = 0
        while self._running.is_set():
            try:
                data, address = sock.recvfrom(65536)
            except TimeoutError:
                self._check_watchdog()
                continue
            except OSError as exc:
                if not self._running.is_set():
                    break
                self._event(f'socket error: {exc}')
                continue
            now = time.monotonic()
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
                datagram = parse_datagram(data, 'Rob', _BRIDGE_ELEMENTS)
                if self.watchdog.expired(now):
                    controller.submit(('gap',))
                reply = controller.step(datagram)
            except MalformedDatagram as exc:
                self.malformed += 1
                self.last_error = str(exc)
                continue
            sock.sendto(reply, address)
            self.replied += 1
            if address != self.robot_address:
                self.robot_address = address
            self.watchdog.feed(now)
            if not self.connected:
                self.connected = True
                self._event('robot datagrams arriving')
            if self.ros_timeout_s > 0 and not self._ros_stop_sent and \
                    now - self._heartbeat_s > self.ros_timeout_s:
                self._ros_stop_sent = True
                controller.submit(('stop', f'the ROS side was silent for more than '
                                           f'{self.ros_timeout_s:.1f} s'))
                self._event('ROS side unresponsive: RSI stop sent')
            count += 1
            if self.on_cycle is not None and count % self.on_cycle_every == 0:
                try:
                    self.on_cycle(self)
                except Exception as exc:  # noqa: BLE001 - a publisher error must not stop RSI
                    self._event(f'on_cycle failed: {exc!r}')
            # Duplicate-free loop: check the watchdog only when idle (above).

    def _check_watchdog(self) -> None:
        now = time.monotonic()
        if self.connected and self.watchdog.expired(now):
            self.connected = False
            self.gaps += 1
            self._event(f'robot datagrams stopped ({self.watchdog.silence_s(now) * 1e3:.0f} ms '
                        'without one)')
