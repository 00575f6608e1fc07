"""What generic modules take from a robot's descriptor (hzd_core.robots) instead of a table of robot names:
the speed library's recipe, the gait library's rebuild command and older formats, the gap study's robots and
its per-wearer report, the synthetic run, the demo's settings. A robot registered with those fields is offered
by each module, unedited; one without them is refused in one line, as an unknown robot was."""

from __future__ import annotations

import dataclasses
import io
import json
from pathlib import Path

import numpy as np
import pytest
from hzd_bringup.demo import demo_robots, launch_stack, parse_args

from hzd_core import robots
from hzd_core.evaluation.gap import GapConfig
from hzd_core.evaluation.gap_study import gap_study_robots, run_gap_study
from hzd_core.gait import Gait
from hzd_core.trajopt import speed_library
from hzd_core.trajopt.gait_library import FORMAT, GaitLibrary, LibraryError, legacy_formats, rebuild_command
from hzd_logging import synthetic

REPO = Path(__file__).resolve().parents[1]
AMBER_GAIT = REPO / "docs" / "results" / "gaits" / "amber3m_w1_1_w2_1.yaml"
BARE = dict(speed_library=None, gap_study=None, library_build=None, library_formats=(), synthetic_run=None,
            demo=None, wearers=False)


@pytest.fixture
def twin():
    """AMBER-3M's descriptor under another name: every setting AMBER-3M's, and an older library format."""
    descriptor = robots.register(dataclasses.replace(robots.robot("amber3m"), name="twinbot", label="Twin bot",
                                                     library_formats=["hzd-twinbot-gait-library 1"]))
    yield descriptor
    robots.unregister("twinbot")


@pytest.fixture
def bare():
    """AMBER-3M's descriptor without any of those settings (as a robot file's planar biped is registered)."""
    yield robots.register(dataclasses.replace(robots.robot("amber3m"), name="barebot", label="Bare bot", **BARE))
    robots.unregister("barebot")


def library_bytes(format_: str, robot: str | None = None) -> bytes:
    header = {"format": format_, "signatures": {}, "entries": [], **({"robot": robot} if robot else {})}
    buffer = io.BytesIO()
    np.savez_compressed(buffer, header=np.frombuffer(json.dumps(header).encode(), dtype=np.uint8))
    return buffer.getvalue()


def test_the_packaged_robots_answer_as_the_tables_did():
    assert speed_library.speed_robots() == ("amber3m", "atalante", "rabbit")
    assert [type(speed_library.robot_speeds(name)).__name__ for name in ("amber3m", "rabbit", "atalante")] == [
        "PlanarSpeeds", "PlanarSpeeds", "ExoskeletonSpeeds"]
    assert speed_library.robot_speeds("atalante").robot == "atalante"
    assert legacy_formats() == {"hzd-atalante-gait-library 1": "atalante"}
    assert rebuild_command("amber3m") == "python -m hzd_core.planar.library build"
    assert rebuild_command("atalante") == "python -m hzd_core.atalante.library build"
    assert rebuild_command("rabbit") == rebuild_command("nobot") == "its robot's library build command"
    assert gap_study_robots() == ("amber3m", "atalante")
    assert [name for name in robots.robot_names() if robots.robot(name).wearers] == ["atalante"]
    assert synthetic.ROBOTS == synthetic.synthetic_robots() == ("amber3m", "atalante")
    assert demo_robots() == ("amber3m", "atalante")


def test_a_library_in_an_older_format_reads_as_the_robot_whose_descriptor_names_it(twin):
    assert GaitLibrary.from_bytes(library_bytes("hzd-twinbot-gait-library 1")).robot == "twinbot"
    assert GaitLibrary.from_bytes(library_bytes("hzd-atalante-gait-library 1")).robot == "atalante"
    assert GaitLibrary.from_bytes(library_bytes(FORMAT, robot="twinbot")).robot == "twinbot"
    robots.unregister("twinbot")
    with pytest.raises(LibraryError, match=f"not a '{FORMAT}' file"):
        GaitLibrary.from_bytes(library_bytes("hzd-twinbot-gait-library 1"))


def test_a_registered_robot_is_offered_what_its_descriptor_names(twin, tmp_path):
    assert "twinbot" in speed_library.speed_robots() and speed_library.robot_speeds("twinbot").robot == "twinbot"
    assert speed_library.speed_bounds("twinbot") == speed_library.speed_bounds("amber3m")
    assert rebuild_command("twinbot") == rebuild_command("amber3m")
    assert "twinbot" in gap_study_robots()
    run = synthetic.make_run(duration=1.0, robot="twinbot")
    assert run.robot == "twinbot" and run.coordinates == synthetic.COORDINATES
    assert (run.thigh, run.shin) == (0.4064, 0.4667)
    args = parse_args(["--robot", "twinbot"])
    assert (args.w1, args.w2) == (1.0, 1.0) and args.profile.speeds == (0.35, 0.6, 0.45)
    assert launch_stack(args, tmp_path, 25000, 25001)["sim"].arguments == launch_stack(
        parse_args([]), tmp_path, 25000, 25001)["sim"].arguments


def test_a_robot_without_those_settings_is_refused_in_one_line(bare, tmp_path, capsys):
    with pytest.raises(LibraryError, match="no speed library for 'barebot': only amber3m, atalante, rabbit"):
        speed_library.robot_speeds("barebot")
    assert rebuild_command("barebot") == "its robot's library build command"
    with pytest.raises(ValueError, match=r"unknown synthetic robot 'barebot'; choose one of \('amber3m', 'atalante'"):
        synthetic.make_run(robot="barebot")
    with pytest.raises(SystemExit):
        parse_args(["--robot", "barebot"])
    assert "invalid choice: 'barebot'" in capsys.readouterr().err
    gait_file = tmp_path / "barebot.yaml"
    dataclasses.replace(Gait.load(AMBER_GAIT), robot="barebot").save(gait_file)
    with pytest.raises(ValueError, match=r"runs AMBER-3M or Atalante gaits, one robot per study; got \['barebot'\]"):
        run_gap_study(tmp_path / "gap", GapConfig(gaits=(str(gait_file),)), log=lambda _: None)
    assert not (tmp_path / "gap").exists()


def test_the_demo_takes_a_terrain_and_a_wearer_where_the_descriptor_says(tmp_path, capsys):
    amber = launch_stack(parse_args(["--terrain", "slope:1"]), tmp_path, 25000, 25001)
    exo = launch_stack(parse_args(["--robot", "atalante", "--subject", "1.75,70"]), tmp_path, 25000, 25001)
    command = amber["sim"].argv()
    assert command[command.index("--terrain") + 1] == "slope:1" and "--terrain" not in exo["sim"].argv()
    assert exo["sim"].argv()[-2:] == ["--subject", "1.75,70"]
    assert parse_args(["--robot", "atalante"]).profile is None
    for argv, message in ((["--robot", "atalante", "--terrain", "slope:1"], "walks on flat ground only"),
                          (["--subject", "1.75,70"], "--subject is for --robot atalante")):
        with pytest.raises(SystemExit):
            parse_args(argv)
        assert message in capsys.readouterr().err
