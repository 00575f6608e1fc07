"""Test environment for hzd_logging: local-only DDS on this package's domain ids (40-49), the ament
index pointing at the venv (and the workspace install, for hzd_interfaces), and helpers shared by
the tests: subprocess environments, a synthetic-run bag, a rosbags decoder built only from schemas."""

from __future__ import annotations

import os
import sys
import sysconfig
from pathlib import Path

import pytest

PACKAGE_ROOT = Path(__file__).resolve().parents[1]
REPO_ROOT = PACKAGE_ROOT.parents[1]
VENV = Path(sys.prefix)
INSTALL = REPO_ROOT / "ros2_ws" / "install"


def _prepend(variable: str, *paths) -> None:
    existing = [p for p in os.environ.get(variable, "").split(os.pathsep) if p]
    wanted = [str(p) for p in paths if Path(p).exists() and str(p) not in existing]
    os.environ[variable] = os.pathsep.join(wanted + existing)


# Must happen before rclpy.init(): the rmw reads these once.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", "40")
os.environ["ROS_PYTHON_CHECK_FIELDS"] = "1"
_prepend("AMENT_PREFIX_PATH", VENV, INSTALL / "hzd_interfaces")
_interfaces_site = INSTALL / "hzd_interfaces" / "lib" / f"python{sysconfig.get_python_version()}" / "site-packages"
_prepend("PYTHONPATH", PACKAGE_ROOT, _interfaces_site)
# importlib import mode (pytest.ini): put this folder on sys.path for logging_support
for _path in (str(_interfaces_site), str(PACKAGE_ROOT), str(Path(__file__).parent)):
    if Path(_path).exists() and _path not in sys.path:
        sys.path.insert(0, _path)


def _contexts():
    """make(domain_id) -> an rclpy context of its own; every context made is shut down after."""
    import rclpy
    from rclpy.context import Context

    contexts = []

    def make(domain_id: int):
        context = Context()
        rclpy.init(context=context, domain_id=domain_id)
        contexts.append(context)
        return context

    yield make
    for context in contexts:
        rclpy.try_shutdown(context=context)


@pytest.fixture
def make_context():
    """make_context(domain_id) -> an rclpy context of its own, shut down after the test."""
    yield from _contexts()


@pytest.fixture(scope="module")
def make_module_context():
    """make_module_context(domain_id) -> an rclpy context of its own, shut down after the module."""
    yield from _contexts()
