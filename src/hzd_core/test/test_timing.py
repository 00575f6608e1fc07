"""Periodic deadlines (one meaning of overrun) and the phase aligner that keeps a tick just after its
board's packet."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hzd_core.timing import PeriodicDeadlines, PhaseAligner

PERIOD = 0.001


def test_a_late_tick_is_an_overrun_and_the_missed_ticks_are_skipped_not_run():
    deadlines = PeriodicDeadlines(PERIOD, 0.0)
    assert deadlines.tick_finished(0.0004) == pytest.approx(0.001)
    due = deadlines.tick_finished(0.0035)                  # the tick due at 0.001 finished at 0.0035
    assert (deadlines.overruns, deadlines.skipped) == (1, 2)
    assert due == pytest.approx(0.004)                     # the next deadline lies ahead: no burst


def test_a_simulator_catches_up_on_a_few_late_ticks():
    deadlines = PeriodicDeadlines(PERIOD, 0.0, catch_up_ticks=20)
    assert deadlines.tick_finished(0.0035) == pytest.approx(0.001)   # run the late ticks back to back
    assert (deadlines.overruns, deadlines.skipped) == (1, 0)


def test_shift_moves_every_later_deadline():
    deadlines = PeriodicDeadlines(PERIOD, 0.0)
    deadlines.tick_finished(0.0002)
    assert deadlines.shift(0.0003) == pytest.approx(0.0013)
    assert deadlines.tick_finished(0.0014) == pytest.approx(0.0023)


@settings(max_examples=300, deadline=None)
@given(arrival_lead=st.floats(0.0, PERIOD, exclude_max=True), target=st.floats(5e-5, 5e-4),
       noise=st.lists(st.floats(-1e-5, 1e-5), min_size=50, max_size=50))
def test_one_shift_puts_the_packets_at_the_target_lead_whatever_the_start_phase(arrival_lead, target, noise):
    aligner = PhaseAligner(PERIOD, target=target, tolerance=target / 2, window=50)
    for jitter in noise:
        aligner.observe(arrival_lead + jitter)
    shift = aligner.shift()
    assert abs(shift) <= PERIOD / 2                        # the shortest way round the period
    lead_after = (arrival_lead + shift) % PERIOD           # the deadlines moved later by shift
    assert min(abs(lead_after - target), PERIOD - abs(lead_after - target)) <= target / 2 + 1e-5
    for jitter in noise:                                   # aligned: it stays put
        aligner.observe((lead_after + jitter) % PERIOD)
    if abs(lead_after - target) <= target / 2 - 1e-5:
        assert aligner.shift() == 0.0


def test_no_shift_before_a_full_window_or_when_the_board_is_mostly_silent():
    aligner = PhaseAligner(PERIOD, target=1.5e-4, tolerance=7.5e-5, window=10)
    for _ in range(9):
        aligner.observe(8e-4)
    assert aligner.shift() == 0.0                          # nine of ten ticks seen
    aligner.observe(None)
    assert aligner.shift() != 0.0                          # ten ticks, nine leads: 8e-4 is far off
    for _ in range(10):
        aligner.observe(None)                              # nothing arrived by any deadline
    assert aligner.shift() == 0.0 and aligner.shifts == 1


@pytest.mark.parametrize("target, tolerance", [(0.0, 1e-4), (1e-4, 0.0), (PERIOD, 1e-4), (1e-4, PERIOD)])
def test_targets_outside_the_period_are_refused(target, tolerance):
    with pytest.raises(ValueError, match="target and tolerance"):
        PhaseAligner(PERIOD, target=target, tolerance=tolerance)


def test_collector_pauses_count_each_generation_and_keep_the_longest():
    import gc

    from hzd_core.timing import CollectorPauses

    pauses = CollectorPauses().install()
    try:
        gc.collect(0)
        gc.collect(2)
    finally:
        pauses.uninstall()
    counted = list(pauses.collections)
    gc.collect(1)                                   # after uninstall: not counted
    assert pauses.collections == counted
    assert pauses.collections[0] >= 1 and pauses.collections[2] >= 1
    assert pauses.longest[2] > 0.0
    report = pauses.as_dict()
    assert report["gc_collections"] == pauses.collections and len(report["gc_longest_ms"]) == 3
