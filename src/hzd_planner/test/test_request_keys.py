"""One cache key for service requests and preloaded gait files."""

from __future__ import annotations

from pathlib import Path

import pytest
from walker_robot import NAME, robot_file_data, write_robot

from hzd_core import robots
from hzd_core.amber3m.synthetic import make_synthetic_amber_gait
from hzd_core.gait import Gait
from hzd_core.models import model_digest
from hzd_core.planning import default_num_nodes
from hzd_interfaces.srv import PlanGait
from hzd_planner.plan_requests import cache_key_of, checked_request, gait_request_fields, request_fields

DOCS = Path(__file__).resolve().parents[3] / "docs" / "results"


def key_of(**fields) -> str:
    request = PlanGait.Request(robot="amber3m", w1=1.0, w2=1.0, time_limit=60.0)
    for name, value in fields.items():
        setattr(request, name, value)
    return cache_key_of(request_fields(request))


def test_the_time_limit_and_the_default_node_count_do_not_change_the_key():
    assert key_of() == key_of(time_limit=600.0) == key_of(num_nodes=21)
    assert key_of(num_nodes=41) != key_of()
    assert key_of(w2=0.3) != key_of()


def test_a_preloaded_gait_answers_the_request_it_was_planned_for():
    amber = Gait.load(DOCS / "gaits" / "amber3m_w1_1_w2_1.yaml")
    assert cache_key_of(gait_request_fields(amber)) == key_of()


def test_a_wearers_gait_answers_the_request_with_its_wearer():
    exo = Gait.load(DOCS / "atalante" / "gaits" / "atalante_subject1_w1_1_w2_0.001.yaml")
    subject = exo.targets["subject"]           # a random wearer: segment lengths of its own
    request = PlanGait.Request(robot="atalante", w1=1.0, w2=0.001, time_limit=60.0,
                               subject_height=subject["height"], subject_mass=subject["mass"],
                               subject_thigh_length=subject["thigh_length"],
                               subject_shank_length=subject["shank_length"])
    assert cache_key_of(gait_request_fields(exo)) == cache_key_of(request_fields(request))
    request.subject_mass = subject["mass"] + 5.0
    assert cache_key_of(gait_request_fields(exo)) != cache_key_of(request_fields(request))


def test_segment_lengths_left_to_the_planner_match_the_lengths_it_filled_in():
    """A request with height and mass only, and the gait file the planner wrote for it (lengths filled in
    from Winter's proportions): one key."""
    from hzd_core.human import HumanSubject

    wearer = HumanSubject(1.75, 70.0)
    filled = {"robot": "atalante", "w1": 1.0, "w2": 0.001, "speed": None, "step_length": None,
              "step_duration": None, "num_nodes": 11,
              "subject": {"height": 1.75, "mass": 70.0, "thigh_length": wearer.thigh_length,
                          "shank_length": wearer.shank_length}}
    request = PlanGait.Request(robot="atalante", w1=1.0, w2=0.001, time_limit=60.0, subject_height=1.75,
                               subject_mass=70.0)
    assert cache_key_of(filled) == cache_key_of(request_fields(request))


@pytest.fixture
def walker_key(tmp_path, monkeypatch):
    """The cache key of a request for a robot file's robot (the file written with ``data``), as the planner
    computes it (the file loaded and its robot registered, then unregistered)."""
    monkeypatch.setenv("HZD_CACHE_DIR", str(tmp_path / "cache"))

    def key(data=None, **fields):
        robot_file = write_robot(tmp_path / "robot", data)
        request = PlanGait.Request(**{"robot_file": str(robot_file), "w1": 1.0, "w2": 1.0, "time_limit": 60.0,
                                      **fields})
        try:
            checked, refusal = checked_request(request)
            assert not refusal and checked["robot"] == NAME, refusal
            return cache_key_of(checked)
        finally:
            robots.unregister(NAME)

    return key


def test_a_robot_files_key_changes_when_the_file_does(walker_key):
    unchanged = walker_key()
    assert walker_key(time_limit=600.0) == unchanged and walker_key(robot=NAME) == unchanged
    stiffer = robot_file_data()
    stiffer["controller"]["kp"] = 250.0          # not the gait's dynamics, but a gait records the file's hash
    assert walker_key(stiffer) != unchanged
    assert walker_key(w2=0.5) != unchanged


def test_a_preloaded_gait_answers_only_requests_for_the_model_it_was_planned_on(tmp_path, monkeypatch):
    """A gait file of a robot file's robot, preloaded, is keyed by the model it was planned on (its model_sha256),
    not by the model the robot file derives now: a gait planned before the file was edited is not served for it."""
    monkeypatch.setenv("HZD_CACHE_DIR", str(tmp_path / "cache"))
    request = PlanGait.Request(robot_file=str(write_robot(tmp_path / "robot")), w1=1.0, w2=1.0, time_limit=60.0)
    try:
        fields, refusal = checked_request(request)
        assert not refusal, refusal
        gait = make_synthetic_amber_gait()
        gait.robot, gait.weights = NAME, {"w1": 1.0, "w2": 1.0}
        gait.targets = {"num_nodes": default_num_nodes(NAME)}
        gait.model_sha256 = model_digest(robots.robot(NAME).model_file)
        assert cache_key_of(gait_request_fields(gait)) == cache_key_of(fields)
        gait.model_sha256 = "0" * 64                 # planned on the robot file before it was edited
        assert cache_key_of(gait_request_fields(gait)) != cache_key_of(fields)
    finally:
        robots.unregister(NAME)
