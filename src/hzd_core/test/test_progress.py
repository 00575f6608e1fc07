"""The progress reporter (``hzd_core.progress``) on an injected clock, and the runners that advance it."""

import io

import pytest

from hzd_core.evaluation.parallel import run_cells, run_jobs
from hzd_core.progress import Progress, format_duration


class Clock:
    """A clock the test moves by hand: no line depends on how fast this machine is."""

    def __init__(self):
        self.now = 1000.0

    def __call__(self):
        return self.now


def reporter(interval=1.0):
    clock, stream = Clock(), io.StringIO()
    return Progress("hzd-evaluate study", stream=stream, clock=clock, interval=interval), clock, stream


def lines(stream) -> list[str]:
    return stream.getvalue().splitlines()


def test_the_estimate_is_the_mean_time_per_unit_times_the_units_left():
    progress, clock, _ = reporter()
    progress.start("runs", 10)
    assert progress.remaining() is None                       # nothing finished: no rate to go by
    clock.now += 30.0
    progress.advance(3)
    assert progress.elapsed() == pytest.approx(30.0)
    assert progress.remaining() == pytest.approx(70.0)        # 10 s a run, 7 runs left
    clock.now += 10.0
    progress.advance()
    assert progress.remaining() == pytest.approx(60.0)        # 40 s for 4: still 10 s a run, 6 left
    clock.now += 2.0
    progress.advance(6)
    assert progress.remaining() == 0.0


def test_lines_say_done_total_elapsed_and_the_time_left():
    progress, clock, stream = reporter()
    progress.start("runs", 48)
    clock.now += 65.0
    progress.advance(12)
    clock.now += 195.0
    progress.advance(36)
    assert lines(stream) == [
        "hzd-evaluate study: runs 0/48 (0%), 0s elapsed, estimating the time left",
        "hzd-evaluate study: runs 12/48 (25%), 1m05s elapsed, about 3m15s left",
        "hzd-evaluate study: runs 48/48 (100%), 4m20s elapsed, done",
    ]


def test_lines_are_throttled_but_the_first_and_the_last_always_appear():
    progress, clock, stream = reporter(interval=1.0)
    progress.start("runs", 96)
    for _ in range(96):
        clock.now += 0.125                                     # eight runs a second
        progress.advance()
    written = lines(stream)
    assert len(written) == 1 + 11 + 1, "one line a second in between, not one per run"
    assert written[0] == "hzd-evaluate study: runs 0/96 (0%), 0s elapsed, estimating the time left"
    assert written[1] == "hzd-evaluate study: runs 8/96 (8%), 1s elapsed, about 11s left"
    assert written[-1] == "hzd-evaluate study: runs 96/96 (100%), 12s elapsed, done"


def test_a_new_phase_restarts_the_count_and_the_clock():
    progress, clock, stream = reporter(interval=0.0)
    progress.start("gaits planned or loaded", 2)
    clock.now += 100.0
    progress.advance(2)
    progress.start("runs", 4)
    clock.now += 5.0
    progress.advance()
    assert progress.remaining() == pytest.approx(15.0)       # the planning time does not count for the runs
    assert lines(stream)[-1] == "hzd-evaluate study: runs 1/4 (25%), 5s elapsed, about 15s left"


def test_an_empty_phase_is_done_at_once_and_bad_arguments_are_refused():
    progress, _, stream = reporter()
    progress.start("runs", 0)
    assert lines(stream) == ["hzd-evaluate study: runs 0/0 (100%), 0s elapsed, done"]
    with pytest.raises(ValueError, match="total must be >= 0"):
        progress.start("runs", -1)
    with pytest.raises(ValueError, match="interval must be >= 0"):
        Progress(interval=-1.0)


def test_a_quiet_reporter_counts_and_writes_nothing(capsys):
    progress = Progress.quiet()
    progress.start("runs", 2)
    progress.advance(2)
    assert progress.done == 2
    assert capsys.readouterr() == ("", "")


def test_the_default_stream_is_stderr(capsys):
    Progress("hzd-evaluate gap").start("runs", 3)
    out, err = capsys.readouterr()
    assert out == "" and err.startswith("hzd-evaluate gap: runs 0/3 (0%)")


@pytest.mark.parametrize(("seconds", "text"), [(0, "0s"), (59.4, "59s"), (60, "1m00s"), (3599, "59m59s"),
                                               (3600, "1h00m"), (7625, "2h07m"), (-3, "0s")])
def test_durations_are_written_as_a_person_reads_them(seconds, text):
    assert format_duration(seconds) == text


def _square(x):
    if x < 0:
        raise ValueError("negative")
    return x * x


@pytest.mark.parametrize("workers", [1, 2])
def test_the_runners_advance_once_per_finished_job_or_cell(workers):
    progress, _, _ = reporter()
    progress.start("runs", 4)
    assert run_jobs([(_square, {"x": x}) for x in range(4)], workers=workers, progress=progress) == [0, 1, 4, 9]
    assert progress.done == 4
    progress.start("runs", 3)
    results, failures = {}, {}
    run_cells(_square, [(x, {"x": x}) for x in (2, -1, 3)], results.__setitem__, workers=workers,
              failed=failures.__setitem__, progress=progress)
    assert results == {2: 4, 3: 9} and list(failures) == [-1]
    assert progress.done == 3, "a failed cell is finished too"
