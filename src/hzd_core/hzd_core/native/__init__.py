"""The compiled 1 kHz tick (``hzd_tick.h``): built from the C files beside this module on first use.

Why compiled: in the running stack the Python tick (read, update, write) costs 150-185 us at the
median, most of it cache misses after the loop slept (the same tick back to back costs ~60 us); the
target is 50 us at p99. The same work in C costs ~5-15 us (``benchmarks/reference_tick.c``).

Build: ``gcc`` compiles every ``*.c`` here into one shared library, cached under
``$HZD_NATIVE_CACHE_DIR`` (default ``~/.cache/hzd/native``) by the SHA-256 of the sources and the
command, so an edited source is rebuilt and concurrent first uses build once (a lock file). No build
step in the workspace: the library always matches the sources it was built from.
``HZD_NATIVE=off`` disables it (the Python tick runs, and says why).

The library is loaded with ``ctypes.PyDLL``: every call holds the GIL, so the loop thread's tick and
the request thread's calls never interleave (see the header).
"""

from __future__ import annotations

import ctypes
import fcntl
import hashlib
import os
import subprocess
from functools import lru_cache
from pathlib import Path

from hzd_core.files import new_file_beside
from hzd_core.native import layout

SOURCE_DIR = Path(__file__).resolve().parent
# -ffp-contract=off: no fused multiply-adds, so each product is rounded as numpy rounds it
COMPILE = ("gcc", "-O2", "-std=gnu11", "-fPIC", "-shared", "-Wall", "-Wextra", "-Wno-format-truncation",
           "-fno-strict-aliasing", "-ffp-contract=off")
LINK = ("-lz", "-lm")


class NativeUnavailable(RuntimeError):
    """The compiled tick cannot be used here (disabled, no compiler, a failed build); the message says why."""


def sources() -> list[Path]:
    return sorted(SOURCE_DIR.glob("*.c")) + sorted(SOURCE_DIR.glob("*.h"))


def cache_dir() -> Path:
    configured = os.environ.get("HZD_NATIVE_CACHE_DIR")
    return Path(configured) if configured else Path.home() / ".cache" / "hzd" / "native"


def build_key() -> str:
    digest = hashlib.sha256(" ".join(COMPILE + LINK).encode())
    for path in sources():
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:20]


def library_path() -> Path:
    """The built library, compiling it first if this exact source has not been built yet."""
    if os.environ.get("HZD_NATIVE", "").lower() in ("off", "0", "no", "false"):
        raise NativeUnavailable("disabled by HZD_NATIVE=off")
    directory = cache_dir()
    target = directory / f"libhzd_tick-{build_key()}.so"
    if target.exists():
        return target
    try:
        directory.mkdir(parents=True, exist_ok=True)
        with open(directory / ".lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)          # concurrent first uses build once
            if not target.exists():
                _compile(target)
    except OSError as error:
        raise NativeUnavailable(f"cannot build the compiled tick in {directory}: {error}") from None
    return target


def _compile(target: Path) -> None:
    c_files = [str(path) for path in sources() if path.suffix == ".c"]
    partial = new_file_beside(target, ".so.partial")   # readable by whoever shares the cache, as the umask says
    try:
        result = subprocess.run([*COMPILE, "-o", partial, *c_files, *LINK], capture_output=True, text=True)
    except FileNotFoundError:
        os.unlink(partial)
        raise NativeUnavailable("no C compiler (gcc) on this machine") from None
    if result.returncode != 0:
        os.unlink(partial)
        raise NativeUnavailable(f"the compiled tick failed to build:\n{result.stderr.strip()}")
    os.replace(partial, target)                      # atomic: a reader never sees half a library


@lru_cache(maxsize=1)
def library() -> ctypes.PyDLL:
    """The loaded library with its signatures declared and its struct layout checked."""
    lib = ctypes.PyDLL(str(library_path()))
    _declare(lib)
    sizes = (ctypes.c_int64 * len(layout.MIRRORS))()
    lib.hzd_layout_sizes(sizes)
    for mirror, size in zip(layout.MIRRORS, sizes, strict=True):
        if ctypes.sizeof(mirror) != size:
            raise NativeUnavailable(f"hzd_core.native.layout.{mirror.__name__} is {ctypes.sizeof(mirror)} bytes, "
                                    f"the library's struct {size}: the mirror does not match hzd_tick.h")
    return lib


def available() -> tuple[bool, str]:
    """(True, "") or (False, why not)."""
    try:
        library()
    except NativeUnavailable as error:
        return False, str(error)
    return True, ""


def _declare(lib) -> None:
    p = ctypes.POINTER
    double, u32, u64, u16 = ctypes.c_double, ctypes.c_uint32, ctypes.c_uint64, ctypes.c_uint16
    signatures = {
        "hzd_decode_state": (ctypes.c_int, [p(layout.Protocol), ctypes.c_char_p, ctypes.c_size_t, double,
                                            p(layout.State)]),
        "hzd_encode_command": (ctypes.c_int, [p(layout.Protocol), ctypes.c_char_p, u32, u64, ctypes.c_int, u32,
                                              u32, u32, p(double)]),
        "hzd_driver_init": (None, [p(layout.Driver), p(layout.Protocol)]),
        "hzd_driver_configure": (None, [p(layout.Driver), ctypes.c_int, u32, u16, u32]),
        "hzd_driver_activate": (None, [p(layout.Driver)]),
        "hzd_driver_deactivate": (None, [p(layout.Driver)]),
        "hzd_driver_now": (double, [p(layout.Driver)]),
        "hzd_driver_read": (ctypes.c_int, [p(layout.Driver)]),
        "hzd_driver_state_is_stale": (ctypes.c_int, [p(layout.Driver), double]),
        "hzd_driver_write": (ctypes.c_int, [p(layout.Driver), p(double)]),
        "hzd_controller_init": (None, [p(layout.Controller), p(layout.Config), p(layout.Gait)]),
        "hzd_controller_set_config": (None, [p(layout.Controller), p(layout.Config)]),
        "hzd_controller_request_gait": (None, [p(layout.Controller), p(layout.Gait)]),
        "hzd_controller_reset": (None, [p(layout.Controller)]),
        "hzd_controller_fault": (None, [p(layout.Controller), ctypes.c_char_p]),
        "hzd_controller_update": (None, [p(layout.Controller), p(layout.State), double, p(double), p(layout.Info)]),
        "hzd_tick": (ctypes.c_int, [p(layout.TickContext)]),
        "hzd_layout_sizes": (None, [p(ctypes.c_int64)]),
    }
    for name, (restype, argtypes) in signatures.items():
        function = getattr(lib, name)
        function.restype, function.argtypes = restype, argtypes
