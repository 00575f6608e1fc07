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
