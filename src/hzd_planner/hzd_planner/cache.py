"""On-disk cache of solved gaits, keyed by the content of the request (no rclpy here).

A repeated request answers at once, also after the planner restarts. Files are written
atomically by ``Gait.save`` (temporary file + rename), so a crash never leaves a torn gait.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import threading
from pathlib import Path

from hzd_core.gait import Gait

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

    def path_for(self, key: str) -> Path:
        return self.cache_dir / f"{key}.yaml"

    def get(self, key: str) -> Gait | None:
        with self._lock:
            if key in self._preloaded:
                return self._preloaded[key]
        path = self.path_for(key)
        if not path.exists():
            return None
        try:
            return Gait.load(path)
        except Exception as error:  # a damaged cache entry is a miss, not a crash
            log.warning("ignoring unreadable cached gait %s: %s", path, error)
            return None

    def put(self, key: str, gait: Gait) -> Path:
        return gait.save(self.path_for(key))

    def preload(self, key: str, gait: Gait) -> None:
        with self._lock:
            self._preloaded[key] = gait

    def __len__(self) -> int:
        return len(self._preloaded) + len(list(self.cache_dir.glob("*.yaml")))
