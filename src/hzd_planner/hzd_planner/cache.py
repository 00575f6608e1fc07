"""On-disk cache of solved gaits, keyed by the content of the request (no rclpy here).

A repeated request answers at once, also after the planner restarts. Files are written
atomically by ``Gait.save`` (temporary file + rename), so a crash never leaves a torn gait.

An entry is trusted only when it is what this planner wrote: beside ``<key>.yaml`` lies
``<key>.sha256``, the SHA-256 of the file's bytes; on read the file must match it, load as a valid
gait (``Gait.load``: finite arrays of the declared shapes, no aliases, bounded size), be for the
requested robot and weights, have been planned on the robot model this planner has now (content
hash), and agree with itself on that model (``hzd_core.gait_model_check``, every figure: the hash
catches accidents, an edited and re-hashed file fails the figures). Anything else is a miss (logged,
and the entry is moved aside as ``.rejected``): the planner solves again instead of serving an edited,
truncated or stale gait. A failed write (disk full, read-only folder) is logged and answered, never
fatal: the gait is served uncached.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import threading
from pathlib import Path

from hzd_core.files import write_atomic
from hzd_core.gait import Gait
from hzd_core.gait_model_check import check_on_model
from hzd_core.models import model_digest, model_file_for

# Bump when the NLP changes in a way that makes cached gaits stale.
PLANNER_CACHE_VERSION = 4  # 2: Simpson weights of the torque cost; 3: swing and normal-force margins;
#                            4: Atalante S_e not lifted (other local optima)

log = logging.getLogger(__name__)


def default_cache_dir() -> Path:
    root = os.environ.get("HZD_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "hzd")
    return Path(root) / "gaits"


def request_key(content: dict) -> str:
    """Stable hash of what determines the gait: robot, weights, targets, collocation size, subject.

    ``content`` must not contain the time limit: a gait solved with more time is the same gait.
    """
    normalised = {key: _normalise(value) for key, value in sorted(content.items())}
    normalised["cache_version"] = PLANNER_CACHE_VERSION
    text = json.dumps(normalised, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def _normalise(value):
    if isinstance(value, float):
        if math.isnan(value):
            return None
        return round(value, 12)
    if isinstance(value, dict):
        return {key: _normalise(item) for key, item in sorted(value.items())}
    return value


class GaitCache:
    """Solved gaits on disk (``<cache_dir>/<key>.yaml``) plus gaits preloaded from files."""

    def __init__(self, cache_dir: Path):
        self.cache_dir = Path(cache_dir)
        self.cache_dir.mkdir(parents=True, exist_ok=True)
        self._preloaded: dict[str, Gait] = {}
        self._lock = threading.Lock()
        self.last_write_error = ""

    def path_for(self, key: str) -> Path:
        return self.cache_dir / f"{key}.yaml"

    def digest_path_for(self, key: str) -> Path:
        return self.cache_dir / f"{key}.sha256"

    def get(self, key: str, expect: dict | None = None) -> Gait | None:
        """The cached gait for ``key`` if it passes every check (see the module docstring), else None.

        ``expect``: request fields the gait must agree with (``robot``, ``w1``, ``w2``)."""
        with self._lock:
            if key in self._preloaded:
                return self._preloaded[key]
        path = self.path_for(key)
        if not path.exists():
            return None
        try:
            gait = self._checked(key, path, expect or {})
        except Exception as error:  # noqa: BLE001 -- a damaged or foreign cache entry is a miss, not a crash
            log.warning("rejecting cached gait %s: %s", path, error)
            self._set_aside(key)
            return None
        return gait

    def _checked(self, key: str, path: Path, expect: dict) -> Gait:
        recorded = self.digest_path_for(key).read_text().strip() if self.digest_path_for(key).exists() else ""
        actual = hashlib.sha256(path.read_bytes()).hexdigest()
        if recorded != actual:
            raise ValueError("its content does not match the hash this planner recorded (edited or truncated)")
        gait = Gait.load(path)
        if "robot" in expect and gait.robot != expect["robot"]:
            raise ValueError(f"it is a gait for {gait.robot!r}, not {expect['robot']!r}")
        for weight in ("w1", "w2"):
            stored = float(gait.weights.get(weight, math.nan))
            if weight in expect and not math.isclose(stored, float(expect[weight]), rel_tol=1e-9, abs_tol=1e-12):
                raise ValueError(f"its {weight} = {stored} differs from the request's {expect[weight]}")
        model_file = model_file_for(gait.robot)
        if gait.model_sha256 and gait.model_sha256 != model_digest(model_file):
            raise ValueError("it was planned on another version of the robot model")
        check_on_model(gait, model_file, complete=True)      # the planner writes only gaits that carry every figure
        return gait

    def _set_aside(self, key: str) -> None:
        for path in (self.path_for(key), self.digest_path_for(key)):
            try:
                os.replace(path, path.with_name(path.name + ".rejected"))
            except OSError:
                pass

    def put(self, key: str, gait: Gait) -> Path | None:
        """Store a solved gait; None (logged) when the disk refuses: the caller still has the gait."""
        try:
            path = gait.save(self.path_for(key))
            digest = hashlib.sha256(path.read_bytes()).hexdigest()
            write_atomic(self.digest_path_for(key), digest + "\n")
            return path
        except OSError as error:
            log.error("could not cache gait %s in %s: %s", key, self.cache_dir, error)
            self.last_write_error = f"{type(error).__name__}: {error}"
            return None

    def preload(self, key: str, gait: Gait) -> None:
        with self._lock:
            self._preloaded[key] = gait

    def __len__(self) -> int:
        return len(self._preloaded) + len(list(self.cache_dir.glob("*.yaml")))
