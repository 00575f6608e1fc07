"""On-disk cache of a gait NLP's CasADi Functions, keyed by everything they are built from.

Why: a planner process that starts cold (``hzd-plan``, a planner worker) loads the NLP from here
instead of building it: derivatives, maps and the assembly of the Jacobian and Hessian are done
once per model and formulation, not once per process.

Key: SHA-256 of the model file's bytes, of the source files of the code that builds the NLP, of the
build options, and of the CasADi version (its serialisation format). An edited model or formulation
is a new key, never a stale NLP; nothing is ever special-cased for particular weights (they are
parameters of the NLP, not part of it).

Entry: ``<key>.casadi`` (CasADi's serialisation of the Functions) and ``<key>.json`` (format, key,
names, plain metadata such as the constraint bounds, and the size and SHA-256 of the ``.casadi``
file). Both are written to a temporary file and renamed, so a reader never sees a torn file; processes
that miss the same entry at once build it once (a lock file: the others wait and load it). An
entry that is missing, unreadable, for another key or format, or whose payload does not match its
checksum is a miss: the NLP is rebuilt and the entry rewritten. The checksum is checked before CasADi
parses the payload because its deserialiser is not made to survive arbitrary bytes. A cache that
cannot be written (read-only, disk full) is logged and the built NLP used: never fatal.

Directory: ``$HZD_NLP_CACHE_DIR``, else ``$HZD_CACHE_DIR/nlp`` (the planner's gait cache is
``$HZD_CACHE_DIR/gaits``), else ``$XDG_CACHE_HOME/hzd/nlp``, else ``~/.cache/hzd/nlp``.
``HZD_NLP_CACHE_DIR=off`` turns the cache off.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import logging
import os
import time
from collections.abc import Callable, Iterable
from pathlib import Path

import casadi as ca

from hzd_core.files import new_file_beside

FORMAT = "hzd-nlp-cache 1"
ENVIRONMENT_VARIABLE = "HZD_NLP_CACHE_DIR"
MAX_ENTRIES = 16          # oldest entries beyond this are removed (each is ~10 MB for AMBER)
LOCK_TIMEOUT = 120.0      # s to wait for another process's build of the same entry

log = logging.getLogger(__name__)


def cache_dir() -> Path | None:
    """Where entries live, or None when the cache is off."""
    explicit = os.environ.get(ENVIRONMENT_VARIABLE)
    if explicit is not None:
        return None if explicit.strip().lower() in ("", "off", "0", "no", "none") else Path(explicit)
    if os.environ.get("HZD_CACHE_DIR"):
        return Path(os.environ["HZD_CACHE_DIR"]) / "nlp"
    root = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(root) / "hzd" / "nlp"


def cache_key(name: str, *, model_file, sources: Iterable, options: dict) -> str:
    """``<name>-<hash>`` of the model file's content, the builder's sources, the options and CasADi's version."""
    digest = hashlib.sha256()
    digest.update(Path(model_file).read_bytes())
    for source in sources:
        source = Path(source)
        digest.update(f"\0{source.name}\0".encode())
        digest.update(source.read_bytes())
    digest.update(json.dumps({"options": options, "casadi": ca.__version__, "format": FORMAT},
                             sort_keys=True).encode())
    return f"{name}-{digest.hexdigest()[:32]}"


def load(key: str, names: Iterable[str], directory: Path | None = None) -> tuple[dict, dict] | None:
    """``(functions by name, metadata)`` of a valid entry, or None (a miss; the reason is logged)."""
    directory = cache_dir() if directory is None else Path(directory)
    if directory is None:
        return None
    header_file, payload_file = directory / f"{key}.json", directory / f"{key}.casadi"
    if not header_file.exists():
        return None
    names = list(names)
    try:
        header = json.loads(header_file.read_text())
        if header.get("format") != FORMAT or header.get("key") != key or header.get("names") != names:
            raise ValueError("written for another format, key or set of functions")
        payload = payload_file.read_bytes()
        if len(payload) != header["payload_bytes"] or hashlib.sha256(payload).hexdigest() != header["payload_sha256"]:
            raise ValueError("the payload does not match its checksum (truncated or modified)")
        reader = ca.FileDeserializer(str(payload_file))
        functions = {name: reader.unpack() for name in names}
        if not all(isinstance(function, ca.Function) for function in functions.values()):
            raise ValueError("the payload does not hold CasADi Functions")
        return functions, header["metadata"]
    except Exception as error:  # noqa: BLE001 -- whatever is wrong with an entry, it is rebuilt, never fatal
        log.warning("NLP cache entry %s unusable (%s); rebuilding it", header_file.with_suffix(""), error)
        return None


def store(key: str, functions: dict, metadata: dict, directory: Path | None = None) -> Path | None:
    """Write an entry; its ``.json`` path, or None when it could not be written (logged)."""
    directory = cache_dir() if directory is None else Path(directory)
    if directory is None:
        return None
    temporary = None
    try:
        directory.mkdir(parents=True, exist_ok=True)
        payload_file, header_file = directory / f"{key}.casadi", directory / f"{key}.json"
        temporary = new_file_beside(payload_file)
        writer = ca.FileSerializer(str(temporary))
        for function in functions.values():
            writer.pack(function)
        del writer                                    # flushes and closes the file
        payload = temporary.read_bytes()
        header = {"format": FORMAT, "key": key, "names": list(functions), "casadi": ca.__version__,
                  "payload_bytes": len(payload), "payload_sha256": hashlib.sha256(payload).hexdigest(),
                  "metadata": metadata}
        os.replace(temporary, payload_file)
        temporary = new_file_beside(header_file)
        temporary.write_text(json.dumps(header))
        os.replace(temporary, header_file)
        temporary = None
    except (OSError, RuntimeError, TypeError, ValueError) as error:
        log.warning("NLP cache not written in %s: %s", directory, error)
        return None
    finally:
        if temporary is not None:                     # a failed write leaves no temporary file behind
            with contextlib.suppress(OSError):
                temporary.unlink(missing_ok=True)
    _prune(directory)
    return header_file


def load_or_build(key: str, build: Callable[[], tuple[dict, dict]], *, names: Iterable[str],
                  directory: Path | None = None) -> tuple[dict, dict, str]:
    """``(functions, metadata, status)``: status "hit" (loaded), "miss" (built and stored) or "off" (built only).

    ``build()`` returns ``(functions by name, JSON-able metadata)``.
    """
    names = list(names)
    directory = cache_dir() if directory is None else Path(directory)
    if directory is None:
        return *_built(build, names), "off"
    entry = load(key, names, directory)
    if entry is not None:
        return entry[0], entry[1], "hit"
    # Processes that start together (a planner's workers) would all build the same NLP at once on the
    # same cores: the first builds and stores it, the others wait for it and load it.
    with _build_lock(directory, key):
        entry = load(key, names, directory)
        if entry is not None:
            return entry[0], entry[1], "hit"
        functions, metadata = _built(build, names)
        stored = store(key, functions, metadata, directory)
    return functions, metadata, "miss" if stored is not None else "off"


def _built(build, names) -> tuple[dict, dict]:
    functions, metadata = build()
    if set(functions) != set(names):
        raise ValueError(f"build() gave {sorted(functions)}, expected {sorted(names)}")
    return {name: functions[name] for name in names}, metadata


@contextlib.contextmanager
def _build_lock(directory: Path, key: str):
    """An exclusive lock (flock, released when its holder exits) on one key; none if it cannot be had in time."""
    handle = None
    try:
        directory.mkdir(parents=True, exist_ok=True)
        handle = open(directory / f".{key}.lock", "a")      # noqa: SIM115 -- held for the duration of the block
        deadline = time.monotonic() + LOCK_TIMEOUT
        while True:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() > deadline:       # a holder that hangs must not stop this process
                    log.warning("NLP cache: %s is locked for over %.0f s; building without the lock", key, LOCK_TIMEOUT)
                    break
                time.sleep(0.05)
    except OSError:
        pass                                           # no lock where none can be made (read-only, no flock)
    try:
        yield
    finally:
        if handle is not None:
            handle.close()                             # releases the lock


def _prune(directory: Path) -> None:
    """Keep the MAX_ENTRIES most recently written entries (old formulations pile up otherwise)."""
    try:
        headers = sorted(directory.glob("*.json"), key=lambda path: path.stat().st_mtime, reverse=True)
        for header in headers[MAX_ENTRIES:]:
            for path in (header, header.with_suffix(".casadi"), header.with_name(f".{header.stem}.lock")):
                path.unlink(missing_ok=True)
    except OSError:
        pass
