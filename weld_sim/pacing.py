"""Lockstep of the fast-mode simulation: sim time waits for the simulated sensors (pure).

In fast mode the simulated controller runs its RSI cycles as fast as the
bridge answers, so sim time may outrun a simulated sensor that renders from
it: on a loaded machine the simulated profiler then renders a profile every
few simulated centimetres instead of every 0.2 mm, and the scan looks as if
profiles were lost on the way (a real scanCONTROL never falls behind the
robot). A sensor therefore publishes a *horizon* on ``/sim/pace``: the sim
time up to which it can follow (what it has processed, plus a lead). The
controller starts a cycle only while its sim time is within every active
horizon.

A source releases the gate with a zero horizon (e.g. the profiler when its
transfer stops). A source that falls silent while holding the gate for
``timeout_s`` of wall time is dropped, so a crashed sensor stalls the
simulation for a bounded time only; it joins again with its next horizon.
"""

from __future__ import annotations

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
            source: Name of the pacing source (e.g. ``sim_profiler``).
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


class PaceHorizon:
    """The horizons one pacing source publishes: what it processed plus a lead.

    A new horizon is due once it moved a quarter lead past the last one, so
    the source sends a few messages per lead of sim time, and the controller
    never reaches a horizon while the source keeps up.

    Args:
        lead_s: Sim time the controller may run ahead of what the source has
            processed, s (0: the source does not pace).
    """

    def __init__(self, lead_s: float) -> None:
        if lead_s < 0:
            raise ValueError(f'pace lead must be >= 0 s, not {lead_s}')
        self.lead_s = float(lead_s)
        self.published_s = 0.0       # the last horizon published (0: not pacing)

    def after(self, processed_s: float) -> float | None:
        """The horizon to publish after processing up to ``processed_s`` (sim s), or None."""
        horizon_s = processed_s + self.lead_s
        if self.lead_s > 0 and horizon_s >= self.published_s + 0.25 * self.lead_s:
            self.published_s = horizon_s
            return horizon_s
        return None

    def release(self) -> bool:
        """Stop pacing; True when a zero horizon must be published to say so."""
        was_pacing = self.published_s > 0
        self.published_s = 0.0
        return was_pacing
