"""Generic code asks a robot's descriptor (hzd_core.robots) and never names a robot: no string literal equal
to a registered robot's name in the generic packages' modules, outside the robots' own modules and the
registry. The modules that still name one are listed with the reason, and each entry must still be true,
so the list only shrinks."""

from __future__ import annotations

import ast
from fnmatch import fnmatch
from pathlib import Path

from hzd_core.robots import robot_names

SRC = Path(__file__).resolve().parents[1] / "src"
GENERIC_PACKAGES = ("hzd_core/hzd_core", "hzd_controller/hzd_controller", "hzd_planner/hzd_planner",
                    "hzd_logging/hzd_logging", "hzd_bringup/hzd_bringup", "hzd_ros/hzd_ros")

# A robot's own modules and the registry: naming the robot is their job.
ROBOT_HOMES = {
    "hzd_core/hzd_core/robots.py": "the registry (the default robot of a request that names none)",
    "hzd_core/hzd_core/models/*": "the packaged robots' parameter files and descriptors",
    "hzd_core/hzd_core/amber3m/*": "AMBER-3M's own modules (its descriptor's settings, a synthetic AMBER-3M gait)",
    "hzd_core/hzd_core/atalante/*": "the exoskeleton's own modules (its model, planner, libraries, study)",
}

# Generic modules that still name a robot: each is work left, not a licence.
STILL_NAMING: dict[str, str] = {}


def generic_modules():
    for package in GENERIC_PACKAGES:
        for path in sorted((SRC / package).rglob("*.py")):
            yield path.relative_to(SRC).as_posix(), path


def robot_literals(path: Path, names) -> list[str]:
    """``line: 'name'`` for every string constant of ``path`` that is a robot's name."""
    tree = ast.parse(path.read_text(), filename=str(path))
    return sorted(f"{node.lineno}: {node.value!r}" for node in ast.walk(tree)
                  if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in names)


def is_home(module: str) -> bool:
    return any(fnmatch(module, pattern) for pattern in ROBOT_HOMES)


def test_no_generic_module_names_a_robot():
    names = set(robot_names())
    offenders = {module: hits for module, path in generic_modules()
                 if not is_home(module) and module not in STILL_NAMING and (hits := robot_literals(path, names))}
    assert not offenders, ("generic modules name a robot; ask its descriptor (hzd_core.robots.robot(gait.robot)) "
                           f"instead: {offenders}")


def test_the_list_of_modules_still_naming_a_robot_only_shrinks():
    names = set(robot_names())
    modules = dict(generic_modules())
    stale = sorted(module for module in STILL_NAMING
                   if module not in modules or is_home(module) or not robot_literals(modules[module], names))
    assert not stale, f"these modules no longer name a robot: remove them from STILL_NAMING: {stale}"


def test_the_scan_sees_a_robot_name_and_ignores_prose(tmp_path):
    sample = tmp_path / "sample.py"
    sample.write_text('"""Walks amber3m gaits."""\nif gait.robot == "atalante":\n    label = f"{gait.robot}"\n')
    assert robot_literals(sample, {"amber3m", "atalante"}) == ["2: 'atalante'"]
    assert is_home("hzd_core/hzd_core/atalante/model.py") and not is_home("hzd_core/hzd_core/evaluation/gap.py")
    assert not is_home("hzd_core/hzd_core/flat_foot/gait.py") and not is_home("hzd_core/hzd_core/planar/model.py")
