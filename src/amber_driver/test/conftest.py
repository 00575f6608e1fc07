"""Shared fixtures: real UDP sockets on 127.0.0.1, and ROS isolation for the node test.

(pytest runs with --import-mode=importlib: test modules cannot import each other, so shared
helpers are fixtures here.)
"""

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
# The tests run against the source tree (PYTHONPATH=src/hzd_core:src/amber_driver) or an install.
for package in ("hzd_core", "amber_driver"):
    path = str(ROOT / "src" / package)
    if path not in sys.path:
        sys.path.insert(0, path)

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", "21")


@pytest.fixture
def source_environment():
    """Environment for child processes: the source folders on PYTHONPATH, ROS kept on this machine."""
    paths = [str(ROOT / "src" / "hzd_core"), str(ROOT / "src" / "amber_driver"), os.environ.get("PYTHONPATH", "")]
    return dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in paths if p))
