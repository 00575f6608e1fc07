"""The Atalante gait library: a warm start from it reaches the cold path's optimum, a missing or
damaged file falls back to the cold path with a clear message, and the loader survives arbitrary bytes."""

from __future__ import annotations

import io
import json
import logging
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hzd_core.atalante import library
from hzd_core.atalante.problem import atalante_gait_problem
from hzd_core.human import HumanSubject
from hzd_core.planning import PlanRequest, plan_gait
from hzd_core.trajopt import gait_library

# The cheap case: the torque-only NLP on 7 nodes (seconds to build and solve). The library mechanism is the
# same for every NLP kind, node count and weighting; the shipped file's full-NLP entries are checked
# against cold solves by benchmarks/bench_solver_speed.py --atalante (minutes each).
NODES = 7
IN_LIBRARY = {"height": 1.70, "mass": 70.0}
NOT_IN_LIBRARY = {"height": 1.58, "mass": 55.0}


@pytest.fixture(scope="module")
def small_library(tmp_path_factory):
    """A library with one entry: the (1, 0) gait of a 1.70 m, 70 kg wearer on 7 nodes, built by build_library."""
    path = tmp_path_factory.mktemp("library") / "library.npz"
    built = library.build_library(path, subjects=[IN_LIBRARY], weights=[(1.0, 0.0)], num_intervals=(NODES - 1) // 2,
                                  verbose=False)
    assert len(built.entries) == 1
    return path


def _plan(subject, monkeypatch, library_setting):
    monkeypatch.setenv(library.ENVIRONMENT_VARIABLE, str(library_setting))
    result = plan_gait(PlanRequest(robot="atalante", w1=1.0, w2=0.0, num_nodes=NODES, subject=subject,
                                   time_limit=300.0))
    assert result.success, result.message
    return result


def test_a_warm_start_from_the_library_reaches_the_cold_optimum_for_a_wearer_not_in_it(small_library, monkeypatch):
    warm = _plan(NOT_IN_LIBRARY, monkeypatch, small_library)
    assert warm.metrics["initial_point"].startswith("library entry (1, 0), 1.70 m, 70 kg")
    cold = _plan(NOT_IN_LIBRARY, monkeypatch, "off")
    assert cold.metrics["initial_point"].startswith("torque-only gait (cold")
    assert warm.metrics["objective"] == pytest.approx(cold.metrics["objective"], rel=1e-6)
    np.testing.assert_allclose(warm.gait.trajectory["q"], cold.gait.trajectory["q"], atol=1e-4)
    np.testing.assert_allclose(warm.gait.alpha, cold.gait.alpha, atol=1e-3)
    assert warm.iterations < cold.iterations


def _damaged(damage, source, path):
    data = source.read_bytes()
    if damage == "garbage":
        path.write_bytes(b"not a library at all" * 50)
    elif damage == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif damage in ("other_format", "other_layout"):
        arrays = dict(np.load(io.BytesIO(data)))
        header = json.loads(arrays["header"].tobytes())
        if damage == "other_format":
            header["format"] = "hzd-atalante-gait-library 0"
        else:
            header["signatures"]["torque"]["num_nodes"] = 99
        arrays["header"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **arrays)
        path.write_bytes(buffer.getvalue())
    return path


EXPECTED = {"missing": "cannot be read", "garbage": "damaged", "truncated": "damaged",
            "other_format": "not a 'hzd-gait-library 1' file", "other_layout": "another NLP layout"}


@pytest.mark.parametrize("damage", list(EXPECTED))
def test_a_missing_or_damaged_library_is_not_used_and_says_why(damage, small_library, tmp_path, monkeypatch, caplog):
    path = _damaged(damage, small_library, tmp_path / "library.npz")
    monkeypatch.setenv(library.ENVIRONMENT_VARIABLE, str(path))
    subject = HumanSubject(**NOT_IN_LIBRARY)
    problem = atalante_gait_problem(subject, num_intervals=(NODES - 1) // 2, with_saltation=False)
    with caplog.at_level(logging.INFO, logger=library.__name__):
        start, note = library.warm_start(problem, subject, 1.0, 0.0,
                                         {"step_duration": 0.8, "step_length": 0.2, "speed": None})
    assert start is None and EXPECTED[damage] in note, note
    messages = [record for record in caplog.records if "solving cold" in record.getMessage()]
    assert messages and EXPECTED[damage] in messages[0].getMessage()
    # a file that is not there or not readable is worth a warning; a library for another NLP is only not used
    assert (messages[0].levelno == logging.WARNING) == (damage != "other_layout")


def test_a_damaged_library_falls_back_to_the_cold_path(small_library, tmp_path, monkeypatch):
    path = _damaged("truncated", small_library, tmp_path / "library.npz")
    result = _plan(NOT_IN_LIBRARY, monkeypatch, path)
    assert result.metrics["initial_point"].startswith("torque-only gait (cold; ")
    assert "damaged" in result.metrics["initial_point"]


def test_the_library_is_off_or_skipped_where_it_does_not_fit(small_library, monkeypatch):
    monkeypatch.setenv(library.ENVIRONMENT_VARIABLE, str(small_library))
    problem = atalante_gait_problem(HumanSubject(**NOT_IN_LIBRARY), num_intervals=(NODES - 1) // 2,
                                        with_saltation=False)
    targets = {"step_duration": 0.8, "step_length": 0.2, "speed": None}
    start, note = library.warm_start(problem, HumanSubject(**NOT_IN_LIBRARY), 1.0, 0.0, targets)
    assert start is not None and start.guess.shape == (problem.layout.size,)
    for other in ({"step_duration": 0.9, "step_length": 0.2, "speed": None},
                  {"step_duration": 0.8, "step_length": None, "speed": 0.25}):
        start, note = library.warm_start(problem, HumanSubject(**NOT_IN_LIBRARY), 1.0, 0.0, other)
        assert start is None and "no entry for these step targets" in note
    start, note = library.warm_start(problem, None, 1.0, 0.0, targets)     # the empty exoskeleton: no entry
    assert start is None and "no entry for the empty exoskeleton" in note
    monkeypatch.setenv(library.ENVIRONMENT_VARIABLE, "off")
    start, note = library.warm_start(problem, HumanSubject(**NOT_IN_LIBRARY), 1.0, 0.0, targets)
    assert start is None and "off" in note


def test_weightings_below_the_minimum_ratio_are_one_problem_for_the_nearest_entry():
    """(0, 1e6) is (1e-6, 1e6) to IPOPT: the same wearer's (1e-6, 1e6) entry is nearer than a neighbour's (0, 1e6)."""
    assert gait_library.weight_coordinate(0.0, 1e6) == gait_library.weight_coordinate(1e-6, 1e6)
    assert gait_library.weight_coordinate(1.0, 1e-3) != gait_library.weight_coordinate(1e-6, 1e6)
    torque = atalante_gait_problem(HumanSubject(**NOT_IN_LIBRARY), num_intervals=(NODES - 1) // 2,
                                       with_saltation=False)
    stub = type("FullNlpStub", (), {})()            # a full-NLP-kind problem with the torque NLP's signature
    for name in ("layout", "constraints", "lbg", "num_nodes", "schatten_p", "kp", "kd"):
        setattr(stub, name, getattr(torque, name))
    stub.with_saltation = True
    targets = {"step_duration": 0.8, "step_length": 0.2, "speed": None}
    empty = np.zeros(1)

    def entry(subject, w1, w2):
        return gait_library.LibraryEntry("full", subject, w1, w2, targets, 1.0, 1, empty, empty, empty)

    same, neighbour = {"height": 1.58, "mass": 55.0}, {"height": 1.70, "mass": 70.0}
    shelf = gait_library.GaitLibrary({"full": gait_library.signature(stub)},
                                [entry(neighbour, 0.0, 1e6), entry(same, 1e-6, 1e6), entry(same, 1.0, 1e-3)],
                                robot="atalante")
    best, distance = shelf.nearest(stub, same, 0.0, 1e6, targets)
    assert (best.subject, best.w1, best.w2, distance) == (same, 1e-6, 1e6, 0.0)
    shelf.entries.append(entry(same, 0.0, 1e6))      # a tie: the entry with the very weights asked for wins
    best, _ = shelf.nearest(stub, same, 0.0, 1e6, targets)
    assert (best.w1, best.w2) == (0.0, 1e6)
    best, _ = shelf.nearest(stub, same, 1e-6, 1e6, targets)
    assert (best.w1, best.w2) == (1e-6, 1e6)


def test_the_shipped_library_loads_and_covers_the_issue_weightings():
    shipped = gait_library.GaitLibrary.load(library.LIBRARY_FILE)
    assert library.LIBRARY_FILE.stat().st_size < 1_000_000         # 5 x 5 wearers + the empty one: 0.82 MB
    weights = {(entry.w1, entry.w2) for entry in shipped.entries}
    assert {(1.0, 0.0), (1.0, 1e-3), (1e-6, 1e6)} <= weights
    # (0, 1e6) is at weight distance 0 from the (1e-6, 1e6) entries
    assert gait_library.weight_coordinate(0.0, 1e6) in {gait_library.weight_coordinate(*w) for w in weights}
    assert any(entry.subject is None for entry in shipped.entries)
    wearers = {(entry.subject["height"], entry.subject["mass"]) for entry in shipped.entries if entry.subject}
    assert len({h for h, _ in wearers}) >= 5 and len({m for _, m in wearers}) >= 5


def test_the_shipped_library_matches_this_nlp():
    """Fails after a change of the NLP's variables or constraints: rebuild the library (see the message)."""
    shipped = gait_library.GaitLibrary.load(library.LIBRARY_FILE)
    problem = atalante_gait_problem(with_saltation=False)
    assert shipped.signatures["torque"] == gait_library.signature(problem), (
        f"the gait library is for another NLP layout: python -m {library.__name__} build")


# ---------------------------------------------------------------------- the loader, fuzzed
def _valid_bytes() -> bytes:
    signature = {"variables": 5, "constraints": 3, "num_nodes": 3, "schatten_p": 8, "gains": [1.0, 2.0],
                 "blocks": [["q", 0, 5]], "groups": {"dynamics": 3}}
    entries = [gait_library.LibraryEntry("torque", None if i == 0 else {"height": 1.7, "mass": 70.0}, 1.0, 0.0,
                                    {"step_duration": 0.8, "step_length": 0.2, "speed": None}, 0.1, 10,
                                    np.arange(5.0), np.zeros(5), np.ones(3)) for i in range(2)]
    return gait_library.GaitLibrary({"torque": signature}, entries, robot="atalante").to_bytes()


VALID = _valid_bytes()


def test_a_library_round_trips_through_its_file_format():
    loaded = gait_library.GaitLibrary.from_bytes(VALID)
    assert len(loaded.entries) == 2 and loaded.entries[1].subject["height"] == pytest.approx(1.7)
    np.testing.assert_array_equal(loaded.entries[0].x, np.arange(5.0))


def _load_or_library_error(data: bytes):
    try:
        loaded = gait_library.GaitLibrary.from_bytes(data)
    except gait_library.LibraryError as error:
        assert str(error)
        return None
    for entry in loaded.entries:        # whatever loads is usable: finite vectors of the declared sizes
        assert np.all(np.isfinite(entry.x)) and np.all(np.isfinite(entry.lam_g))
    return loaded


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=2000))
def test_the_loader_refuses_arbitrary_bytes_with_a_library_error(data):
    _load_or_library_error(data)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.integers(0, len(VALID) - 1), st.integers(0, 255)), min_size=1, max_size=8),
       st.integers(1, len(VALID)))
def test_the_loader_refuses_a_corrupted_or_truncated_library_with_a_library_error(changes, length):
    data = bytearray(VALID)
    for position, value in changes:
        data[position] = value
    _load_or_library_error(bytes(data[:length]))


JSON_VALUES = st.recursive(st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=8),
                           lambda children: st.lists(children, max_size=4)
                           | st.dictionaries(st.text(max_size=8), children, max_size=4), max_leaves=12)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(["format", "signatures", "entries", "entry", "subject", "targets", "w1", "row", "blocks",
                        "variables"]), JSON_VALUES)
def test_the_loader_refuses_a_well_formed_file_with_a_wrong_header_with_a_library_error(field, value):
    arrays = dict(np.load(io.BytesIO(VALID)))
    header = json.loads(arrays["header"].tobytes())
    entry = header["entries"][1]
    if field in ("format", "signatures", "entries"):
        header[field] = value
    elif field == "entry":
        header["entries"][1] = value
    elif field in ("blocks", "variables"):
        header["signatures"]["torque"][field] = value
    else:
        entry[field] = value
    arrays["header"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    _load_or_library_error(buffer.getvalue())


def test_the_loader_refuses_oversized_members_before_reading_them():
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("header.npy", b"\0" * (gait_library.MAX_MEMBER_BYTES + 1))
    with pytest.raises(gait_library.LibraryError, match="uncompressed"):
        gait_library.GaitLibrary.from_bytes(buffer.getvalue())
