"""Sim time that waits for its consumers (pure).

In fast mode the simulated controller runs its RSI cycles as fast as the
bridge answers; a consumer of the simulated sensors (laser_profiler on the
profiles) may fall behind on a loaded machine, and its queue would then lose
samples that a real sensor's consumer keeps up with. Each such source holds a
*horizon*: the sim time up to which the cell may run. The controller starts a
cycle only while its sim time is within every horizon.

A source releases the gate with a zero horizon. A source that holds the gate
for ``timeout_s`` of wall time without a new horizon is dropped, so a crashed
consumer stalls the simulation for a bounded time only; it joins again with
its next horizon.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass


@dataclass(frozen=True)
class _Horizon:
    sim_s: float      # sim time the source can follow up to, s
    wall_s: float     # monotonic wall time of the update, s


class PaceGate:
    """The horizons of the pacing sources; whether a cycle at a sim time may run.

    Updates come from one thread (the node's subscription) and queries from
    another (the controller loop); a short lock guards the mapping, and its
    condition wakes a controller waiting in :meth:`wait` at each update, so a
    held controller (a SCHED_FIFO thread) sleeps instead of polling.

    Args:
        timeout_s: Wall time a source may hold the gate without a new horizon, s.
    """

    def __init__(self, timeout_s: float = 5.0) -> None:
        if not timeout_s > 0:
            raise ValueError(f'pace timeout must be > 0 s, not {timeout_s}')
        self.timeout_s = float(timeout_s)
        self._horizons: dict[str, _Horizon] = {}
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self.dropped: list[str] = []     # sources dropped for silence, for the node's log

    @property
    def sources(self) -> tuple[str, ...]:
        """Names of the sources that pace the simulation now."""
        with self._lock:
            return tuple(sorted(self._horizons))

    def update(self, source: str, horizon_s: float, wall_s: float) -> None:
        """Take a source's horizon.

        Args:
            source: Name of the pacing source (e.g. ``profile consumer``).
            horizon_s: Sim time it can follow up to, s; <= 0 releases the gate.
            wall_s: Monotonic wall time of the update, s.
        """
        with self._lock:
            if horizon_s > 0.0:
                self._horizons[source] = _Horizon(float(horizon_s), float(wall_s))
            else:
                self._horizons.pop(source, None)
            self._changed.notify_all()

    def allows(self, sim_time_s: float, wall_s: float) -> bool:
        """Whether a cycle at ``sim_time_s`` may run now (no source is behind).

        A source behind for longer than ``timeout_s`` is dropped (and named
        in :attr:`dropped`).

        Args:
            sim_time_s: Sim time of the cycle to run, s.
            wall_s: Monotonic wall time now, s.
        """
        with self._lock:
            return self._next_drop_s(sim_time_s, wall_s) is None

    def behind(self, sim_time_s: float) -> tuple[str, ...]:
        """Names of the sources whose horizon a cycle at ``sim_time_s`` (sim s) is past."""
        with self._lock:
            return tuple(sorted(name for name, horizon in self._horizons.items()
                                if sim_time_s > horizon.sim_s))

    def wait(self, sim_time_s: float, timeout_s: float) -> bool:
        """Block until a cycle at ``sim_time_s`` may run, at most ``timeout_s`` of wall time.

        Wakes at each :meth:`update` and when a source behind would be dropped.

        Args:
            sim_time_s: Sim time of the cycle to run, s.
            timeout_s: Longest wait, s (wall clock).

        Returns:
            Whether the cycle may run (False: the wait timed out).
        """
        deadline_s = time.monotonic() + timeout_s
        with self._lock:
            while True:
                now_s = time.monotonic()
                drop_s = self._next_drop_s(sim_time_s, now_s)
                if drop_s is None:
                    return True
                if now_s >= deadline_s:
                    return False
                self._changed.wait(min(deadline_s, drop_s) - now_s)

    def _next_drop_s(self, sim_time_s: float, wall_s: float) -> float | None:
        """None when no source is behind ``sim_time_s``, else when the first behind is dropped.

        Drops the sources behind for longer than the timeout; call with the lock held.
        """
        first_drop_s = None
        for source, horizon in list(self._horizons.items()):
            if sim_time_s <= horizon.sim_s:
                continue
            drop_s = horizon.wall_s + self.timeout_s
            if wall_s > drop_s:
                del self._horizons[source]
                self.dropped.append(source)
                continue
            first_drop_s = drop_s if first_drop_s is None else min(first_drop_s, drop_s)
        return first_drop_s


class AnsweredStream:
    """A sample stream whose consumer answers each sample: sim time stays within a lead of it.

    Sim time may run at most ``lead_s`` past the oldest sample not answered yet,
    and at most ``max_open`` sample periods (the consumer's queue must hold what
    is in flight), where given; with every sample answered nothing holds it. A lost sample
    holds no longer than the answers of the samples after it. Thread-safe
    (samples come from the controller's thread, answers from the node's).

    Args:
        gate: The controller's gate.
        source: The stream's name in the gate.
        lead_s: Sim time past the oldest open sample, s (> 0).
        max_open: Most sample periods in flight (None: no such bound).
    """

    def __init__(self, gate: PaceGate, source: str, lead_s: float,
                 max_open: int | None = None) -> None:
        if not lead_s > 0 or (max_open is not None and max_open < 1):
            raise ValueError(f'lead_s={lead_s!r} must be > 0 and max_open={max_open!r} >= 1')
        self.gate = gate
        self.source = source
        self.lead_s = float(lead_s)
        self.max_open = max_open
        self._lock = threading.Lock()
        self._published_s = -math.inf
        self._open_s: float | None = None

    def _hold(self, open_s: float, period_s: float) -> None:
        self._open_s = open_s
        lead_s = self.lead_s if self.max_open is None else \
            min(self.lead_s, self.max_open * period_s)
        self.gate.update(self.source, open_s + lead_s, time.monotonic())

    def published(self, sim_s: float, period_s: float) -> None:
        """A sample stamped ``sim_s`` went out (the stream's period ``period_s``, s)."""
        with self._lock:
            self._published_s = sim_s
            if self._open_s is None:
                self._hold(sim_s, period_s)

    def answered(self, sim_s: float, period_s: float) -> None:
        """The consumer answered the sample stamped ``sim_s``."""
        with self._lock:
            if self._open_s is None or sim_s < self._open_s - 1e-9:
                return
            if sim_s >= self._published_s - 1e-9:
                self._open_s = None
                self.gate.update(self.source, 0.0, time.monotonic())
            else:
                self._hold(sim_s + period_s, period_s)

    def release(self) -> None:
        """Nothing holds sim time any more (the stream stopped, or its consumer left)."""
        with self._lock:
            self._open_s = None
            self._published_s = -math.inf
            self.gate.update(self.source, 0.0, time.monotonic())
