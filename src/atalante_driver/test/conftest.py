"""Shared fixtures: real UDP sockets on 127.0.0.1, and ROS isolation for the node test."""

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
# The tests run against the source tree (PYTHONPATH=src/hzd_core:src/atalante_driver) or an install.
for package in ("hzd_core", "atalante_driver"):
    path = str(ROOT / "src" / package)
    if path not in sys.path:
        sys.path.insert(0, path)

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", "50")
