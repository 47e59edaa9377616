"""The RSI answering loop in a process of its own, and the ROS node's handle on it.

The bridge node's executor threads and the RSI loop would share one GIL in one
process; a callback holding it delays a reply. So the loop
(:class:`~weld_rsi_bridge.udp_server.RsiServer` with its
:class:`~weld_rsi_bridge.controller.RsiController`) runs in a child Python
process (``python -m weld_rsi_bridge.loop_process``) that imports no ROS at
all, and the node talks to it through :class:`RsiLoopProcess`, which offers the
controller's interface (``plan_move``, ``submit``, ``snapshot``) and the
server's (``port``, ``connected``, counters, ``events``, ``heartbeat``,
``shutdown``).

The link is one ``AF_UNIX`` ``SOCK_SEQPACKET`` socket pair (one pickled tuple
per message, order kept):

* node -> loop: commands (``('move', id, spec, arc, stop_on_touch)``, ``('cancel', id)``,
  ``('correct', ...)``, ``('stop', reason)``, ``('reset',)``,
  ``('clear_correction',)``, ``('limits', SafetyLimits)``, ``('welder', outputs)``),
  ``('heartbeat',)``,
  ``('settings', watchdog_s, ros_timeout_s)``, ``('shutdown', send_stop, linger_s)``.
  The loop reads them without blocking after each reply, before it prepares
  the next one, so a command takes effect within two cycles.
* loop -> node: ``('state', ...)`` in the first cycle of each move's path and
  then every ``state_every`` cycles of the robot's clock (IPOC) from it, so
  that the poses a node interpolates fall on the same places of a motion
  however long the rests before it and however the replies went, and (flagged
  as not windowed) in each cycle the welder's I/O changes; queued in order, never
  waited for, when the node does not read at once, and dropped only past a
  minute's worth), ``('done', id, ...)`` when a move
  ends and ``('event', text)`` (queued until the node reads them).

The UDP socket is bound by the node (so a bad port fails there) and handed to
the child. The child never outlives the node's will: when the link closes
(the node process died, even by SIGKILL) or on SIGTERM it answers with the RSI
stop signal for ``linger`` and exits; SIGINT (a terminal's Ctrl-C reaching the
whole process group) is left to the node, which stops it through the link.
"""

from __future__ import annotations

import collections
import dataclasses
import gc
import itertools
import os
import pickle
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Callable

import numpy as np

from weld_rsi_bridge.controller import ControllerSnapshot, MoveHandle, RsiController
from weld_rsi_bridge.errors import MoveRejected, RsiConfigError
from weld_rsi_bridge.protocol import RsiConfig
from weld_rsi_bridge.safety import SafetyLimits, check_move
from weld_rsi_bridge.trajectory import LinearMove, WeaveSpec
from weld_rsi_bridge.welder_channels import WelderChannels

_MAX_MESSAGE = 1 << 16
# Snapshots and poses cross the link as plain tuples: a dataclass or a numpy array
# costs ten times more to pickle.
_SNAPSHOT_FIELDS = tuple(f.name for f in dataclasses.fields(ControllerSnapshot))


def _pack_snapshot(snapshot: ControllerSnapshot) -> tuple:
    return tuple(getattr(snapshot, name) for name in _SNAPSHOT_FIELDS)


def _pack_nominal(nominal) -> tuple | None:
    return None if nominal is None else (nominal[0].tolist(), nominal[1].tolist())


def _unpack_nominal(packed) -> tuple[np.ndarray, np.ndarray] | None:
    return None if packed is None else (np.array(packed[0]), np.array(packed[1]))
_LINGER_S = 0.2
# states queued for a node that does not read: a minute of 4 ms cycles
_MAX_QUEUED_STATES = 15000


class LoopProcessError(RsiConfigError):
    """The RSI loop process could not start (the message says why)."""


# --- the child ---------------------------------------------------------------------


class _ChildLink:
    """The loop process's end of the link: commands in, state out, never blocking."""

    def __init__(self, ipc: socket.socket, server, state_every: int):
        self.ipc = ipc
        self.server = server
        self.state_every = max(1, int(state_every))
        self.handles: dict[int, MoveHandle] = {}
        # (pickled message, is a state) in send order
        self.outbox: collections.deque[tuple[bytes, bool]] = collections.deque()
        self._queued_states = 0
        self.dropped_states = 0
        self._window_ms = self.state_every * server.controller.cycle_ms
        self._last_window: int | None = None
        self._origin_ipoc = 0          # the windows count from the latest path's first cycle
        self._welder_io = server.controller.welder_io

    def _poll(self) -> None:
        server, controller = self.server, self.server.controller
        while True:
            try:
                data = self.ipc.recv(_MAX_MESSAGE)
            except BlockingIOError:
                return
            except OSError:
                data = b''
            if not data:
                if server._exit_at is None:
                    server.request_exit('the ROS node is gone', True, _LINGER_S)
                return
            message = pickle.loads(data)
            kind = message[0]
            if kind == 'heartbeat':
                server.heartbeat()
            elif kind == 'move':
                _, move_id, spec, arc, stop_on_touch = message
                try:
                    handle = MoveHandle(LinearMove(*spec), arc=arc, stop_on_touch=stop_on_touch)
                except MoveRejected as exc:
                    self._send_important(('done', move_id, False, f'refused: {exc}', None,
                                          float('nan'), float('nan'), 0.0, 0.0,
                                          _pack_snapshot(controller.snapshot),
                                          _pack_nominal(controller._nominal),
                                          (None, None, float('nan'), float('nan'), False)))
                    continue
                handle.move_id = move_id
                self.handles[move_id] = handle
                controller.submit(('move', handle))
            elif kind == 'cancel':
                handle = self.handles.get(message[1])
                if handle is not None:
                    controller.submit(('cancel', handle))
            elif kind == 'settings':
                server.watchdog.timeout_s = float(message[1])
                server.ros_timeout_s = float(message[2])
            elif kind == 'shutdown':
                server.request_exit('the bridge is shutting down', bool(message[1]),
                                    float(message[2]))
            else:
                controller.submit(message)

    def _send_important(self, message: tuple) -> None:
        self.outbox.append((pickle.dumps(message, pickle.HIGHEST_PROTOCOL), False))

    def _queue_state(self, windowed: bool) -> None:
        # every state reaches the node, in order: a pose left out would change what a
        # scan interpolates. Only past the cap (the node not reading for many seconds)
        # are new ones dropped, and counted.
        if self._queued_states >= _MAX_QUEUED_STATES:
            self.dropped_states += 1
            return
        self.outbox.append((self._state(windowed), True))
        self._queued_states += 1

    def _flush(self) -> bool:
        """Send queued messages; False if the link is full."""
        while self.outbox:
            data, is_state = self.outbox[0]
            try:
                self.ipc.send(data)
            except BlockingIOError:
                return False
            except OSError:
                self.outbox.clear()
                self._queued_states = 0
                return False
            self.outbox.popleft()
            self._queued_states -= is_state
        return True

    def _state(self, windowed: bool) -> bytes:
        server, controller = self.server, self.server.controller
        handle = controller._handle or controller._finishing
        progress = None if handle is None or not hasattr(handle, 'move_id') else (
            handle.move_id, handle.progress, handle.remaining_mm, handle.current_frame)
        return pickle.dumps(
            ('state', _pack_snapshot(controller.snapshot), _pack_nominal(controller._nominal),
             progress,
             (server.received, server.replied, server.fast_replies, server.malformed,
              server.foreign, server.gaps, server.connected, server.robot_address,
              self.dropped_states), windowed), pickle.HIGHEST_PROTOCOL)

    def exchange(self, force_state: bool = False) -> None:
        """Read commands, report finished moves and events, and (every Nth call) the state."""
        self._poll()
        controller, server = self.server.controller, self.server
        while controller.finished:
            handle = controller.finished.popleft()
            move_id = getattr(handle, 'move_id', None)
            if move_id is None:
                continue
            self.handles.pop(move_id, None)
            # With the state after it, so that the node plans the next move from here.
            self._send_important(('done', move_id, handle.success, handle.message,
                                  handle.final_frame, handle.position_error_mm,
                                  handle.orientation_error_deg, handle.progress,
                                  handle.remaining_mm, _pack_snapshot(controller.snapshot),
                                  _pack_nominal(controller._nominal),
                                  (handle.started_ipoc, handle.finished_ipoc,
                                   handle.started_wall_s, handle.finished_wall_s,
                                   handle.touched)))
        while server.events:
            self._send_important(('event', server.events.popleft()))
        ipoc = controller.last_ipoc
        started = controller.path_start_ipoc
        if started is not None and started > self._origin_ipoc:
            self._origin_ipoc = started
            self._last_window = None
        window = (ipoc - self._origin_ipoc) // self._window_ms if ipoc is not None else None
        welder_io = controller.welder_io
        windowed = force_state or window != self._last_window
        if windowed or welder_io != self._welder_io:
            # a change of the welder's I/O is reported in its cycle, not at the next window
            self._last_window = window
            self._welder_io = welder_io
            self._queue_state(windowed)
        self._flush()

    def on_cycle(self, server) -> None:
        self.exchange()

    def on_idle(self, server) -> None:
        self.exchange(force_state=True)


def child_main(udp_fd: int, ipc_fd: int) -> int:
    """The loop process: read the set-up from the link, then answer until told or orphaned.

    Args:
        udp_fd: File descriptor of the bound UDP socket.
        ipc_fd: File descriptor of this end of the SEQPACKET link.

    Returns:
        The exit code (0; 2 when the set-up is invalid).
    """
    from weld_rsi_bridge.udp_server import RsiServer
    from weld_core.errors import WeldError

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    ipc = socket.socket(fileno=ipc_fd)
    udp = socket.socket(fileno=udp_fd)
    setup = pickle.loads(ipc.recv(_MAX_MESSAGE))
    try:
        controller = RsiController(setup['config'], setup['mode'], setup['cycle_s'],
                                   setup['limits'], stop_key=setup['stop_key'],
                                   rotation_speed_deg_s=setup['rotation_speed_deg_s'],
                                   welder=setup['welder'],
                                   arc_start_timeout_s=setup['arc_start_timeout_s'],
                                   arc_loss_s=setup['arc_loss_s'])
    except WeldError as exc:
        ipc.send(pickle.dumps(('error', str(exc))))
        return 2
    link: _ChildLink | None = None
    server = RsiServer(setup['config'], controller, robot_ip=setup['robot_ip'],
                       watchdog_s=setup['watchdog_s'], ros_timeout_s=setup['ros_timeout_s'],
                       on_cycle=lambda s: link.on_cycle(s), on_idle=lambda s: link.on_idle(s),
                       sock=udp)
    link = _ChildLink(ipc, server, setup['state_every'])

    def on_term(signum, frame):
        server.request_exit('the RSI loop process was terminated', True, _LINGER_S)

    signal.signal(signal.SIGTERM, on_term)
    priority = int(setup.get('rt_priority', 0))
    if priority > 0:
        # As a real RSI PC runs its loop (ros2_control's controller manager does the same):
        # real-time scheduling, so that other processes cannot delay a reply.
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            server.events.append(f'RSI loop process {os.getpid()} at SCHED_FIFO priority {priority}')
        except (OSError, AttributeError) as exc:
            server.events.append(f'RSI loop process: SCHED_FIFO priority {priority} not permitted '
                                 f'({exc}); it runs with normal scheduling')
    ipc.send(pickle.dumps(('ready', controller.has_stop_signal)))
    ipc.setblocking(False)
    # Everything allocated so far is permanent: keep it out of the cyclic GC's
    # full collections, whose pauses would land on replies.
    gc.collect()
    gc.freeze()
    server.serve()
    link.exchange(force_state=True)
    udp.close()
    ipc.close()
    return 0


# --- the node's side ----------------------------------------------------------------


class RsiLoopProcess:
    """Starts the loop process and stands in for its controller and server (see the module docstring).

    Attributes:
        snapshot: The controller's latest snapshot (replaced on each state message).
        events: Log messages from the loop (deque of str; drained by the node).
        received, replied, fast_replies, malformed, foreign, gaps: The loop's counters.
        connected: Robot datagrams arriving (loop's watchdog).
        robot_address: (ip, port) being answered, None before the first datagram.
        alive: False once the loop process has ended.
        windowed: The latest state message is one of the ``state_every`` windows
            (not only a change of the welder's I/O).
    """

    def __init__(self, config: RsiConfig, mode: str, cycle_s: float, limits: SafetyLimits,
                 stop_key: str = 'Stop', rotation_speed_deg_s: float = 60.0,
                 bind_ip: str = '0.0.0.0', port: int | None = None, robot_ip: str = '',
                 watchdog_s: float = 0.1, ros_timeout_s: float = 3.0, state_every: int = 1,
                 on_state: Callable[[RsiLoopProcess], None] | None = None,
                 rt_priority: int = 0, start_timeout_s: float = 60.0,
                 welder: WelderChannels | None = None, arc_start_timeout_s: float = 1.0,
                 arc_loss_s: float = 0.02):
        """Bind the UDP socket, start the loop process and wait until it serves.

        Args:
            config: The RSI configuration (PORT used unless ``port`` is given).
            mode: ``relative`` or ``absolute``.
            cycle_s: RSI cycle, s.
            limits: Safety limits.
            stop_key: RECEIVE field of the RSI stop signal.
            rotation_speed_deg_s: Highest orientation speed of moves, deg/s.
            bind_ip: Local address.
            port: Local UDP port; None for the config's, 0 for any free one.
            robot_ip: The robot's IP; '' locks onto the first sender.
            watchdog_s: Robot silence that counts as disconnected, s.
            ros_timeout_s: Heartbeat silence after which the loop sends the stop, s (0: off).
            state_every: Send the state every N replies (each one calls ``on_state``).
            on_state: Called on the reader thread after each state message (publishing).
            rt_priority: SCHED_FIFO priority of the loop process, 1..99 (0: normal
                scheduling); where not permitted it runs normally and says so in an event.
            start_timeout_s: Wait this long for the process to serve, s.
            welder, arc_start_timeout_s, arc_loss_s: The welder's channels and
                the arc's timing (see :class:`RsiController`).

        Raises:
            OSError: The UDP socket cannot be bound.
            LoopProcessError: The process did not start or refused the set-up.
        """
        self.mode = mode
        self.cycle_s = float(cycle_s)
        self.limits = limits
        self.rotation_speed_deg_s = float(rotation_speed_deg_s)
        self.on_state = on_state
        self.snapshot = ControllerSnapshot()
        self.events: collections.deque[str] = collections.deque(maxlen=1000)
        self.received = self.replied = self.fast_replies = 0
        self.malformed = self.foreign = self.gaps = self.dropped_states = 0
        self.connected = False
        self.robot_address: tuple[str, int] | None = None
        self.alive = True
        self.windowed = False
        self._nominal: tuple[np.ndarray, np.ndarray] | None = None
        self._handles: dict[int, MoveHandle] = {}
        self._ids = itertools.count(1)
        self._send_lock = threading.Lock()
        self._watchdog_s, self._ros_timeout_s = float(watchdog_s), float(ros_timeout_s)
        udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            udp.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            udp.bind((bind_ip, config.port if port is None else port))
            self.port: int = udp.getsockname()[1]
            self._ipc, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
            try:
                self._process = subprocess.Popen(
                    [sys.executable, '-m', 'weld_rsi_bridge.loop_process', str(udp.fileno()),
                     str(child.fileno())], pass_fds=(udp.fileno(), child.fileno()))
            finally:
                child.close()
        finally:
            udp.close()            # the child holds its own descriptor
        self._send({'config': config, 'mode': mode, 'cycle_s': self.cycle_s, 'limits': limits,
                    'stop_key': stop_key, 'rotation_speed_deg_s': self.rotation_speed_deg_s,
                    'robot_ip': robot_ip, 'watchdog_s': watchdog_s,
                    'ros_timeout_s': ros_timeout_s, 'state_every': state_every,
                    'rt_priority': int(rt_priority), 'welder': welder,
                    'arc_start_timeout_s': float(arc_start_timeout_s),
                    'arc_loss_s': float(arc_loss_s)})
        self._ipc.settimeout(start_timeout_s)
        try:
            reply = pickle.loads(self._ipc.recv(_MAX_MESSAGE) or pickle.dumps(
                ('error', 'it exited before serving (its traceback is in this output)')))
        except (TimeoutError, OSError) as exc:
            self._process.kill()
            raise LoopProcessError(f'the RSI loop process did not start: {exc}') from exc
        if reply[0] != 'ready':
            self._process.wait(timeout=5)
            raise LoopProcessError(f'the RSI loop process refused the set-up: {reply[1]}')
        self.has_stop_signal = bool(reply[1])
        self._ipc.settimeout(None)
        self._reader = threading.Thread(target=self._read, name='rsi_link', daemon=True)
        self._reader.start()

    # --- the controller's interface --------------------------------------------------

    def plan_move(self, target_rotation: np.ndarray, target_position_mm: np.ndarray,
                  speed_mm_s: float, acceleration_mm_s2: float,
                  weave: WeaveSpec | None = None) -> MoveHandle:
        """Plan a move from the loop's current nominal pose and check it (as RsiController.plan_move).

        Raises:
            MoveRejected: No robot connection yet, RSI stopped, the loop gone, or a limit broken.
        """
        if not self.alive:
            raise MoveRejected('the RSI loop process has ended')
        nominal = self._nominal
        if nominal is None:
            raise MoveRejected('no robot datagram received yet: the start pose is unknown')
        if self.snapshot.stopped:
            raise MoveRejected('RSI stop is active: reset it first')
        move = LinearMove(nominal[0].copy(), nominal[1].copy(), target_rotation,
                          target_position_mm, speed_mm_s, acceleration_mm_s2, self.cycle_s,
                          self.rotation_speed_deg_s, weave)
        check_move(self.limits, move)
        return MoveHandle(move)

    def submit(self, command: tuple) -> None:
        """Send a command to the loop (the RsiController.submit commands; never blocks long)."""
        kind = command[0]
        if kind == 'move':
            handle: MoveHandle = command[1]
            move_id = next(self._ids)
            handle.move_id = move_id
            self._handles[move_id] = handle
            m = handle.move
            spec = (m.start_rotation, m.start_position_mm, m.target_rotation,
                    m.target_position_mm, m.speed_mm_s, m.acceleration_mm_s2, m.cycle_s,
                    self.rotation_speed_deg_s, m.weave)
            if not self._send(('move', move_id, spec, handle.arc, handle.stop_on_touch)):
                self._fail(move_id, 'the RSI loop process has ended')
        elif kind == 'cancel':
            self._send(('cancel', getattr(command[1], 'move_id', None)))
        elif kind == 'limits':
            self.limits = command[1]
            self._send(command)
        else:
            self._send(command)

    def set_limits(self, limits: SafetyLimits) -> None:
        """New safety limits (checked here on planning, in the loop every cycle)."""
        self.submit(('limits', limits))

    # --- the server's interface -------------------------------------------------------

    def heartbeat(self) -> None:
        """Tell the loop the ROS side is alive (call from a ROS timer)."""
        self._send(('heartbeat',))

    def set_timeouts(self, watchdog_s: float | None = None, ros_timeout_s: float | None = None) -> None:
        """Change the robot watchdog and the ROS heartbeat timeout, s."""
        if watchdog_s is not None:
            self._watchdog_s = float(watchdog_s)
        if ros_timeout_s is not None:
            self._ros_timeout_s = float(ros_timeout_s)
        self._send(('settings', self._watchdog_s, self._ros_timeout_s))

    def shutdown(self, send_stop: bool = True, linger_s: float = 0.1) -> None:
        """End the loop process; first it answers ``linger_s`` with the stop signal."""
        self._send(('shutdown', send_stop, linger_s))
        try:
            self._process.wait(timeout=linger_s + 5.0)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()
        try:
            self._ipc.close()
        except OSError:
            pass

    @property
    def pid(self) -> int:
        """Process id of the loop process."""
        return self._process.pid

    # --- the link ---------------------------------------------------------------------

    def _send(self, message) -> bool:
        data = pickle.dumps(message, pickle.HIGHEST_PROTOCOL)
        with self._send_lock:
            try:
                self._ipc.send(data)
                return True
            except OSError:
                return False

    def _fail(self, move_id: int, message: str) -> None:
        handle = self._handles.pop(move_id, None)
        if handle is not None:
            handle.success = False
            handle.message = message
            handle.done.set()

    def _read(self) -> None:
        while True:
            try:
                data = self._ipc.recv(_MAX_MESSAGE)
            except OSError:
                data = b''
            if not data:
                break
            message = pickle.loads(data)
            kind = message[0]
            if kind == 'state':
                _, snapshot, nominal, progress, counters, self.windowed = message
                (self.received, self.replied, self.fast_replies, self.malformed, self.foreign,
                 self.gaps, self.connected, self.robot_address, self.dropped_states) = counters
                self._nominal = _unpack_nominal(nominal)
                self.snapshot = ControllerSnapshot(*snapshot)
                if progress is not None:
                    handle = self._handles.get(progress[0])
                    if handle is not None:
                        handle.progress, handle.remaining_mm, handle.current_frame = progress[1:]
                if self.on_state is not None:
                    try:
                        self.on_state(self)
                    except Exception as exc:  # noqa: BLE001 - publishing must not end the link
                        self.events.append(f'on_state failed: {exc!r}')
            elif kind == 'done':
                (_, move_id, success, text, frame, position_error_mm, orientation_error_deg,
                 progress, remaining_mm, snapshot, nominal, stamps) = message
                self._nominal = _unpack_nominal(nominal)
                self.snapshot = ControllerSnapshot(*snapshot)
                handle = self._handles.pop(move_id, None)
                if handle is not None:
                    handle.success, handle.message, handle.final_frame = success, text, frame
                    handle.position_error_mm = position_error_mm
                    handle.orientation_error_deg = orientation_error_deg
                    handle.progress, handle.remaining_mm = progress, remaining_mm
                    (handle.started_ipoc, handle.finished_ipoc, handle.started_wall_s,
                     handle.finished_wall_s, handle.touched) = stamps
                    if frame is not None:
                        handle.current_frame = frame
                    handle.done.set()
            elif kind == 'event':
                self.events.append(message[1])
        self.alive = False
        self.connected = False
        self.events.append('the RSI loop process ended: no more replies to the robot')
        for move_id in list(self._handles):
            self._fail(move_id, 'the RSI loop process ended')


if __name__ == '__main__':
    sys.exit(child_main(int(sys.argv[1]), int(sys.argv[2])))
