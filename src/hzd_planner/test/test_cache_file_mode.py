"""The planner's cache entries (gait file and hash sidecar) get the mode of any file a user writes."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from hzd_core.gait import Gait
from hzd_planner.cache import GaitCache, request_key

REAL_GAIT = Path(__file__).resolve().parents[3] / "docs" / "results" / "gaits" / "amber3m_w1_1_w2_1.yaml"


@pytest.mark.parametrize("mask", (0o022, 0o077), ids=oct)
def test_a_cached_gait_and_its_hash_follow_the_umask(mask, tmp_path):
    cache, key = GaitCache(tmp_path / "cache"), request_key({"robot": "amber3m", "w1": 1.0, "w2": 1.0})
    previous = os.umask(mask)
    try:
        assert cache.put(key, Gait.load(REAL_GAIT)) is not None
    finally:
        os.umask(previous)
    for path in (cache.path_for(key), cache.digest_path_for(key)):
        assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask, path.name
    assert cache.get(key) is not None, "the entry written this way is read back"
    assert sorted(p.name for p in cache.cache_dir.iterdir()) == sorted(
        [cache.path_for(key).name, cache.digest_path_for(key).name]), "no temporary file is left behind"
