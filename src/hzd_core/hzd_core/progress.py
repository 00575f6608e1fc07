"""Progress of a long, countable job: done/total, elapsed time and an estimate of the time left.

A study runs for minutes to hours and says nothing between its first and last line otherwise. The
reporter is told when a unit of work (a simulation run, a planned gait) finishes and writes a line
such as::

    hzd-evaluate study: runs 12/48 (25%), 1m05s elapsed, about 3m15s left

to its stream (stderr by default, so the results on stdout stay clean), at most once per
``interval`` seconds; the first line (how much there is to do) and the last one always appear. The
estimate is the mean time per finished unit times the units left: units that run in parallel
count by how fast they finish, so it holds for any number of workers. The clock is injectable, so
the arithmetic is tested without waiting.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO


def format_duration(seconds: float) -> str:
    """``42s``, ``3m05s`` or ``2h07m``: as precise as a person reading a progress line needs."""
    seconds = max(0, round(seconds))
    if seconds < 60:
        return f"{seconds}s"
    minutes, seconds = divmod(seconds, 60)
    if minutes < 60:
        return f"{minutes}m{seconds:02d}s"
    hours, minutes = divmod(minutes, 60)
    return f"{hours}h{minutes:02d}m"


class Progress:
    """Reports one phase after another (``start``), each advanced as its units finish (``advance``)."""

    def __init__(self, prefix: str = "", *, stream: TextIO | None = None,
                 clock: Callable[[], float] = time.monotonic, interval: float = 1.0):
        if interval < 0:
            raise ValueError(f"interval must be >= 0 s, got {interval}")
        self.prefix, self.stream, self.clock, self.interval = prefix, stream, clock, interval
        self.what, self.total, self.done = "", 0, 0
        self.started = self.last_written = clock()

    @classmethod
    def quiet(cls) -> Progress:
        """Counts and writes nothing: for a library call whose caller asked for no progress."""
        return cls(stream=_Discard())

    def start(self, what: str, total: int) -> None:
        """A new phase of ``total`` units (``what``: their name, e.g. "runs"); writes its first line."""
        if total < 0:
            raise ValueError(f"total must be >= 0, got {total}")
        self.what, self.total, self.done = what, int(total), 0
        self.started = self.clock()
        self._write()

    def advance(self, count: int = 1) -> None:
        """``count`` more units finished; writes a line if ``interval`` has passed or the phase is complete."""
        self.done = min(self.total, self.done + count)
        if self.done == self.total or self.clock() - self.last_written >= self.interval:
            self._write()

    def elapsed(self) -> float:
        return self.clock() - self.started

    def remaining(self) -> float | None:
        """Seconds left at the rate so far; None until a unit has finished (no rate to go by)."""
        if self.done == 0:
            return None
        return self.elapsed() / self.done * (self.total - self.done)

    def line(self) -> str:
        head = f"{self.prefix}: " if self.prefix else ""
        percent = 100 * self.done // self.total if self.total else 100
        text = f"{head}{self.what} {self.done}/{self.total} ({percent}%), {format_duration(self.elapsed())} elapsed"
        if self.done == self.total:
            return text + ", done"
        remaining = self.remaining()
        return text + (", estimating the time left" if remaining is None else
                       f", about {format_duration(remaining)} left")

    def _write(self) -> None:
        self.last_written = self.clock()
        stream = self.stream if self.stream is not None else sys.stderr
        print(self.line(), file=stream, flush=True)


class _Discard:
    def write(self, text: str) -> int:
        return len(text)

    def flush(self) -> None:
        pass
