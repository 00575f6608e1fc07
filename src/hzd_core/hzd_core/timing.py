"""Periodic deadlines and the one meaning of "overrun" for every 1 kHz loop of the stack.

The controller's loop, the drivers' bring-up loop and the simulated boards all tick on absolute
deadlines: tick k is due at ``start + k * period``, so a late tick does not push the later ones back.

* A tick **overruns** when it finishes after the time the next tick was due (``overruns``).
* After an overrun the loop either runs the late ticks back to back, while it is at most
  ``catch_up_ticks`` behind (a simulator keeps its simulated time on the wall clock that way), or
  skips the ticks whose time has passed (``skipped``): a controller must never send a burst of
  commands computed from old states, so it uses ``catch_up_ticks=0``.
"""

from __future__ import annotations

import gc
import time


class PeriodicDeadlines:
    """Absolute deadlines every ``period`` seconds from ``start``, with overrun and skip counters."""

    def __init__(self, period: float, start: float, *, catch_up_ticks: int = 0):
        if not period > 0:
            raise ValueError(f"period must be positive, got {period}")
        if catch_up_ticks < 0:
            raise ValueError(f"catch_up_ticks must be >= 0, got {catch_up_ticks}")
        self.period = float(period)
        self.due = float(start)              # when the current tick was (or is) due
        self.catch_up_ticks = int(catch_up_ticks)
        self.overruns = 0
        self.skipped = 0

    def restart(self, start: float) -> None:
        """Begin again from ``start`` (a loop stopped and started again); the counters keep counting."""
        self.due = float(start)

    def tick_finished(self, now: float) -> float:
        """Account for a tick that finished at ``now``; returns when the next tick is due."""
        self.due += self.period
        late = now - self.due
        if late > 0:
            self.overruns += 1
            if late > self.catch_up_ticks * self.period:
                missed = int(late // self.period) + 1
                self.skipped += missed
                self.due += missed * self.period      # the next deadline lies ahead again: no burst
        return self.due

    def shift(self, seconds: float) -> float:
        """Move every later deadline by ``seconds`` (negative: earlier); returns the next one."""
        self.due += float(seconds)
        return self.due


class PhaseAligner:
    """Keeps a loop's ticks just after its peer's packets arrive.

    A controller and its board each tick at 1 kHz on clocks of their own; at a random relative phase
    the board's STATE waits up to a whole period before a tick reads it, and the STATE -> COMMAND
    round trip is that wait plus the tick. Each tick reports ``lead``: how long before its deadline the
    peer's newest packet arrived (None: not by the deadline). Every ``window`` ticks, when the median
    lead is more than ``tolerance`` away from ``target``, ``shift()`` says how far to move the deadlines
    (once; the shortest way round the period), else 0. Drifting clocks are followed window by window.
    """

    def __init__(self, period: float, *, target: float, tolerance: float, window: int = 200):
        if not 0 < target < period or not 0 < tolerance < period:
            raise ValueError(f"target and tolerance must lie in (0, period = {period}), got {target}, {tolerance}")
        self.period, self.target, self.tolerance, self.window = float(period), float(target), float(tolerance), window
        self._leads: list[float] = []
        self._seen = 0
        self.shifts = 0
        self.median_lead = float("nan")

    def observe(self, lead: float | None) -> None:
        self._seen += 1
        if lead is not None:
            self._leads.append(lead)

    def shift(self) -> float:
        """Seconds to add to the loop's deadlines now (0 while the phase is right or not yet measured)."""
        if self._seen < self.window:
            return 0.0
        leads, self._leads, self._seen = self._leads, [], 0
        if len(leads) < self.window // 2:
            return 0.0          # the peer is mostly late or silent: nothing to align to
        self.median_lead = sorted(leads)[len(leads) // 2]
        error = self.median_lead - self.target          # > 0: the packet waits too long, tick earlier
        if abs(error) <= self.tolerance:
            return 0.0
        self.shifts += 1
        return -((error + self.period / 2) % self.period - self.period / 2)


class CollectorPauses:
    """How often Python's garbage collector ran in this process, and its longest pause, per generation.

    A 1 kHz loop in Python stops for as long as a collection takes; this makes that visible (the
    controller's /diagnostics and the simulators' summaries report it). ``install()`` adds a
    ``gc.callbacks`` hook (two clock reads per collection); ``uninstall()`` removes it.
    """

    def __init__(self, clock=time.perf_counter):
        self._clock = clock
        self._started = 0.0
        self.collections = [0, 0, 0]
        self.longest = [0.0, 0.0, 0.0]      # s

    def install(self) -> CollectorPauses:
        if self._on_collection not in gc.callbacks:
            gc.callbacks.append(self._on_collection)
        return self

    def uninstall(self) -> None:
        if self._on_collection in gc.callbacks:
            gc.callbacks.remove(self._on_collection)

    def _on_collection(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._started = self._clock()
            return
        generation = info["generation"]
        self.collections[generation] += 1
        self.longest[generation] = max(self.longest[generation], self._clock() - self._started)

    def as_dict(self) -> dict:
        return {"gc_collections": list(self.collections),
                "gc_longest_ms": [round(1e3 * pause, 3) for pause in self.longest]}
