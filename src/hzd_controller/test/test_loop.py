"""The control loop thread against the in-process SteadyHardware (no timing assertions: counts only)."""

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hzd_controller.loop import ControlLoop, _p50_p99_max
from hzd_controller.steady_hardware import SteadyHardware
from hzd_core.amber3m.synthetic import make_synthetic_amber_gait
from hzd_core.control import ControllerConfig, GaitTracker, HzdController, Mode


@pytest.fixture(scope="module")
def gait():
    return make_synthetic_amber_gait()


def make_controller(gait):
    tracker = GaitTracker.from_gait(gait)
    return HzdController(tracker, ControllerConfig.for_tracker(tracker))


def active_hardware(gait, cls=SteadyHardware):
    hardware = cls.from_gait(gait)
    hardware.configure()
    hardware.activate()
    return hardware


class SlowController:
    """A real controller whose update takes longer than a tick."""

    def __init__(self, controller, delay):
        self.controller, self.delay = controller, delay

    def update(self, state, now):
        time.sleep(self.delay)
        return self.controller.update(state, now)

    def fault(self, reason):
        self.controller.fault(reason)


class FlakyHardware(SteadyHardware):
    """Every 50th read fails as a socket would."""

    def read(self):
        state = super().read()
        if state.sequence % 50 == 0:
            raise OSError("board unreachable")
        return state


def run_for(loop, seconds):
    started = time.monotonic()
    loop.start()
    time.sleep(seconds)
    loop.stop()
    return time.monotonic() - started


def test_loop_ticks_at_its_period_and_never_bursts(gait):
    hardware = active_hardware(gait)
    controller = make_controller(gait)
    loop = ControlLoop(hardware, controller, period=0.001)
    elapsed = run_for(loop, 1.0)
    stats = loop.stats()
    # absolute deadlines: never more ticks than periods elapsed; a loaded 2-core machine may skip some
    assert stats.ticks + stats.skipped <= elapsed / 0.001 + 2
    assert stats.ticks > 300
    assert hardware.counters().sent == stats.ticks == hardware.counters().received
    assert stats.errors == 0 and not stats.running
    assert 0.0 < stats.period_p50 < stats.period_max and 0.0 < stats.compute_p50 <= stats.compute_max
    assert controller.data.mode is Mode.WALKING
    last = loop.samples[-1]
    assert last.mode is Mode.WALKING and np.all(np.isfinite(last.torque))
    np.testing.assert_array_equal(hardware.last_command, last.torque)


def test_slow_updates_are_counted_as_overruns_and_missed_ticks_skipped(gait):
    hardware = active_hardware(gait)
    loop = ControlLoop(hardware, SlowController(make_controller(gait), 0.0025), period=0.001)
    elapsed = run_for(loop, 0.3)
    stats = loop.stats()
    assert stats.ticks >= 10
    assert stats.overruns >= stats.ticks - 1
    assert stats.skipped >= 2 * stats.overruns          # each 2.5 ms tick misses at least two 1 ms slots
    assert stats.ticks <= elapsed / 0.0025 + 2          # skipped, not run back to back
    assert stats.compute_p50 >= 0.0025


def test_a_raising_tick_latches_damping_and_the_loop_goes_on(gait):
    hardware = active_hardware(gait, FlakyHardware)
    controller = make_controller(gait)
    loop = ControlLoop(hardware, controller, period=0.001)
    run_for(loop, 0.3)
    stats = loop.stats()
    assert stats.errors >= 1 and "board unreachable" in stats.last_error
    assert stats.ticks > stats.errors
    assert controller.data.mode is Mode.DAMPING and "OSError" in controller.data.reason
    assert loop.samples[-1].mode is Mode.DAMPING


def test_samples_are_bounded_and_drained_from_another_thread(gait):
    hardware = active_hardware(gait)
    loop = ControlLoop(hardware, make_controller(gait), period=0.001, sample_buffer=50)
    run_for(loop, 0.2)
    assert len(loop.samples) == 50
    stamps = [loop.samples.popleft().stamp for _ in range(50)]
    assert stamps == sorted(stamps) and len(loop.samples) == 0


def test_start_stop_are_clean(gait):
    loop = ControlLoop(active_hardware(gait), make_controller(gait))
    loop.stop()                     # before start: nothing to do
    loop.start()
    with pytest.raises(RuntimeError, match="already running"):
        loop.start()
    started = time.monotonic()
    loop.stop()
    assert time.monotonic() - started < 1.0 and not loop.running
    loop.stop()                     # twice: fine
    loop.start()                    # and it can run again
    loop.stop()
    assert loop.stats().ticks >= 1


def test_hardware_ignores_commands_unless_active(gait):
    hardware = SteadyHardware.from_gait(gait)
    hardware.configure()
    hardware.write(np.ones(4))
    np.testing.assert_array_equal(hardware.last_command, np.zeros(4))
    hardware.activate()
    hardware.write(np.ones(4))
    np.testing.assert_array_equal(hardware.last_command, np.ones(4))
    with pytest.raises(ValueError, match="shape"):
        hardware.write(np.ones(3))


def test_realtime_priority_is_applied_or_its_refusal_reported(gait):
    loop = ControlLoop(active_hardware(gait), make_controller(gait), realtime_priority=1)
    run_for(loop, 0.05)
    assert loop.priority_note == "SCHED_FIFO priority 1" or loop.priority_note.startswith(
        "normal scheduling (SCHED_FIFO refused")
    assert loop.stats().ticks >= 1


@pytest.mark.parametrize("options", [{"state_wait": -1e-4}, {"state_wait": float("inf")},
                                     {"phase_lead": 0.001}, {"phase_lead": -1e-5}])
def test_bad_wait_and_lead_settings_are_refused_with_their_name(gait, options):
    with pytest.raises(ValueError, match=next(iter(options))):
        ControlLoop(SteadyHardware.from_gait(gait), make_controller(gait), period=0.001, **options)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(0.0, 0.01, allow_nan=False), min_size=1, max_size=3000))
def test_window_statistics_are_numpys_percentiles(values):
    """One sort per window gives np.percentile's p50 and p99 (linear interpolation) and the maximum."""
    values = np.array(values)
    expected = (*np.percentile(values, [50, 99]), values.max())
    assert np.allclose(_p50_p99_max(values), expected, rtol=1e-12, atol=1e-18)


def test_empty_window_statistics_are_nan():
    assert all(np.isnan(_p50_p99_max(np.zeros(0))))


def test_the_loop_reports_how_late_its_ticks_start():
    loop = ControlLoop(SteadyHardware(["a"], ["j"], [0.0]), _Zero(), period=0.001)
    loop.start()
    time.sleep(0.3)
    loop.stop()
    stats = loop.stats()
    assert stats.ticks > 100
    assert 0.0 <= stats.late_p50 <= stats.late_p99 < 0.05


class _Zero:
    def update(self, state, now):
        return np.zeros(1), None

    def fault(self, reason):
        pass


def test_the_request_thread_runs_below_the_loop_and_the_board_but_above_normal_processes():
    from hzd_controller.loop_process import service_priority
    from hzd_core.sim.served import board_priority

    for loop_priority in (3, 50, 99):
        assert 0 < service_priority(loop_priority) < board_priority(loop_priority) < loop_priority
    assert service_priority(0) == 0


def test_the_control_process_main_thread_is_fifo_when_the_loop_is(tmp_path):
    """With realtime_priority the thread that answers requests (and holds the GIL meanwhile) is
    SCHED_FIFO too, and the process's memory is locked, or the snapshot says why not."""
    from hzd_controller.loop_process import ControlProcess, LoopSpec, service_priority

    gait = make_synthetic_amber_gait()
    tracker = GaitTracker.from_gait(gait)
    options = {"board_host": "127.0.0.1", "board_port": 1, "local_port": 0}   # the steady robot opens nothing
    control = ControlProcess(LoopSpec(gait=gait, config=ControllerConfig.for_tracker(tracker), hardware="steady",
                                      hardware_options=options, realtime_priority=20))
    control.start()
    try:
        scheduling = control.snapshot()["scheduling"]
    finally:
        control.stop()
    requests, memory = scheduling.split("requests: ")[1].split("; memory ")
    assert requests == f"SCHED_FIFO priority {service_priority(20)}" or "refused" in requests, scheduling
    assert memory == "locked" or memory.startswith("not locked ("), scheduling


def test_the_loop_times_each_phase_of_its_tick():
    class SlowWrite(SteadyHardware):
        def write(self, torque):
            time.sleep(0.0002)
            super().write(torque)

    loop = ControlLoop(SlowWrite(["a"], ["j"], [0.0]), _Zero(), period=0.002)
    loop.start()
    time.sleep(0.3)
    loop.stop()
    stats = loop.stats()
    assert set(stats.phase_p50) == {"read", "update", "write", "sink"}
    assert stats.phase_p50["write"] >= 0.0002 > stats.phase_p50["read"]
    assert sum(stats.phase_p50.values()) <= stats.compute_p99
