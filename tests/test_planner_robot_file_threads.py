"""planner_node validates requests on several executor threads at once, and a request that names a robot file
registers its robot there (hzd_core.robots.register): two threads registering two different robots under one name
must never both succeed, or the first request is planned on the second's model under the first's cache key."""

from __future__ import annotations

import sys
import threading

import pytest

from hzd_core import robots
from hzd_core.models.packaged import planar_biped

ROUNDS = 3000              # the unlocked registry let both through in about 1 round of 250 (switch interval 1 us)
NAME = "racewalker"


@pytest.fixture
def fast_switching():
    """Threads switched every microsecond, so that a check-then-set race shows within a few thousand rounds."""
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    yield
    sys.setswitchinterval(interval)


def registered_of_two_at_once(first: robots.Robot, second: robots.Robot) -> list[robots.Robot]:
    """Which of ``first`` and ``second``, registered from two threads released together, were accepted."""
    barrier, accepted = threading.Barrier(2), []

    def register(descriptor):
        barrier.wait()
        try:
            accepted.append(robots.register(descriptor))
        except ValueError:
            pass

    threads = [threading.Thread(target=register, args=(descriptor,)) for descriptor in (first, second)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    return accepted


def test_two_different_robots_registered_at_once_under_one_name_one_is_refused(fast_switching, tmp_path):
    first = planar_biped(NAME, "first", tmp_path / "first.yaml")
    second = planar_biped(NAME, "second", tmp_path / "second.yaml")
    robots.robot_names()                        # the installed robots read before the race, as in a running node
    outcomes = []
    try:
        for _ in range(ROUNDS):
            accepted = registered_of_two_at_once(first, second)
            outcomes.append(len(accepted))
            assert robots.robot(NAME) == accepted[0]           # the one accepted is the one the registry holds
            robots.unregister(NAME)
    finally:
        robots.unregister(NAME)
    assert set(outcomes) == {1}, f"both accepted in {outcomes.count(2)} of {ROUNDS} rounds"


def test_the_same_robot_registered_at_once_from_two_threads_is_accepted_by_both(fast_switching, tmp_path):
    """Two requests naming one robot file at once: both load it, both get its robot."""
    robot = planar_biped(NAME, "walker", tmp_path / "walker.yaml")
    try:
        for _ in range(200):
            assert registered_of_two_at_once(robot, robot) == [robot, robot]
            robots.unregister(NAME)
    finally:
        robots.unregister(NAME)
