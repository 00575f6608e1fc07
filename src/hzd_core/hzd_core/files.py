"""Files written atomically (a temporary file beside the target, then a rename) with the user's umask.

A reader never sees a half-written file: the data goes to a new file in the target's folder and
``os.replace`` puts it in place in one step. ``tempfile.mkstemp`` and ``NamedTemporaryFile`` would do
the first part, but they create the file mode 0600 whatever the umask (they are meant for private
scratch files), and the rename keeps that mode: a gait file, a cache entry or a result would be
unreadable to the group a shared workspace is set up for. The temporary file here is created with mode
0666, which the kernel reduces by the umask, so the result is what ``open(path, "w")`` would give.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from pathlib import Path

_ATTEMPTS = 100                    # random names: a clash is astronomically rare; this bounds a broken folder


def new_file_beside(path, suffix: str = ".tmp") -> Path:
    """A new, empty, hidden file in ``path``'s folder, mode ``0666 & ~umask`` (it exists until renamed or removed)."""
    path = Path(path)
    for _ in range(_ATTEMPTS):
        candidate = path.with_name(f".{path.name}.{secrets.token_hex(6)}{suffix}")
        try:
            os.close(os.open(candidate, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666))
        except FileExistsError:
            continue
        return candidate
    raise FileExistsError(f"no free temporary name beside {path} after {_ATTEMPTS} tries")


def write_atomic(path, data: str | bytes) -> Path:
    """Write ``data`` (text as UTF-8) to ``path`` so that a reader sees the old file or the new, never a part."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = new_file_beside(path)
    try:
        temporary.write_bytes(data.encode("utf-8") if isinstance(data, str) else data)
        os.replace(temporary, path)
    except BaseException:
        with contextlib.suppress(OSError):        # a failed write leaves no temporary file behind
            temporary.unlink()
        raise
    return path
