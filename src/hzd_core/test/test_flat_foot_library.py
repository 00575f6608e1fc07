"""A flat-foot robot file's gait library: ``python -m hzd_core.flat_foot.library build`` writes it next to
the robot's derived parameter file, a nearby request starts from its nearest entry and passes the checks a cold
solve passes, and a library of another robot, a damaged one or one built before the robot file was edited is
refused in one logged line and the request solved cold, as successfully.

On the test's own biped (tests/flat_foot_biped.py) with 7 nodes (seconds per solve); the mechanism is the same at
every node count."""

from __future__ import annotations

import contextlib
import io
import json
import logging
import shutil

import numpy as np
import pytest
import yaml
from flat_foot_biped import NAME, write_biped

from hzd_core import robots
from hzd_core.flat_foot import library
from hzd_core.models.robot_files import load_robot_file
from hzd_core.planning import PlanRequest, plan_gait
from hzd_core.trajopt.gait_library import GaitLibrary

NODES = 7
WEIGHTS = ("1,0", "1,1e-2")
NEARBY = (1.0, 5e-3)            # half a decade of w2 / w1 from the (1, 1e-2) entry
COLD = "torque-only gait (cold; "


@pytest.fixture(scope="module")
def biped(tmp_path_factory):
    """The biped's robot file, loaded with its parameter file in this module's own cache folder."""
    folder = tmp_path_factory.mktemp("biped")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("HZD_CACHE_DIR", str(folder / "cache"))
        patch.delenv(library.ENVIRONMENT_VARIABLE, raising=False)
        path = write_biped(folder)
        load_robot_file(path)
        yield path
        robots.unregister(NAME)


@pytest.fixture(scope="module")
def built(biped):
    """The library written by the command line: (its path, the lines it printed)."""
    output = io.StringIO()
    with contextlib.redirect_stdout(output):
        code = library.main(["build", "--robot-file", str(biped), "--weights", *WEIGHTS, "--nodes", str(NODES)])
    lines = output.getvalue().splitlines()
    assert code == 0, lines
    return library.library_file(NAME), lines


def _plan(w1: float, w2: float):
    result = plan_gait(PlanRequest(robot=NAME, w1=w1, w2=w2, num_nodes=NODES))
    assert result.success, result.message
    return result.gait


def _cold(monkeypatch, w1: float, w2: float):
    monkeypatch.setenv(library.ENVIRONMENT_VARIABLE, "off")
    gait = _plan(w1, w2)
    monkeypatch.delenv(library.ENVIRONMENT_VARIABLE)
    assert gait.metrics["initial_point"].startswith(COLD)
    return gait


def test_without_a_library_the_request_is_solved_cold_and_says_how_to_build_one(biped, caplog):
    with caplog.at_level(logging.INFO, logger=library.__name__):
        gait = _plan(1.0, 0.0)
    point = gait.metrics["initial_point"]
    assert point.startswith(COLD) and "no gait library of strider yet" in point, point
    assert f"flat_foot.library build --robot-file {biped}" in point
    # the usual case of a robot file: said, not warned about
    assert [record.levelno for record in caplog.records if record.name == library.__name__] == [logging.INFO]


def test_the_build_writes_one_checked_entry_per_weighting_next_to_the_parameter_file(built):
    path, lines = built
    model_file = robots.robot(NAME).model_file
    assert path.parent == model_file.parent and path.name.startswith(f"{NAME}-{model_file.stem.split('-')[-1]}")
    loaded = GaitLibrary.load(path)
    assert loaded.robot == NAME and loaded.built["model_sha256"] == library.model_sha256(NAME)
    assert {(entry.kind, entry.w1, entry.w2) for entry in loaded.entries} == {("torque", 1.0, 0.0), ("full", 1.0, 1e-2)}
    assert {signature["num_nodes"] for signature in loaded.signatures.values()} == {NODES}
    progress = [line for line in lines if line.startswith("(")]
    assert [line.split(":")[0] for line in progress] == ["(1, 0)", "(1, 0.01)"]
    assert all(" it, " in line and "||S_e||_2 " in line for line in progress), progress
    assert lines[-1].startswith(f"wrote {path}: 2 of 2 gaits")


def test_a_nearby_request_starts_from_the_nearest_entry_and_passes_the_cold_solves_checks(built, monkeypatch):
    warm = _plan(*NEARBY)
    assert warm.metrics["initial_point"] == "library entry (1, 0.01)"
    cold = _cold(monkeypatch, *NEARBY)
    # the same NLP, the same checks: the warm start reaches the cold continuation's optimum
    assert warm.metrics["objective"] == pytest.approx(cold.metrics["objective"], rel=1e-3)


def test_a_torque_only_request_starts_from_the_torque_only_entry(built):
    assert _plan(1.0, 0.0).metrics["initial_point"] == "library entry (1, 0)"


def test_a_request_on_another_node_count_is_solved_cold(built):
    result = plan_gait(PlanRequest(robot=NAME, w1=1.0, w2=0.0, num_nodes=NODES + 2))
    assert result.success, result.message
    assert result.gait.metrics["initial_point"].startswith(COLD)
    assert "another NLP layout" in result.gait.metrics["initial_point"]


def _rewritten(source, path, change):
    """``source``'s library written to ``path`` with its header changed by ``change``."""
    arrays = dict(np.load(io.BytesIO(source.read_bytes())))
    header = json.loads(arrays["header"].tobytes())
    change(header)
    arrays["header"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    path.write_bytes(buffer.getvalue())


def _another_robots(source, path):
    _rewritten(source, path, lambda header: header.update(robot="other_biped"))


def _missing(source, path):
    assert not path.exists()


def _truncated(source, path):
    path.write_bytes(source.read_bytes()[: source.stat().st_size // 2])


def _unrecorded_model(source, path):
    _rewritten(source, path, lambda header: header["built"].pop("model_sha256"))


REFUSALS = {"another robot's": (_another_robots, "is a library of other_biped gaits, not of strider's"),
            "missing": (_missing, "cannot be read"),
            "truncated": (_truncated, "is damaged"),
            "model not recorded": (_unrecorded_model, "was built on another model of strider")}


@pytest.mark.parametrize("kind", list(REFUSALS))
def test_a_refused_library_is_logged_in_one_line_and_the_request_solved_cold(kind, built, tmp_path, monkeypatch,
                                                                              caplog):
    damage, reason = REFUSALS[kind]
    path = tmp_path / "library.npz"
    damage(built[0], path)
    monkeypatch.setenv(library.ENVIRONMENT_VARIABLE, str(path))
    with caplog.at_level(logging.WARNING, logger=library.__name__):
        gait = _plan(1.0, 0.0)
    assert gait.metrics["initial_point"].startswith(COLD) and reason in gait.metrics["initial_point"]
    warnings = [record.getMessage() for record in caplog.records if record.name == library.__name__]
    assert len(warnings) == 1 and reason in warnings[0] and "\n" not in warnings[0], warnings
    assert gait.metrics["objective"] == pytest.approx(_cold(monkeypatch, 1.0, 0.0).metrics["objective"], rel=1e-6)


def test_a_library_built_before_the_robot_file_was_edited_is_refused(biped, built, monkeypatch, caplog):
    before = library.library_file(NAME)
    original = biped.read_text()
    edited = yaml.safe_load(original)
    edited["friction_coefficient"] = 0.7        # the same NLP layout, another model
    try:
        _reload(biped, yaml.safe_dump(edited, sort_keys=False))
        after = library.library_file(NAME)
        assert after != before and not after.exists()       # the edited model looks for its own library
        shutil.copyfile(before, after)                       # ... and refuses the old one under that name
        with caplog.at_level(logging.WARNING, logger=library.__name__):
            gait = _plan(1.0, 0.0)
        point = gait.metrics["initial_point"]
        assert point.startswith(COLD) and "was built on another model of strider" in point, point
        assert "flat_foot.library build --robot-file" in point
        assert [record.levelno for record in caplog.records if record.name == library.__name__] == [logging.WARNING]
    finally:
        _reload(biped, original)


def _reload(path, text):
    robots.unregister(NAME)
    path.write_text(text)
    load_robot_file(path)


def test_bad_build_arguments_are_refused_in_one_line(biped, capsys):
    assert library.main(["build", "--robot-file", str(biped), "--weights", "1"]) == 2
    assert library.main(["build", "--robot-file", str(biped), "--weights", "0,0"]) == 2
    assert library.main(["build", "--robot-file", str(biped), "--nodes", "8"]) == 2
    assert library.main(["build", "--robot-file", str(biped.parent / "missing.robot.yaml")]) == 2
    errors = capsys.readouterr().err.splitlines()
    assert len(errors) == 4 and all(line.startswith("error: ") for line in errors), errors
    assert "'1' is not W1,W2" in errors[0] and "not both 0" in errors[1] and "odd" in errors[2]
    assert "missing.robot.yaml" in errors[3]
