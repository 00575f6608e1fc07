"""The on-disk NLP cache: a hit gives back what was stored, another model (or formulation) is another entry,
and a damaged or unwritable cache costs a rebuild, never a crash."""

from __future__ import annotations

import json
import math

import casadi as ca
import numpy as np
import pytest

from hzd_core.trajopt import nlp_cache

NAMES = ("square", "shift")


def toy_functions(scale: float = 1.0) -> dict:
    x = ca.SX.sym("x", 3)
    return {"square": ca.Function("square", [x], [scale * x**2]), "shift": ca.Function("shift", [x], [x + scale])}


class Builder:
    """build() for load_or_build that counts its calls."""

    def __init__(self, scale: float = 1.0):
        self.scale, self.calls = scale, 0

    def __call__(self):
        self.calls += 1
        return toy_functions(self.scale), {"bounds": [0.0, math.inf, -math.inf], "scale": self.scale}


@pytest.fixture
def model_file(tmp_path):
    path = tmp_path / "model.yaml"
    path.write_text("name: toy\nmass: 1.0\n")
    return path


@pytest.fixture
def source_file(tmp_path):
    path = tmp_path / "builder.py"
    path.write_text("# the code that builds the NLP\n")
    return path


def key_of(model_file, source_file, **options):
    return nlp_cache.cache_key("toy", model_file=model_file, sources=[source_file], options=options or {"n": 10})


def test_a_hit_loads_what_was_stored(tmp_path, model_file, source_file):
    directory, key, build = tmp_path / "cache", key_of(model_file, source_file), Builder()
    built, metadata, status = nlp_cache.load_or_build(key, build, names=NAMES, directory=directory)
    assert status == "miss" and build.calls == 1
    loaded, loaded_metadata, status = nlp_cache.load_or_build(key, build, names=NAMES, directory=directory)
    assert status == "hit" and build.calls == 1, "a hit must not build"
    assert loaded_metadata == metadata and loaded_metadata["bounds"][1] == math.inf
    x = np.array([1.0, -2.0, 0.5])
    for name in NAMES:
        np.testing.assert_array_equal(np.array(loaded[name](x)), np.array(built[name](x)))


def test_another_model_content_source_or_option_is_another_entry(tmp_path, model_file, source_file):
    directory = tmp_path / "cache"
    key = key_of(model_file, source_file)
    nlp_cache.load_or_build(key, Builder(), names=NAMES, directory=directory)
    assert key_of(model_file, source_file) == key, "the key is a function of the content only"

    model_file.write_text("name: toy\nmass: 2.0\n")            # the same file, another model
    other_model = key_of(model_file, source_file)
    source_file.write_text("# the formulation changed\n")
    other_source = key_of(model_file, source_file)
    other_option = key_of(model_file, source_file, n=20)
    assert len({key, other_model, other_source, other_option}) == 4
    build = Builder(scale=2.0)
    functions, metadata, status = nlp_cache.load_or_build(other_model, build, names=NAMES, directory=directory)
    assert status == "miss" and build.calls == 1 and metadata["scale"] == 2.0     # the old entry is not served
    assert float(functions["shift"]([0, 0, 0])[0]) == 2.0


def _truncate(header, payload):
    payload.write_bytes(payload.read_bytes()[: payload.stat().st_size // 2])


def _flip_a_byte(header, payload):
    data = bytearray(payload.read_bytes())
    data[len(data) // 2] ^= 0x55
    payload.write_bytes(bytes(data))


def _garbage_header(header, payload):
    header.write_text("{not json")


def _header_of_another_key(header, payload):
    content = json.loads(header.read_text())
    content["key"] = "toy-0000"
    header.write_text(json.dumps(content))


def _payload_gone(header, payload):
    payload.unlink()


def _empty_files(header, payload):
    header.write_bytes(b"")
    payload.write_bytes(b"")


@pytest.mark.parametrize("damage", [_truncate, _flip_a_byte, _garbage_header, _header_of_another_key, _payload_gone,
                                    _empty_files])
def test_a_damaged_entry_is_rebuilt_and_rewritten(tmp_path, model_file, source_file, damage, caplog):
    directory, key = tmp_path / "cache", key_of(model_file, source_file)
    nlp_cache.load_or_build(key, Builder(), names=NAMES, directory=directory)
    damage(directory / f"{key}.json", directory / f"{key}.casadi")
    assert nlp_cache.load(key, NAMES, directory) is None
    build = Builder()
    functions, _, status = nlp_cache.load_or_build(key, build, names=NAMES, directory=directory)
    assert status == "miss" and build.calls == 1
    assert float(functions["square"]([3, 0, 0])[0]) == 9.0
    _, _, status = nlp_cache.load_or_build(key, Builder(), names=NAMES, directory=directory)
    assert status == "hit", "the rebuilt entry replaced the damaged one"
    assert "unusable" in caplog.text, "a damaged entry is logged"


def test_an_unwritable_cache_only_costs_the_build(tmp_path, model_file, source_file):
    blocked = tmp_path / "a_file"
    blocked.write_text("not a directory")
    build = Builder()
    functions, _, status = nlp_cache.load_or_build(key_of(model_file, source_file), build, names=NAMES,
                                                   directory=blocked / "cache")
    assert status == "off" and build.calls == 1 and set(functions) == set(NAMES)


def test_the_directory_comes_from_the_environment(tmp_path, monkeypatch):
    for name in ("HZD_NLP_CACHE_DIR", "HZD_CACHE_DIR", "XDG_CACHE_HOME"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert nlp_cache.cache_dir() == tmp_path / "home" / ".cache" / "hzd" / "nlp"
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert nlp_cache.cache_dir() == tmp_path / "xdg" / "hzd" / "nlp"
    monkeypatch.setenv("HZD_CACHE_DIR", str(tmp_path / "hzd"))          # the planner's cache root
    assert nlp_cache.cache_dir() == tmp_path / "hzd" / "nlp"
    monkeypatch.setenv("HZD_NLP_CACHE_DIR", str(tmp_path / "mine"))
    assert nlp_cache.cache_dir() == tmp_path / "mine"
    monkeypatch.setenv("HZD_NLP_CACHE_DIR", "off")
    assert nlp_cache.cache_dir() is None
    build = Builder()
    assert nlp_cache.load_or_build("toy-1", build, names=NAMES)[2] == "off" and build.calls == 1


def test_old_entries_are_pruned(tmp_path, monkeypatch):
    monkeypatch.setattr(nlp_cache, "MAX_ENTRIES", 2)
    directory = tmp_path / "cache"
    for index in range(3):
        nlp_cache.store(f"toy-{index}", toy_functions(), {}, directory)
    assert len(list(directory.glob("*.json"))) == 2 and len(list(directory.glob("*.casadi"))) == 2
    assert not list(directory.glob("*.tmp")), "no temporary files left behind"


def test_processes_that_miss_together_build_once(tmp_path, model_file, source_file):
    """The second of two concurrent misses waits for the first's build and loads it (flock; threads here)."""
    import threading
    import time

    directory, key = tmp_path / "cache", key_of(model_file, source_file)
    started = threading.Event()

    class SlowBuilder(Builder):
        def __call__(self):
            started.set()
            time.sleep(0.5)
            return super().__call__()

    build = SlowBuilder()
    statuses = []
    first = threading.Thread(target=lambda: statuses.append(
        nlp_cache.load_or_build(key, build, names=NAMES, directory=directory)[2]))
    first.start()
    assert started.wait(10)
    statuses.append(nlp_cache.load_or_build(key, build, names=NAMES, directory=directory)[2])   # waits, then loads
    first.join()
    assert build.calls == 1 and sorted(statuses) == ["hit", "miss"]


def test_a_failed_write_leaves_nothing_behind(tmp_path, monkeypatch):
    def full_disk(path):
        raise RuntimeError("No space left on device")

    monkeypatch.setattr(nlp_cache.ca, "FileSerializer", full_disk)
    directory = tmp_path / "cache"
    build = Builder()
    functions, _, status = nlp_cache.load_or_build("toy-1", build, names=NAMES, directory=directory)
    assert status == "off" and build.calls == 1 and set(functions) == set(NAMES)
    assert [path.name for path in directory.iterdir()] == [".toy-1.lock"], "no temporary or partial entry"
