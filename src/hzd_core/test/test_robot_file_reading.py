"""Whatever a robot file's path names, or its ``urdf`` key, reading it ends at once in one line naming the file:
a FIFO or /dev/zero is not read (it would hold the reader), a symlink loop, YAML nested past the recursion limit
and files far too large are refused. So every program that loads one (hzd-plan, planner_node, controller_node,
sim_board, sim_exo, hzd-evaluate) refuses it as any bad robot file, with exit status 2."""

import os
import threading

import pytest
from walker_robot import robot_file_data, write_robot

from hzd_core.models.robot_file_common import MAX_FILE_BYTES, RobotFileError
from hzd_core.models.robot_files import load_robot_file

READ_BOUND = 60.0        # s: bounds a reader that blocks (the refusals take milliseconds)


@pytest.fixture(autouse=True)
def cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("HZD_CACHE_DIR", str(tmp_path / "cache"))


def refusal(path) -> str:
    """The one-line refusal of loading ``path``, from a thread, so that a reader that blocks fails the test."""
    outcome = {}

    def load():
        try:
            load_robot_file(path)
            outcome["error"] = "loaded"
        except RobotFileError as error:
            outcome["error"] = str(error)

    reader = threading.Thread(target=load, daemon=True)
    reader.start()
    reader.join(READ_BOUND)
    assert not reader.is_alive(), f"loading {path} blocked"
    assert "\n" not in outcome["error"] and outcome["error"] != "loaded", outcome["error"]
    return outcome["error"]


def test_a_fifo_is_not_read(tmp_path):
    fifo = tmp_path / "robot.yaml"
    os.mkfifo(fifo)
    assert "not a regular file" in refusal(fifo)


def test_dev_zero_behind_a_symlink_is_not_read(tmp_path):
    link = tmp_path / "robot.yaml"
    link.symlink_to("/dev/zero")
    assert "not a regular file" in refusal(link)


def test_a_symlink_loop_is_refused(tmp_path):
    (tmp_path / "a.yaml").symlink_to(tmp_path / "b.yaml")
    (tmp_path / "b.yaml").symlink_to(tmp_path / "a.yaml")
    assert str(tmp_path / "a.yaml") in refusal(tmp_path / "a.yaml")


def test_yaml_nested_past_the_recursion_limit_is_refused(tmp_path):
    deep = tmp_path / "robot.yaml"
    deep.write_text("a: " + "[" * 100_000 + "]" * 100_000 + "\n")
    assert "nested too deep" in refusal(deep)


def test_a_file_far_too_large_is_refused_without_reading_it_all(tmp_path):
    large = tmp_path / "robot.yaml"
    large.write_text("name: big\n# " + "x" * MAX_FILE_BYTES + "\n")
    assert f"more than {MAX_FILE_BYTES} bytes" in refusal(large)


@pytest.mark.parametrize("kind", ["fifo", "dev_zero", "loop"])
def test_a_urdf_key_naming_what_is_not_a_urdf_file_is_refused(tmp_path, kind):
    robot_file = write_robot(tmp_path / "robot")
    urdf = robot_file.parent / "walker.urdf"
    urdf.unlink()
    if kind == "fifo":
        os.mkfifo(urdf)
    elif kind == "dev_zero":
        urdf.symlink_to("/dev/zero")
    else:
        urdf.symlink_to(robot_file.parent / "other.urdf")
        (robot_file.parent / "other.urdf").symlink_to(urdf)
    message = refusal(robot_file)
    assert message.startswith(f"{robot_file}: urdf: "), message
    assert robot_file_data()["urdf"] in message, message
