"""The simulation clock and its pacing against the wall clock.

The node works in ticks of a whole number of IMU samples. Simulation time is exact
(tick k starts at ``k * samples_per_tick / rate_hz``); the wall clock only paces it:

* ``speed = 1.0``: real time, every tick end has an *absolute* wall deadline
  ``wall0 + t_sim / speed`` (never ``sleep(tick)``), so lateness never accumulates:
  a late tick is followed by shorter waits until the schedule is met again (no drift);
* ``speed = k``: the same with the deadlines k times closer together;
* ``speed = None``: as fast as possible; the bus paces the node (a full receive
  queue makes ``send`` wait, see ``node.FirmwareNode``).
"""

from __future__ import annotations

import collections
import threading
import time

MAX_TICK_S = 0.05
"""Longest paced tick (simulation time): commands take effect within this."""

UNPACED_TICK_S = 0.1
"""Tick at full speed: long enough to spread the per-block costs (IMU model, encoders)."""

TARGET_WALL_TICK_S = 0.005
"""Wall-clock length aimed at for a paced tick (below, Python's overhead per tick shows)."""


def samples_per_tick(rate_hz: int, speed: float | None) -> int:
    """Samples per tick: about 5 ms of wall time per tick when paced (at least one
    sample, at most ``MAX_TICK_S`` of simulation time), ``UNPACED_TICK_S`` at full speed."""
    tick_sim_s = UNPACED_TICK_S if speed is None else min(MAX_TICK_S, TARGET_WALL_TICK_S * speed)
    return max(1, round(tick_sim_s * rate_hz))


class SimClock:
    """Paces simulation time against ``time.perf_counter``.

    Parameters
    ----------
    speed : float or None
        Simulation seconds per wall second; None runs unpaced.
    history : int
        How many tick latenesses to keep for :attr:`lateness_s` (the newest).
    """

    def __init__(self, speed: float | None, history: int = 200_000) -> None:
        if speed is not None and not speed > 0:
            raise ValueError(f"speed must be > 0 or None, got {speed}")
        self.speed = speed
        self._wall0: float | None = None
        self._sim0 = 0.0
        self.lateness_s: collections.deque[float] = collections.deque(maxlen=history)
        """Wall time by which each paced deadline was missed, s (0 or more)."""

    def start(self, sim_t0_s: float = 0.0) -> None:
        """Anchor simulation time ``sim_t0_s`` at the wall clock's now."""
        self._wall0 = time.perf_counter()
        self._sim0 = sim_t0_s

    def deadline(self, sim_t_s: float) -> float:
        """Wall time (perf_counter) at which simulation time ``sim_t_s`` is due."""
        return self._wall0 + (sim_t_s - self._sim0) / self.speed

    def ticks_due(self, sim_t_s: float, tick_s: float, max_ticks: int) -> int:
        """How many ticks of ``tick_s`` from ``sim_t_s`` on are due already (at least 1, at
        most ``max_ticks``): after a stall the node plans them as one block and so catches
        up at a fraction of the per-tick cost, keeping to the absolute schedule."""
        if self.speed is None:
            return 1
        behind_s = time.perf_counter() - self.deadline(sim_t_s + tick_s)
        if behind_s <= 0:
            return 1
        return min(max_ticks, 1 + int(behind_s * self.speed / tick_s))

    def wait_until(self, sim_t_s: float, stop_event: threading.Event, missed_s=()) -> None:
        """Block until ``sim_t_s`` is due (at once when unpaced or late); a set
        ``stop_event`` ends the wait early. Records the lateness of the wake-up for
        ``sim_t_s`` and for each earlier tick end in ``missed_s`` planned with it."""
        if self.speed is None:
            return
        deadline = self.deadline(sim_t_s)
        remaining = deadline - time.perf_counter()
        if remaining > 0 and stop_event.wait(remaining):
            return
        now = time.perf_counter()
        for t in missed_s:
            self.lateness_s.append(max(0.0, now - self.deadline(t)))
        self.lateness_s.append(max(0.0, now - deadline))
