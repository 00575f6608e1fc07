"""The planner's gait cache cannot be poisoned, and a failing disk does not take it down.

The stored gait is a real one (the shipped AMBER (1, 1) gait): an entry must agree with itself on the
planner's model, so an edited entry is refused also when its hash sidecar is recomputed."""

from __future__ import annotations

import errno
import hashlib
import logging
from pathlib import Path

import numpy as np
import pytest
import yaml

from hzd_core.amber3m.synthetic import make_synthetic_amber_gait
from hzd_core.gait import Gait
from hzd_planner.cache import GaitCache, request_key

FIELDS = {"robot": "amber3m", "w1": 1.0, "w2": 1.0}
REAL_GAIT = Path(__file__).resolve().parents[3] / "docs" / "results" / "gaits" / "amber3m_w1_1_w2_1.yaml"


@pytest.fixture
def cache(tmp_path):
    return GaitCache(tmp_path / "cache")


@pytest.fixture
def stored(cache):
    gait = Gait.load(REAL_GAIT)
    key = request_key(FIELDS)
    assert cache.put(key, gait) is not None
    return key, gait


def edit(cache, key, change):
    path = cache.path_for(key)
    data = yaml.safe_load(path.read_text())
    change(data)
    path.write_text(yaml.safe_dump(data, sort_keys=False))


def test_a_stored_gait_comes_back(cache, stored):
    key, gait = stored
    again = cache.get(key, expect=FIELDS)
    assert again is not None
    np.testing.assert_allclose(again.alpha, gait.alpha)


@pytest.mark.parametrize("change", [
    lambda d: d["bezier"].update(alpha=(np.array(d["bezier"]["alpha"]) * 1.5).tolist()),     # valid, but not ours
    lambda d: d["metrics"].update(saltation_norm=0.001),
    lambda d: d["robot"].update(model="../../etc/passwd"),
    lambda d: d["trajectory"].update(u=d["trajectory"]["u"][:5]),
], ids=["alpha scaled", "metrics forged", "model path", "truncated trajectory"])
def test_an_edited_entry_is_a_miss_and_is_set_aside(cache, stored, change):
    key, _ = stored
    edit(cache, key, change)
    assert cache.get(key, expect=FIELDS) is None
    assert not cache.path_for(key).exists()
    assert cache.path_for(key).with_name(cache.path_for(key).name + ".rejected").exists()


def rehash(cache, key):
    """What an editor who knows the scheme does: recompute the sidecar."""
    digest = hashlib.sha256(cache.path_for(key).read_bytes()).hexdigest()
    cache.digest_path_for(key).write_text(digest + "\n")


@pytest.mark.parametrize("change, figure", [
    (lambda d: d["bezier"].update(alpha=(np.array(d["bezier"]["alpha"]) * 1.5).tolist()), "output_error"),
    (lambda d: d["bezier"]["alpha"][2].__setitem__(3, d["bezier"]["alpha"][2][3] + 0.05), "output_dynamics"),
    (lambda d: d["metrics"].update(saltation_norm=1.0), "saltation_norm"),
    (lambda d: d["trajectory"]["q"][9].__setitem__(0, d["trajectory"]["q"][9][0] + 0.005), "collocation"),
    (lambda d: d["trajectory"]["u"][4].__setitem__(0, d["trajectory"]["u"][4][0] + 0.5), "dynamics_residual"),
], ids=["alpha x1.5", "one coefficient +0.05 rad", "saltation_norm forged", "a node moved", "a torque moved"])
def test_an_edited_and_rehashed_entry_is_refused_with_the_figure(cache, stored, change, figure, caplog):
    key, _ = stored
    edit(cache, key, change)
    rehash(cache, key)
    with caplog.at_level(logging.WARNING, logger="hzd_planner.cache"):
        assert cache.get(key, expect=FIELDS) is None
    assert f"{figure} = " in caplog.text and "tolerance" in caplog.text
    assert cache.path_for(key).with_name(cache.path_for(key).name + ".rejected").exists()


def test_an_entry_that_cannot_be_checked_is_a_miss(cache, caplog):
    """A gait without the planner's figures (gains, contact forces, ||S_e||_2) is not the planner's."""
    gait = make_synthetic_amber_gait()
    gait.weights = {"w1": 1.0, "w2": 1.0}
    key = request_key(FIELDS)
    cache.put(key, gait)
    with caplog.at_level(logging.WARNING, logger="hzd_planner.cache"):
        assert cache.get(key, expect=FIELDS) is None
    assert "cannot be checked" in caplog.text


def test_a_truncated_file_is_a_miss(cache, stored):
    key, _ = stored
    text = cache.path_for(key).read_bytes()
    cache.path_for(key).write_bytes(text[: len(text) // 2])
    assert cache.get(key, expect=FIELDS) is None


def test_an_entry_for_other_weights_or_robot_is_a_miss(cache, stored):
    key, _ = stored
    assert cache.get(key, expect={"robot": "amber3m", "w1": 1.0, "w2": 0.3}) is None
    key2 = request_key({"robot": "atalante", "w1": 1.0, "w2": 1.0})
    cache.put(key2, make_synthetic_amber_gait())
    assert cache.get(key2, expect={"robot": "atalante"}) is None


def test_an_entry_planned_on_another_model_is_a_miss(cache):
    gait = make_synthetic_amber_gait()
    gait.model_sha256 = "0" * 64
    key = request_key({"robot": "amber3m", "w1": 2.0})
    cache.put(key, gait)
    assert cache.get(key) is None


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EROFS, errno.EACCES])
def test_a_failed_write_is_reported_not_fatal(cache, monkeypatch, code):
    def refuse(self, path):
        raise OSError(code, "injected")

    monkeypatch.setattr(Gait, "save", refuse)
    assert cache.put(request_key(FIELDS), make_synthetic_amber_gait()) is None
    assert "injected" in cache.last_write_error
