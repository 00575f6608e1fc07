"""The 1 kHz control loop: its own thread, absolute deadlines, read -> update -> write.

Tick k is due at ``start + k * period`` (absolute deadlines: a late tick does not push the later ones
back). The thread sleeps until ``busy_wait`` seconds before the deadline and spins for the rest: at
SCHED_FIFO a sleep wakes tens of microseconds late on a busy virtual machine, and later when its virtual
CPU had time to halt. The default spin is the shortest that kept the period's p99 within a few
microseconds of 1 ms with the compiled tick while leaving the CPU to the simulated board that shares it
(the measurements are in docs/performance.md and CHANGELOG.md). At normal
priority a sleep can overshoot by a few hundred microseconds. Overruns and skipped ticks are
``hzd_core.timing.PeriodicDeadlines``'s, the one definition every loop of the stack uses: a tick
*overruns* when it finishes after the time the next tick was due; this loop then skips the ticks whose
time has already passed instead of running them back to back (no burst of stale commands).

Each tick hands the controller's ``ControlInfo`` to ``sink``: by default it is appended to ``samples``,
a bounded ``collections.deque`` that other threads drain (``append``/``popleft`` are atomic in
CPython; when nobody drains it the oldest samples are dropped); the control process passes the
shared-memory ring's ``write`` instead (``hzd_controller.sample_ring``).

``state_wait``: when the state a tick reads is older than two periods (the board went quiet after
its first packet), the tick first waits up to that long for the board's next packet (``select`` on
``hardware.fileno()``).
The simulated board and the control process share a CPU in the demo: when the virtual machine
pauses that CPU both stop, and whichever runs first afterwards must not be the controller finding a
state as old as the pause while the board's next packet is a few microseconds away. A board that
is really silent still trips the stale-state limit, ``state_wait`` later at most.

``phase_lead``: the loop watches, while it sleeps, when the board's packets arrive, and moves its
deadlines once (``hzd_core.timing.PhaseAligner``) so that each tick starts that long after the
packet it reads arrived: the STATE -> COMMAND round trip is then ``phase_lead`` plus the tick instead
of up to a whole period more, whatever the two clocks' phase was at start. 0: never align.

If a tick raises, the loop writes zero torque, reports the error to the controller (which latches
its damping mode), counts it, and goes on.

``native_tick``: a compiled tick (``hzd_core.native.tick.NativeTick``) that does the read, update, write
and sink in one C call; the loop around it (deadlines, waiting, statistics) is the same. ``hardware`` and
``controller`` are then the compiled driver and controller the tick drives (the loop uses them only when a
tick fails: zero torque, fault).

``realtime_priority`` (Linux, needs CAP_SYS_NICE) puts the loop thread in the SCHED_FIFO class at that
priority; if the system refuses, the loop runs at normal priority and says why in ``priority_note``.
"""

from __future__ import annotations

import select
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from hzd_core.hardware import HardwareInterface
from hzd_core.realtime import use_fifo
from hzd_core.timing import PeriodicDeadlines, PhaseAligner

TICK_PHASES = ("read", "update", "write", "sink")   # what a tick does, in order (timed in LoopStats)


@dataclass(frozen=True)
class LoopStats:
    """Counters since start; period/compute statistics over the last ``stats_window`` ticks (seconds)."""

    ticks: int
    overruns: int
    skipped: int
    errors: int
    last_error: str
    period_p50: float
    period_p99: float
    period_max: float
    compute_p50: float
    compute_p99: float
    compute_max: float
    running: bool
    phase_shifts: int = 0            # times the deadlines moved to follow the board's packets (phase_lead)
    median_lead: float = float("nan")  # s between a packet's arrival and the tick that read it (last window)
    state_waits: int = 0             # ticks that found a state older than two periods and waited for the next
    state_waits_answered: int = 0    # ... of which the board answered within state_wait
    late_p50: float = float("nan")   # s from a tick's deadline to its start (wake-up latency not hidden by busy_wait)
    late_p99: float = float("nan")
    # the tick's phases (s): hardware read, controller update, hardware write, the sample handed to the sink
    phase_p50: dict = field(default_factory=dict)
    phase_p99: dict = field(default_factory=dict)


class ControlLoop:
    """Runs ``controller.update`` against ``hardware`` every ``period`` seconds in a thread of its own.

    ``controller`` needs ``update(state, now) -> (torque, info)`` and ``fault(reason)``.
    """

    def __init__(
        self,
        hardware: HardwareInterface,
        controller,
        period: float = 0.001,
        *,
        busy_wait: float = 1e-4,
        state_wait: float = 0.0,
        phase_lead: float = 0.0,
        sample_buffer: int = 4000,
        stats_window: int = 10000,
        realtime_priority: int | None = None,
        sink=None,
        clock=time.monotonic,
        native_tick=None,
    ):
        if not period > 0:
            raise ValueError(f"period must be positive, got {period}")
        if not 0 <= state_wait < float("inf"):
            raise ValueError(f"state_wait must be >= 0 and finite, got {state_wait}")
        if not 0 <= phase_lead < period:
            raise ValueError(f"phase_lead must be >= 0 and shorter than the period {period}, got {phase_lead}")
        self.hardware = hardware
        self.controller = controller
        self.period = float(period)
        self.busy_wait = float(busy_wait)
        self.state_wait = float(state_wait)
        self._state_waits = 0          # ticks that waited for a late state
        self._state_waits_answered = 0  # ... and got it within state_wait
        self.native_tick = native_tick
        fileno = getattr(hardware, "fileno", None)
        fileno = fileno if callable(fileno) else None
        self._state_fileno = fileno if state_wait > 0 else None
        self._arrivals_fileno = fileno if phase_lead > 0 else None
        self._aligner = None if self._arrivals_fileno is None else PhaseAligner(
            self.period, target=phase_lead, tolerance=min(phase_lead, self.period - phase_lead) / 2)
        self.samples: deque = deque(maxlen=sample_buffer)
        self._sink = self.samples.append if sink is None else sink
        self._clock = clock
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._zero_torque = np.zeros(len(hardware.joint_names))
        self._periods = np.zeros(stats_window)
        self._computes = np.zeros(stats_window)
        self._lateness = np.zeros(stats_window)
        self._phases = np.zeros((len(TICK_PHASES), stats_window))     # row per phase, the ring like _computes
        self._phase_marks = [0.0] * (len(TICK_PHASES) + 1)
        self.ticks = 0
        self._deadlines: PeriodicDeadlines | None = None
        self.errors = 0
        self.last_error = ""
        self.realtime_priority = realtime_priority
        self.priority_note = "normal scheduling"

    # ------------------------------------------------------------------ lifecycle
    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        if self.running:
            raise RuntimeError("the control loop is already running")
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="hzd-control-loop", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        """Stop after the current tick; safe to call twice or before start()."""
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout)
            if thread.is_alive():
                raise RuntimeError("the control loop did not stop within its timeout")

    # ------------------------------------------------------------------ statistics
    @property
    def state_waits(self) -> int:
        return self.native_tick.state_waits if self.native_tick is not None else self._state_waits

    @property
    def state_waits_answered(self) -> int:
        return self.native_tick.state_waits_answered if self.native_tick is not None else self._state_waits_answered

    @property
    def overruns(self) -> int:
        return self._deadlines.overruns if self._deadlines is not None else 0

    @property
    def skipped(self) -> int:
        return self._deadlines.skipped if self._deadlines is not None else 0

    def stats(self) -> LoopStats:
        """Counters and window statistics. Called from another thread while the loop runs: one
        ``np.sort`` a window (~40 us for 10 000 ticks), where ``np.percentile`` held the GIL ~180 us
        a call, eight calls a /diagnostics snapshot, and the loop thread waking meanwhile started late)."""
        # the first tick has no period
        period_p50, period_p99, period_max = _p50_p99_max(self._window(self._periods, self.ticks - 1))
        compute_p50, compute_p99, compute_max = _p50_p99_max(self._window(self._computes, self.ticks))
        late_p50, late_p99, _ = _p50_p99_max(self._window(self._lateness, self.ticks))
        phases = {name: _p50_p99_max(self._window(row, self.ticks))
                  for name, row in zip(TICK_PHASES, self._phases, strict=True)}
        return LoopStats(
            ticks=self.ticks,
            overruns=self.overruns,
            skipped=self.skipped,
            errors=self.errors,
            last_error=self.last_error,
            period_p50=period_p50,
            period_p99=period_p99,
            period_max=period_max,
            compute_p50=compute_p50,
            compute_p99=compute_p99,
            compute_max=compute_max,
            running=self.running,
            phase_shifts=self._aligner.shifts if self._aligner is not None else 0,
            median_lead=self._aligner.median_lead if self._aligner is not None else float("nan"),
            state_waits=self.state_waits,
            state_waits_answered=self.state_waits_answered,
            late_p50=late_p50,
            late_p99=late_p99,
            phase_p50={name: values[0] for name, values in phases.items()},
            phase_p99={name: values[1] for name, values in phases.items()},
        )

    @staticmethod
    def _window(ring: np.ndarray, count: int) -> np.ndarray:
        """The filled part of a statistics ring, as a view (``_p50_p99_max`` sorts a copy of it)."""
        return ring[: max(0, min(count, ring.size))]

    # ------------------------------------------------------------------ the thread
    def _set_priority(self) -> None:
        if self.realtime_priority:
            self.priority_note = use_fifo(self.realtime_priority)       # this thread

    def _run(self) -> None:
        self._set_priority()
        clock = self._clock
        if self._deadlines is None:
            self._deadlines = PeriodicDeadlines(self.period, clock())          # skips, never bursts
        else:
            self._deadlines.restart(clock())                                   # started again: counters go on
        deadlines = self._deadlines
        due = deadlines.due
        previous_start = None
        while not self._stop.is_set():
            self._wait_until(due)
            if self._stop.is_set():
                break
            started = clock()
            self._tick()
            finished = clock()
            self._record(started, finished, previous_start, due)
            previous_start = started
            due = deadlines.tick_finished(finished)
            if self._aligner is not None:
                shift = self._aligner.shift()
                if shift:
                    due = deadlines.shift(shift)

    def _wait_until(self, due: float) -> None:
        if self._arrivals_fileno is not None:
            self._wait_watching_arrivals(due)
            return
        clock = self._clock
        remaining = due - clock() - self.busy_wait
        if remaining > 0:
            self._stop.wait(remaining)               # wakes at once on stop()
        while clock() < due:
            pass

    def _wait_watching_arrivals(self, due: float) -> None:
        """The same sleep-then-spin, telling the aligner how long before ``due`` the board's packet
        arrived: ``select`` wakes on it while sleeping, a poll sees it while spinning (None: not by
        ``due``). A packet already waiting arrived during the last tick: its lead is at most what is
        left now."""
        clock, fileno = self._clock, self._arrivals_fileno()
        readable, _, _ = select.select([fileno], [], [], max(due - clock() - self.busy_wait, 0.0))
        lead = due - clock() if readable else None
        remaining = due - clock() - self.busy_wait
        if remaining > 0:
            self._stop.wait(remaining)
        while clock() < due:
            if lead is None and select.select([fileno], [], [], 0.0)[0]:
                lead = due - clock()
        self._aligner.observe(lead)

    def _tick(self) -> None:
        if self.native_tick is not None:
            self._compiled_tick()
            return
        marks, mark = self._phase_marks, time.perf_counter
        marks[0] = mark()
        try:
            state = self.read_state()
            marks[1] = mark()
            torque, info = self.controller.update(state, self._clock())
            marks[2] = mark()
            self.hardware.write(torque)
            marks[3] = mark()
            self._sink(info)
            marks[4] = mark()
        except Exception as error:  # noqa: BLE001 -- a failed tick must not kill the loop; it damps instead
            self.errors += 1
            self.last_error = f"{type(error).__name__}: {error}"
            self.controller.fault(f"control tick raised {self.last_error}")
            try:
                self.hardware.write(self._zero_torque)
            except Exception as write_error:  # noqa: BLE001
                self.last_error += f"; zero-torque write raised {type(write_error).__name__}: {write_error}"

    def _compiled_tick(self) -> None:
        """The same tick in one C call; its phases come back measured in C (marks from 0)."""
        tick = self.native_tick
        try:
            result = tick()
        except Exception as error:  # noqa: BLE001 -- as _tick: a failed tick damps, the loop goes on
            self.errors += 1
            self.last_error = f"{type(error).__name__}: {error}"
            self.controller.fault(f"control tick raised {self.last_error}")
            return
        marks, phases = self._phase_marks, tick.phase_seconds
        marks[0] = 0.0
        for phase in range(len(TICK_PHASES)):
            marks[phase + 1] = marks[phase] + phases[phase]
        if result != 0:                          # the C tick has faulted the controller and written zero torque
            self.errors += 1
            self.last_error = tick.error_text

    def read_state(self):
        """The tick's read: the hardware's newest state, after waiting up to ``state_wait`` for the
        board's next packet when the newest is more than two periods old (see the module docstring)."""
        state = self.hardware.read()
        # before the first state there is nothing to be late (the hardware commands nothing anyway)
        if self._state_fileno is None or state is None or self._clock() - state.stamp <= 2 * self.period:
            return state
        self._state_waits += 1
        readable, _, _ = select.select([self._state_fileno()], [], [], self.state_wait)
        if not readable:
            return state
        self._state_waits_answered += 1
        return self.hardware.read()

    def _record(self, started: float, finished: float, previous_start: float | None, due: float) -> None:
        i = self.ticks % self._computes.size
        self._computes[i] = finished - started
        self._lateness[i] = started - due
        marks = self._phase_marks
        for phase in range(len(TICK_PHASES)):      # a tick that raised keeps the phases it did not reach at 0
            self._phases[phase, i] = max(marks[phase + 1] - marks[phase], 0.0)
        marks[1:] = [marks[0]] * len(TICK_PHASES)
        if previous_start is not None:
            self._periods[(self.ticks - 1) % self._periods.size] = started - previous_start
        self.ticks += 1


def _p50_p99_max(values: np.ndarray) -> tuple[float, float, float]:
    """``np.percentile(values, [50, 99])`` (its linear interpolation, the same numbers) and the
    maximum, from one sort of the window; NaN for an empty window."""
    n = values.size
    if n == 0:
        return float("nan"), float("nan"), float("nan")
    ordered = np.sort(values)
    return _interpolated(ordered, 0.50), _interpolated(ordered, 0.99), float(ordered[-1])


def _interpolated(ordered: np.ndarray, fraction: float) -> float:
    position = fraction * (ordered.size - 1)
    below = int(position)
    above = min(below + 1, ordered.size - 1)
    return float(ordered[below] + (position - below) * (ordered[above] - ordered[below]))
