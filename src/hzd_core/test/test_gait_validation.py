"""A validated gait at every entry: bad files are refused with a message, never executed.

The planner's own gaits (AMBER and Atalante, from docs/results) load; each kind of corruption is
refused with a ``ValueError`` that names it; and property-based fuzzing (hypothesis) of the loader,
on mutated gait files and on arbitrary bytes, finds nothing that loads as a non-finite gait or that
escapes as another exception type.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hzd_core.gait import MAX_FILE_BYTES, Gait, GaitFileError, parse_gait_yaml

DOCS = Path(__file__).resolve().parents[3] / "docs" / "results"
GAIT_FILES = sorted(DOCS.glob("gaits/*.yaml")) + sorted(DOCS.glob("atalante/gaits/*.yaml"))[:2]
REFERENCE = DOCS / "gaits" / "amber3m_w1_1_w2_1.yaml"


@pytest.fixture(scope="module")
def reference() -> dict:
    return yaml.safe_load(REFERENCE.read_text())


def load_dict(data: dict, tmp_path: Path) -> Gait:
    path = tmp_path / "gait.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return Gait.load(path)


def all_finite(gait: Gait) -> bool:
    arrays = [gait.alpha, gait.relabel, gait.post_impact_q, gait.post_impact_dq, *gait.trajectory.values()]
    return all(np.all(np.isfinite(values)) for values in arrays) and np.isfinite(gait.step_duration)


@pytest.mark.parametrize("path", GAIT_FILES, ids=lambda path: path.name)
def test_the_planners_gaits_load(path):
    gait = Gait.load(path)
    assert all_finite(gait) and gait.step_duration > 0


def corrupt(data: dict, where: tuple, value) -> dict:
    data = copy.deepcopy(data)
    target = data
    for key in where[:-1]:
        target = target[key]
    target[where[-1]] = value
    return data


CORRUPTIONS = {
    "NaN feed-forward torque": (("trajectory", "u", 3, 1), float("nan")),
    "infinite joint position": (("trajectory", "q", 0, 4), float("inf")),
    "infinite step duration": (("step_duration",), float("inf")),
    "NaN step duration": (("step_duration",), float("nan")),
    "negative step duration": (("step_duration",), -0.4),
    "step duration as text": (("step_duration",), "0.4 s"),
    "empty phase range": (("phase", "range"), [0.1, 0.1]),
    "zero phase coefficients": (("phase", "coefficients"), [0.0] * 7),
    "NaN in the phase": (("phase", "coefficients", 2), float("nan")),
    "NaN Bezier coefficient": (("bezier", "alpha", 0, 2), float("nan")),
    "NaN post-impact velocity": (("post_impact", "dq", 3), float("nan")),
    "NaN relabel": (("relabel", 0, 0), float("nan")),
    "truncated trajectory": (("trajectory", "u"), [[0.0] * 4 for _ in range(5)]),
    "time going backwards": (("trajectory", "t", 4), -1.0),
    "negative weight": (("weights", "w2"), -1.0),
    "Bezier degree as a float": (("bezier", "degree"), 5.5),
    "unknown phase": (("phase", "type"), "clock"),
    "coordinates not a list": (("coordinates",), "x z pitch"),
}


@pytest.mark.parametrize("name", list(CORRUPTIONS))
def test_each_corruption_is_refused_with_a_message(reference, tmp_path, name):
    where, value = CORRUPTIONS[name]
    with pytest.raises(ValueError, match="invalid gait|not supported|must"):
        load_dict(corrupt(reference, where, value), tmp_path)


def test_unknown_and_missing_keys_are_refused(reference, tmp_path):
    with pytest.raises(GaitFileError, match="unknown keys \\['safety_override'\\]"):
        load_dict(dict(reference, safety_override=True), tmp_path)
    without_phase = {key: value for key, value in reference.items() if key != "phase"}
    with pytest.raises(GaitFileError, match="missing keys \\['phase'\\]"):
        load_dict(without_phase, tmp_path)


def test_a_yaml_alias_bomb_is_refused_before_it_expands(tmp_path):
    lines = ["format: 1", "a0: &a0 [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 8)]   # 10^8 floats
    path = tmp_path / "bomb.yaml"
    path.write_text("\n".join(lines) + "\n")
    assert path.stat().st_size < 2000
    with pytest.raises(GaitFileError, match="aliases"):
        Gait.load(path)


def test_an_oversized_file_is_refused_before_parsing(tmp_path):
    path = tmp_path / "huge.yaml"
    with open(path, "wb") as handle:        # sparse: no disk is filled
        handle.truncate(MAX_FILE_BYTES + 1)
    with pytest.raises(GaitFileError, match="larger than"):
        Gait.load(path)


def test_not_yaml_and_not_a_mapping_are_refused(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("robot: [unclosed\n")
    with pytest.raises(GaitFileError, match="not valid YAML"):
        Gait.load(path)
    path.write_text("- 1\n- 2\n")
    with pytest.raises(GaitFileError, match="mapping"):
        Gait.load(path)


# ---------------------------------------------------------------- fuzzing
def leaf_paths(data, prefix=()):
    """Every path to a scalar in the gait, capped per list so each array is sampled, not enumerated."""
    if isinstance(data, dict):
        for key, value in data.items():
            yield from leaf_paths(value, prefix + (key,))
    elif isinstance(data, list):
        for index in sorted({0, len(data) // 2, len(data) - 1}):
            if 0 <= index < len(data):
                yield from leaf_paths(data[index], prefix + (index,))
    else:
        yield prefix


REFERENCE_DATA = yaml.safe_load(REFERENCE.read_text())
PATHS = [path for path in leaf_paths(REFERENCE_DATA) if path[0] not in ("metrics", "targets")]
WILD_VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**12, 10**12), st.booleans(), st.none(),
    st.text(max_size=8), st.lists(st.floats(allow_nan=True), max_size=3), st.dictionaries(st.text(max_size=3),
                                                                                          st.integers(), max_size=2),
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mutations=st.lists(st.tuples(st.sampled_from(PATHS), WILD_VALUES), min_size=1, max_size=3))
def test_fuzzed_gait_files_load_finite_or_are_refused(tmp_path, mutations):
    data = REFERENCE_DATA
    for path, value in mutations:
        data = corrupt(data, path, value)
    try:
        gait = load_dict(data, tmp_path)
    except ValueError:
        return                                   # refused, with a message: fine
    assert all_finite(gait) and gait.step_duration > 0


@settings(max_examples=300, deadline=None)
@given(text=st.one_of(st.binary(max_size=300), st.text(max_size=300)))
def test_arbitrary_bytes_are_refused_cleanly(text):
    try:
        data = parse_gait_yaml(text)
        Gait.from_dict(data)
    except ValueError:
        return
    raise AssertionError("arbitrary bytes loaded as a gait")
