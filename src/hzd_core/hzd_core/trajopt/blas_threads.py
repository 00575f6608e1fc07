"""One-thread OpenBLAS around a block of work, for the OpenBLAS that numpy or CasADi loaded.

Why: this process has two OpenBLAS pools -- numpy's, and the one CasADi's MUMPS uses -- each with a
thread per core. On the 2-core machine their idle workers spin (``sched_yield``) after every call and
take the core the solve needs: a 1.58 m wearer's paper-weight solve spent 12.8 s of system time in 18 s
of IPOPT, and ran 8 % faster with CasADi's pool on one thread (85 against 91 ms an iteration; MUMPS's
fronts are at most ~100 rows since the impact Jacobian is no longer lifted, too small to share). With
one thread the planner also leaves the other core to the 1 kHz controller beside it.
"""

from __future__ import annotations

import contextlib
import ctypes

_SETTERS = (("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
            ("openblas_get_num_threads64_", "openblas_set_num_threads64_"),
            ("openblas_get_num_threads", "openblas_set_num_threads"))
_found: dict[str, tuple] = {}


def openblas(owner: str):
    """(get, set) of the thread count of the OpenBLAS loaded from a path containing ``owner`` ("numpy",
    "casadi"), or None (not loaded yet, another BLAS, no /proc). Only a found library is remembered: CasADi
    loads its OpenBLAS with the first solver."""
    if owner in _found:
        return _found[owner]
    try:
        with open("/proc/self/maps") as maps:
            paths = {line.split()[-1] for line in maps if "openblas" in line and owner in line}
    except OSError:
        return None
    for path in sorted(paths):
        try:
            library = ctypes.CDLL(path)
        except OSError:
            continue
        for getter, setter in _SETTERS:
            if hasattr(library, getter) and hasattr(library, setter):
                _found[owner] = (getattr(library, getter), getattr(library, setter))
                return _found[owner]
    return None


@contextlib.contextmanager
def single_threaded(owner: str):
    """That OpenBLAS on one thread inside the block, the caller's setting restored after it (a no-op where it
    cannot be found)."""
    functions = openblas(owner)
    if functions is None:
        yield
        return
    get, set_threads = functions
    previous = get()
    set_threads(1)
    try:
        yield
    finally:
        set_threads(previous)
