"""ROS 2 conventions: package.xml format 3, executables where `ros2 run` looks, ROS-free core."""

import ast
import subprocess
import sys
import xml.etree.ElementTree as ElementTree

import pytest
from support import REPO

PACKAGES = sorted(path.parent for path in (REPO / "src").glob("*/package.xml"))
INSTALL = REPO / "ros2_ws" / "install"


@pytest.mark.parametrize("package", PACKAGES, ids=lambda path: path.name)
def test_package_xml_is_format_3(package):
    root = ElementTree.parse(package / "package.xml").getroot()
    assert root.get("format") == "3"
    assert root.findtext("name") == package.name
    assert root.find("export/build_type").text in ("ament_python", "ament_cmake")


@pytest.mark.parametrize("package", [p for p in PACKAGES if (p / "setup.py").exists()], ids=lambda path: path.name)
def test_console_scripts_install_to_lib_package(package):
    setup_text = (package / "setup.py").read_text()
    config = (package / "setup.cfg").read_text()
    assert f"install_scripts=$base/lib/{package.name}" in config
    for line in setup_text.splitlines():
        line = line.strip().strip("',\"")
        if "=" in line and ":main" in line:
            name = line.split("=")[0].strip()
            assert (INSTALL / package.name / "lib" / package.name / name).exists(), (
                f"{name} of {package.name} is not installed where `ros2 run` looks; run `make setup`"
            )


def test_core_never_imports_rclpy():
    """Import every module of hzd_core and check that rclpy was not pulled in."""
    code = (
        "import importlib, pkgutil, sys, hzd_core\n"
        "for module in pkgutil.walk_packages(hzd_core.__path__, 'hzd_core.'):\n"
        "    importlib.import_module(module.name)\n"
        "print('rclpy' in sys.modules)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "False"


# import name -> the package.xml dependency that provides it (rosdep keys; the PyPI-only ones are
# installed by ros2_ws/requirements.txt and named here as their ROS/rosdep counterparts)
PROVIDED_BY = {"numpy": "python3-numpy", "scipy": "python3-scipy", "yaml": "python3-yaml",
               "matplotlib": "python3-matplotlib",
               "casadi": "casadi", "mujoco": "mujoco", "pinocchio": "pinocchio", "ray": "python3-ray",
               "mcap": "python3-mcap", "mcap_ros2": "python3-mcap-ros2", "hypothesis": "python3-hypothesis",
               "foxglove": "python3-foxglove-sdk"}


def imported_packages(package) -> set[str]:
    """Top-level names the package's own modules import (absolute imports, stdlib excluded)."""
    import ast

    names = set()
    for path in (package / package.name).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return {name for name in names if name not in sys.stdlib_module_names and name != package.name}


@pytest.mark.parametrize("package", [p for p in PACKAGES if (p / p.name).is_dir()], ids=lambda path: path.name)
def test_package_xml_declares_what_the_code_imports(package):
    root = ElementTree.parse(package / "package.xml").getroot()
    declared = {element.text for tag in ("depend", "exec_depend") for element in root.iter(tag)}
    missing = sorted(PROVIDED_BY.get(name, name) for name in imported_packages(package)
                     if PROVIDED_BY.get(name, name) not in declared)
    assert not missing, f"{package.name}/package.xml does not declare {missing}"


# The licence of the repository (LICENSE) and of every package: the SPDX identifier package.xml and
# setup.py declare, and the title line the LICENSE file of that licence has.
LICENCE = "Apache-2.0"
LICENCE_TITLE = "Apache License\n                           Version 2.0, January 2004"


def test_the_repository_has_the_licence_file():
    text = (REPO / "LICENSE").read_text()
    assert LICENCE_TITLE in text[:200], f"LICENSE is not the {LICENCE} text"
    assert "TERMS AND CONDITIONS FOR USE, REPRODUCTION, AND DISTRIBUTION" in text


@pytest.mark.parametrize("package", PACKAGES, ids=lambda path: path.name)
def test_package_xml_declares_the_licence(package):
    licences = [element.text for element in ElementTree.parse(package / "package.xml").getroot().iter("license")]
    assert licences == [LICENCE], f"{package.name}/package.xml declares {licences}, the repository is {LICENCE}"


def setup_keyword(path, name: str):
    """The literal value of keyword ``name`` in the ``setup(...)`` call of a setup.py (None: not given)."""
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "setup":
            for keyword in node.keywords:
                if keyword.arg == name:
                    return ast.literal_eval(keyword.value)
    return None


@pytest.mark.parametrize("package", [p for p in PACKAGES if (p / "setup.py").exists()], ids=lambda path: path.name)
def test_setup_py_declares_the_licence(package):
    licence = setup_keyword(package / "setup.py", "license")
    assert licence == LICENCE, f"{package.name}/setup.py declares license={licence!r}, the repository is {LICENCE}"
