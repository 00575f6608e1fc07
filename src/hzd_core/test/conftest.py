"""Fixtures the hzd_core tests share: the planner's AMBER problem with a clock that a test steps by hand."""

import pytest

from hzd_core.planar.gait import gait_problem
from hzd_core.planar.metrics import DEFAULT_NUM_NODES
from hzd_core.planar.model import planar_model


class SteppingClock:
    """A clock that advances ``step`` seconds each time it is read: a solve's time limit falls at the same
    iteration on every machine, however fast it runs IPOPT."""

    def __init__(self, step: float):
        self.step, self.now, self.reads = step, 0.0, 0

    def __call__(self) -> float:
        self.reads += 1
        self.now += self.step
        return self.now


@pytest.fixture
def planner_clock(monkeypatch):
    """The clock of the AMBER problem that ``plan_gait`` solves, stepping 100 s a reading (the real clock again
    after the test): a time limit that a real solve keeps with ease is spent at IPOPT's first iteration."""
    clock = SteppingClock(100.0)
    problem = gait_problem(planar_model("amber3m"), num_intervals=(DEFAULT_NUM_NODES - 1) // 2)
    monkeypatch.setattr(problem._reporter, "clock", clock)
    return clock
