"""The robot registry (hzd_core.robots): every packaged robot resolves to working code, an unknown name is
refused with the known ones, and a robot registered from outside hzd_core -- by a registration call or by
an installed package's entry point -- is walked by the generic code, unedited, exactly as its twin."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from support import committed_file

from hzd_core import robots
from hzd_core.evaluation.network import protocol_pair
from hzd_core.gait import Gait
from hzd_core.hardware import hardware_names
from hzd_core.models import MODEL_FILES, is_planar_biped, model_file_for
from hzd_core.planning import PLANNERS, SUPPORTED_ROBOTS, PlanRequest, robot_planner
from hzd_core.robots import FAMILIES, Robot, robot

REPO = Path(__file__).resolve().parents[3]
PACKAGED = ("amber3m", "atalante", "rabbit")
AMBER_GAIT = REPO / "docs" / "results" / "gaits" / "amber3m_w1_1_w2_1.yaml"
TWIN_STEPS = 3


@pytest.mark.parametrize("name", PACKAGED)
def test_every_packaged_robot_resolves_to_its_code(name):
    descriptor = robot(name)
    assert descriptor.name == name and descriptor.family in FAMILIES and descriptor.model_file.is_file()
    assert {descriptor, robot(name)} == {descriptor}         # hashable: a set of the robots of some gaits
    planner = descriptor.planner_module()
    hooks = ("plan", "request_problems", "warm_up", "default_num_nodes")
    assert all(callable(getattr(planner, hook)) for hook in hooks)
    assert planner.default_num_nodes(name) % 2 == 1
    model = descriptor.build_model()
    assert list(model.coordinates)[-len(model.actuated):] == list(model.actuated)
    assert isinstance(descriptor.simulation_class(), type)
    assert "mujoco" in descriptor.engines and all(isinstance(descriptor.engine(e), type) for e in descriptor.engines)
    assert descriptor.hardware in hardware_names()
    assert callable(protocol_pair(descriptor.protocol))
    # the older registries are views of this one
    assert MODEL_FILES[name] == model_file_for(name) == descriptor.model_file
    assert PLANNERS[name] == descriptor.planner and name in SUPPORTED_ROBOTS
    assert is_planar_biped(name) == (descriptor.family == robots.PLANAR_POINT_FOOT)


def test_the_exoskeleton_descriptor_answers_what_the_controller_needs():
    from hzd_core.atalante.gaits import standing_gait

    gait = standing_gait()
    settings = robot("atalante").controller_settings(gait)
    model = robot("atalante").build_model()
    assert settings["foot_order"] == ("right_sole", "left_sole")
    assert list(settings["torque_limit"]) == list(model.actuator_array("torque")) and len(model.actuated) == 12
    urdf, base = robot("atalante").robot_description(gait)
    assert base == "pelvis" and '<robot name="atalante">' in urdf
    assert robot("amber3m").controller_settings(gait) == {}
    assert robot("atalante").engines.keys() == {"mujoco"} and robot("rabbit").engines.keys() == {"mujoco", "hybrid"}


def test_an_unknown_robot_is_refused_with_the_known_ones():
    known = f"known robots: {list(robots.robot_names())}"
    assert set(PACKAGED) <= set(robots.robot_names())
    with pytest.raises(ValueError, match=f"unknown robot 'cassie'; {known}".replace("[", r"\[").replace("]", r"\]")):
        robot("cassie")
    with pytest.raises(ValueError, match="unknown robot 'cassie'"):
        model_file_for("cassie")
    with pytest.raises(ValueError, match="unknown robot 'cassie'; supported: amber3m, atalante, rabbit"):
        PlanRequest(robot="cassie").validate()
    assert "cassie" not in MODEL_FILES and not is_planar_biped("cassie")
    with pytest.raises(ValueError, match="RABBIT gaits are evaluated in MuJoCo and the exact hybrid model only"):
        robot("rabbit").engine("raisim")
    with pytest.raises(ValueError, match="unknown family"):
        dataclasses.replace(robot("rabbit"), name="legless", family="snake")


def test_a_name_taken_by_another_descriptor_is_refused():
    with pytest.raises(ValueError, match="'rabbit' is already registered"):
        robots.register(dataclasses.replace(robot("rabbit"), label="another RABBIT"))
    with pytest.raises(TypeError, match="takes a hzd_core.robots.Robot"):
        robots.register({"name": "testbot"})


def twin_model_file(folder: Path) -> Path:
    """A robot nobody registered: AMBER-3M's parameters under another name, in a folder of the test's own."""
    folder.mkdir(parents=True, exist_ok=True)
    return Path(shutil.copy(model_file_for("amber3m"), folder / "testbot.yaml"))


def twin_gait(model_file: Path) -> Gait:
    return dataclasses.replace(Gait.load(committed_file(AMBER_GAIT)), robot="testbot", model_file=str(model_file))


def walk(gait: Gait, engine: str) -> dict:
    from hzd_core.evaluation import evaluate_gait

    result = evaluate_gait(gait, steps=TWIN_STEPS, engine=engine)
    return {"walked": result.walked, "steps": result.steps, "time": result.time_to_failure,
            "last": [float(v) for v in result.records[-1].samples[-1]]}


@pytest.fixture
def testbot(tmp_path):
    descriptor = robots.register(dataclasses.replace(robot("amber3m"), name="testbot", label="Test bot",
                                                     model_file=twin_model_file(tmp_path)))
    yield descriptor
    robots.unregister("testbot")
    assert "testbot" not in robots.robot_names()


@pytest.mark.parametrize("engine", ["hybrid", "mujoco"])
def test_a_robot_registered_by_a_call_walks_in_the_generic_code_as_its_twin(testbot, engine):
    pytest.importorskip("mujoco")
    from hzd_controller.hardware_factory import robot_description, robot_settings

    gait = twin_gait(testbot.model_file)
    assert model_file_for("testbot") == testbot.model_file and is_planar_biped("testbot")
    assert robot_planner("testbot") is robot_planner("amber3m")
    assert robot_settings(gait) == {} and robot_description(gait)[1] == "torso"
    assert walk(gait, engine) == walk(Gait.load(AMBER_GAIT), engine)


def test_a_robot_an_installed_package_registers_is_found_by_generic_code(tmp_path):
    """A package outside hzd_core registers its robot by entry point only; a fresh process plans, describes
    and walks it without any change to hzd_core."""
    pytest.importorskip("mujoco")
    site = tmp_path / "site"
    package = site / "testbot_robot"
    model_file = twin_model_file(package)
    (package / "__init__.py").write_text(
        "from pathlib import Path\n\n"
        "from hzd_core.models.packaged import planar_biped\n\n"
        "ROBOT = planar_biped('testbot', 'Test bot', Path(__file__).with_name('testbot.yaml'))\n")
    metadata = site / "testbot_robot-0.1.dist-info"
    metadata.mkdir()
    (metadata / "METADATA").write_text("Metadata-Version: 2.1\nName: testbot-robot\nVersion: 0.1\n")
    (metadata / "entry_points.txt").write_text(f"[{robots.ROBOT_GROUP}]\ntestbot = testbot_robot:ROBOT\n")
    program = (
        "import json, sys\n"
        "from hzd_core.gait import Gait\n"
        "from hzd_core.planning import SUPPORTED_ROBOTS, robot_planner\n"
        "from hzd_controller.hardware_factory import robot_description\n"
        "sys.path.insert(0, sys.argv[2])\n"
        "from test_robot_registry import twin_gait, walk\n"
        "gait = twin_gait(sys.argv[1])\n"
        "print(json.dumps({'robots': list(SUPPORTED_ROBOTS), 'planner': robot_planner('testbot').__name__,\n"
        "                  'base': robot_description(gait)[1], 'walk': walk(gait, 'mujoco')}))\n")
    path = [str(site), str(REPO / "tests"), os.environ.get("PYTHONPATH", "")]
    environment = {**os.environ, "PYTHONPATH": os.pathsep.join(path)}
    run = subprocess.run([sys.executable, "-c", program, str(model_file), str(Path(__file__).parent)],
                         env=environment, capture_output=True, text=True, timeout=600, cwd=REPO)
    assert run.returncode == 0, run.stderr[-3000:]
    found = json.loads(run.stdout.strip().splitlines()[-1])
    assert found["robots"] == sorted([*PACKAGED, "testbot"]) and "testbot" not in robots.robot_names()
    assert found["planner"] == robot("amber3m").planner and found["base"] == "torso"
    assert found["walk"] == walk(Gait.load(AMBER_GAIT), "mujoco")


def test_an_entry_point_that_is_not_a_robot_is_refused_by_name(monkeypatch):
    class Entry:
        name, value = "broken", "somewhere:THING"

        @staticmethod
        def load():
            return {"name": "broken"}

    monkeypatch.setattr(robots, "entry_points", lambda group: [Entry()])
    robots._installed.cache_clear()
    try:
        with pytest.raises(ValueError, match="broken = somewhere:THING .* must be a hzd_core.robots.Robot"):
            robots.robot_names()
    finally:
        monkeypatch.undo()
        robots._installed.cache_clear()
    assert set(PACKAGED) <= set(robots.robot_names())


def test_a_descriptor_reference_names_module_and_attribute():
    assert robots.load_reference("hzd_core.robots:Robot") is Robot
    with pytest.raises(ValueError, match="expected 'module:attribute'"):
        robots.load_reference("hzd_core.robots.Robot")
