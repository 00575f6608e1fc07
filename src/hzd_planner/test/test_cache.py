"""The planner's gait cache cannot be poisoned, and a failing disk does not take it down (issue 12, part 3)."""

from __future__ import annotations

import errno

import numpy as np
import pytest
import yaml

from hzd_core.control.synthetic import make_synthetic_amber_gait
from hzd_core.gait import Gait
from hzd_planner.cache import GaitCache, request_key

FIELDS = {"robot": "amber3m", "w1": 1.0, "w2": 1.0}


@pytest.fixture
def cache(tmp_path):
    return GaitCache(tmp_path / "cache")


@pytest.fixture
def stored(cache):
    gait = make_synthetic_amber_gait()
    gait.weights = {"w1": 1.0, "w2": 1.0}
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
