"""Files the stack writes atomically get the mode of any file a user writes: 0666 & ~umask.

mkstemp-style temporary files are 0600 whatever the umask; a gait file renamed from one stayed private
(and the compiled tick, linked over one, stayed unreadable to anyone sharing the cache).
Each case writes under a umask set in this process around the call and reads the mode back.
"""

import contextlib
import os
import stat
from pathlib import Path

import casadi as ca
import pytest
from support import committed_file

from hzd_core.evaluation.library import _write_json_atomic
from hzd_core.files import new_file_beside, write_atomic
from hzd_core.gait import Gait
from hzd_core.native import library_path
from hzd_core.trajopt import nlp_cache
from hzd_core.trajopt.gait_library import GaitLibrary

GAIT_FILE = Path(__file__).resolve().parents[3] / "docs" / "results" / "gaits" / "amber3m_w1_1_w2_0.yaml"
UMASKS = (0o022, 0o077, 0o002, 0o027)


@contextlib.contextmanager
def umask(value: int):
    previous = os.umask(value)
    try:
        yield
    finally:
        os.umask(previous)


def mode_of(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def toy_functions() -> dict:
    x = ca.SX.sym("x", 2)
    return {"square": ca.Function("square", [x], [x**2])}


@pytest.fixture(scope="module")
def gait():
    return Gait.load(committed_file(GAIT_FILE))


WRITERS = {
    "write_atomic text": lambda folder, gait: [write_atomic(folder / "a.txt", "text")],
    "write_atomic bytes": lambda folder, gait: [write_atomic(folder / "a.bin", b"\x00\x01")],
    "Gait.save": lambda folder, gait: [gait.save(folder / "gaits" / "g.yaml")],
    "gait library json": lambda folder, gait: [_write_json_atomic(folder / "library.json", {"cells": []}) or
                                               folder / "library.json"],
    "GaitLibrary.save": lambda folder, gait: [GaitLibrary({}, [], robot="amber3m").save(folder / "lib.npz")],
    "NLP cache entry": lambda folder, gait: _nlp_entry(folder / "nlp"),
}


def _nlp_entry(directory: Path) -> list[Path]:
    header = nlp_cache.store("toy-key", toy_functions(), {"n": 1}, directory)
    assert header is not None, "the NLP cache entry was not written"
    return [header, header.with_suffix(".casadi")]


@pytest.mark.parametrize("mask", UMASKS, ids=oct)
@pytest.mark.parametrize("writer", list(WRITERS))
def test_an_atomically_written_file_follows_the_umask(writer, mask, gait, tmp_path):
    with umask(mask):
        paths = WRITERS[writer](tmp_path, gait)
    assert paths
    for path in paths:
        assert mode_of(path) == 0o666 & ~mask, f"{path.name}: {oct(mode_of(path))} under umask {oct(mask)}"
    assert not list(tmp_path.rglob("*.tmp")), "no temporary file is left behind"


@pytest.mark.parametrize("mask", (0o022, 0o077), ids=oct)
def test_the_compiled_tick_is_a_library_like_any_the_linker_writes(mask, tmp_path, monkeypatch):
    monkeypatch.setenv("HZD_NATIVE_CACHE_DIR", str(tmp_path / "native"))
    with umask(mask):
        library = library_path()
    assert mode_of(library) == 0o777 & ~mask, oct(mode_of(library))
    assert [p.name for p in library.parent.iterdir() if p.name != ".lock"] == [library.name], "no partial file left"


def test_a_rewrite_replaces_the_whole_file_and_a_failed_write_keeps_the_old_one(tmp_path):
    target = write_atomic(tmp_path / "results.json", "old")
    assert write_atomic(target, "new contents") == target and target.read_text() == "new contents"
    with pytest.raises(TypeError):
        write_atomic(target, 42)                          # not text or bytes: nothing is written
    assert target.read_text() == "new contents"
    assert [p.name for p in tmp_path.iterdir()] == ["results.json"], "the temporary file is removed"


def test_temporary_files_are_new_and_hidden_beside_their_target(tmp_path):
    first, second = new_file_beside(tmp_path / "g.yaml"), new_file_beside(tmp_path / "g.yaml")
    assert first != second and first.parent == second.parent == tmp_path
    assert first.name.startswith(".g.yaml.") and first.name.endswith(".tmp") and first.stat().st_size == 0
