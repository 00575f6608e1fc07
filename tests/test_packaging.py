"""ROS 2 conventions: package.xml format 3 whose dependencies rosdep resolves and match the imports both ways,
executables where `ros2 run` looks, ROS-free core, the licence."""

import ast
import itertools
import re
import subprocess
import sys
import xml.etree.ElementTree as ElementTree
from importlib import metadata
from pathlib import Path

import pytest
import yaml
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


# Every dependency a package.xml may name, looked up in ros/rosdistro (rosdep keys, Jazzy's ROS packages),
# and the import names (or C headers) each provides: the one table from imports to package.xml.
CHECKED = yaml.safe_load((REPO / "ros2_ws" / "rosdep_keys.yaml").read_text())
WORKSPACE = {path.name for path in PACKAGES}
PROVIDED_BY = ({name: key for key, entry in CHECKED["keys"].items() for name in entry["imports"]}
               | {name: name for name in CHECKED["ros_packages"].keys() | WORKSPACE})
UNKEYED = set(CHECKED["unkeyed"])
# headers of the C library and POSIX: no dependency of their own
LIBC_HEADERS = {"errno.h", "math.h", "netinet/in.h", "poll.h", "stdarg.h", "stddef.h", "stdint.h", "stdio.h",
                "string.h", "sys/socket.h", "time.h"}
PYTHON_PACKAGES = [p for p in PACKAGES if (p / "setup.py").exists()]


def dependencies(package, *tags: str) -> set[str]:
    root = ElementTree.parse(package / "package.xml").getroot()
    return {element.text for tag in tags for element in root.iter(tag)}


def python_imports(paths) -> set[str]:
    """Top-level names of the absolute imports in the Python files ``paths``."""
    names = set()
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names - set(sys.stdlib_module_names)


def local_modules(directory) -> set[str]:
    """Modules a test directory holds itself (importable as top-level names from there)."""
    modules = {path.stem for path in directory.glob("*.py")}
    return modules | {path.parent.name for path in directory.glob("*/__init__.py")}


def c_includes(directory) -> set[str]:
    """The system headers (``#include <...>``) of the C sources under ``directory``, libc's excepted."""
    headers = set()
    for path in [*directory.rglob("*.c"), *directory.rglob("*.h")]:
        headers |= set(re.findall(r"^\s*#\s*include\s*<([^>]+)>", path.read_text(), re.MULTILINE))
    return headers - LIBC_HEADERS


def launched_packages(package) -> set[str]:
    """Packages whose executables the package's launch files start (``node: {pkg: ...}``)."""
    names = set()
    for path in (package / "launch").glob("*.yaml"):
        names |= set(re.findall(r"^\s*-?\s*pkg:\s*([A-Za-z0-9_]+)", path.read_text(), re.MULTILINE))
    return names


# A workspace package that code reaches through an entry point, not an import: package -> {dependency:
# the plugin name that the package's code selects (a string literal) and the dependency's setup.py registers}.
PLUGINS = {"hzd_controller": {"amber_driver": "amber_udp"}}


def string_literals(paths) -> set[str]:
    return {node.value for path in paths for node in ast.walk(ast.parse(path.read_text(), str(path)))
            if isinstance(node, ast.Constant) and isinstance(node.value, str)}


def registered_plugins(package) -> set[str]:
    """Names the package's setup.py registers in entry-point groups other than console_scripts."""
    groups = setup_keyword(package / "setup.py", "entry_points") or {}
    return {line.split("=")[0].strip() for group, lines in groups.items() if group != "console_scripts"
            for line in lines}


def plugin_dependencies(package) -> set[str]:
    literals = string_literals((package / package.name).rglob("*.py"))
    return {dependency for dependency, plugin in PLUGINS.get(package.name, {}).items()
            if plugin in literals and plugin in registered_plugins(REPO / "src" / dependency)}


def keys(names: set[str], package) -> set[str]:
    """The package.xml dependencies that provide the import names ``names`` (unkeyed PyPI-only names drop out)."""
    unknown = sorted(names - PROVIDED_BY.keys() - UNKEYED)
    assert not unknown, (f"{package.name} imports {unknown}, which ros2_ws/rosdep_keys.yaml does not list: look up "
                         "its rosdep key in ros/rosdistro (rosdep/*.yaml) and add it there")
    return {PROVIDED_BY[name] for name in names - UNKEYED} - {package.name}


def depends_on(package_name: str) -> set[str]:
    """Workspace packages that need ``package_name`` to run (exec_depend or depend, recursively)."""
    runs_with = {path.name: dependencies(path, "depend", "exec_depend") & WORKSPACE for path in PACKAGES}
    found, grown = set(), True
    while grown:
        grown = False
        for name, needs in runs_with.items():
            if name not in found and needs & (found | {package_name}):
                found.add(name)
                grown = True
    return found


def used(package) -> dict[str, set[str]]:
    """What the package's sources need, by package.xml category: run (its modules, compiled C sources, launch
    files and the plugins its code selects), build (setup.py) and test (its test/ only, beyond what it runs
    with). A test import of a package that itself depends on this one drops out: colcon orders packages by
    every category, so that test_depend would be a cycle it refuses."""
    run = keys(python_imports((package / package.name).rglob("*.py")), package)
    run |= keys(c_includes(package / package.name), package) | launched_packages(package) - {package.name}
    run |= plugin_dependencies(package)
    test_directory = package / "test"
    test = keys(python_imports(test_directory.rglob("*.py")) - local_modules(test_directory)
                - local_modules(REPO / "tests"), package)
    return {"run": run, "build": keys(python_imports([package / "setup.py"]), package),
            "test": test - run - depends_on(package.name)}


def declared(package) -> dict[str, set[str]]:
    return {"run": dependencies(package, "depend", "exec_depend"),
            "build": dependencies(package, "depend", "build_depend", "buildtool_depend"),
            "test": dependencies(package, "test_depend")}


TAGS = {"run": "exec_depend", "build": "buildtool_depend", "test": "test_depend"}


@pytest.mark.parametrize("package", PACKAGES, ids=lambda path: path.name)
def test_every_declared_dependency_resolves(package):
    """rosdep resolves every key (checked in ros/rosdistro: ros2_ws/rosdep_keys.yaml) or it is a workspace package."""
    names = dependencies(package, "depend", "exec_depend", "build_depend", "buildtool_depend", "test_depend")
    unresolved = sorted(names - CHECKED["keys"].keys() - CHECKED["ros_packages"].keys() - WORKSPACE)
    assert not unresolved, (f"{package.name}/package.xml declares {unresolved}: no rosdep key or Jazzy package "
                            "listed in ros2_ws/rosdep_keys.yaml")


@pytest.mark.parametrize("package", PYTHON_PACKAGES, ids=lambda path: path.name)
def test_package_xml_declares_what_the_code_imports(package):
    needed, have = used(package), declared(package)
    missing = [f"{package.name}/package.xml lacks <{TAGS[category]}> {sorted(needed[category] - have[category])}"
               for category in needed if needed[category] - have[category]]
    assert not missing, "\n".join(missing)


@pytest.mark.parametrize("package", PYTHON_PACKAGES, ids=lambda path: path.name)
def test_package_xml_declares_nothing_the_code_does_not_use(package):
    needed, have = used(package), declared(package)
    unused = [f"{package.name}/package.xml declares <{TAGS[category]}> {sorted(have[category] - needed[category])}, "
              "which none of its code uses" for category in have if have[category] - needed[category]]
    cycle = sorted(have["test"] & depends_on(package.name))
    assert not cycle, f"{package.name}/package.xml: test_depend {cycle} depend on {package.name}, a cycle for colcon"
    assert not unused, "\n".join(unused)


def test_interface_package_declares_what_it_generates_from():
    """hzd_interfaces: every dependency is a find_package or an exported dependency of its CMakeLists.txt or a
    message package its interface files use, and each of those is declared."""
    package = REPO / "src" / "hzd_interfaces"
    cmake = (package / "CMakeLists.txt").read_text()
    needed = set(re.findall(r"find_package\((\w+)", cmake))
    needed |= {name for names in re.findall(r"ament_export_dependencies\(([^)]*)\)", cmake) for name in names.split()}
    for path in [*package.glob("msg/*.msg"), *package.glob("srv/*.srv"), *package.glob("action/*.action")]:
        needed |= set(re.findall(r"^\s*(\w+)/\w+", path.read_text(), re.MULTILINE))
    have = dependencies(package, "depend", "exec_depend", "build_depend", "buildtool_depend", "test_depend")
    assert have == needed, (f"hzd_interfaces/package.xml: missing {sorted(needed - have)}, "
                            f"unused {sorted(have - needed)}")


def test_every_checked_key_is_declared_somewhere():
    """The list holds what the packages declare, no more: a key dropped from every package.xml leaves it."""
    names = set().union(*(dependencies(package, "depend", "exec_depend", "build_depend", "buildtool_depend",
                                       "test_depend") for package in PACKAGES))
    stale = sorted((CHECKED["keys"].keys() | CHECKED["ros_packages"].keys()) - names)
    assert not stale, f"ros2_ws/rosdep_keys.yaml lists {stale}, which no package.xml declares"


def test_unkeyed_imports_come_from_requirements():
    """An import with no rosdep key is installed by ros2_ws/requirements.txt, the PyPI path's only source."""
    requirements = {re.split(r"[=<>\[ ]", line)[0].lower()
                    for line in (REPO / "ros2_ws" / "requirements.txt").read_text().splitlines()
                    if line.strip() and not line.startswith("#")}
    missing = sorted(entry["pip"] for entry in CHECKED["unkeyed"].values() if entry["pip"].lower() not in requirements)
    assert not missing, f"{missing}: no rosdep key and not in ros2_ws/requirements.txt"


PIP_CHAINS = [chain for entry in CHECKED["keys"].values() for chain in entry.get("via", {}).values()]


@pytest.mark.parametrize("chain", PIP_CHAINS, ids=lambda chain: " > ".join(chain))
def test_pip_requirement_chains_hold(chain):
    """A name a key installs only as a requirement of its pip package: each link requires the next."""
    for distribution, requirement in itertools.pairwise(chain):
        requires = [re.split(r"[=<>!~;\[ (]", line)[0].lower() for line in metadata.requires(distribution) or []]
        assert requirement.lower() in requires, f"{distribution} no longer requires {requirement}: declare its own key"


def test_checked_keys_name_their_source():
    assert re.fullmatch(r"[0-9a-f]{40}", CHECKED["rosdistro_commit"]), CHECKED["rosdistro_commit"]
    assert re.fullmatch(r"\d{4}-\d{2}-\d{2}", str(CHECKED["checked"])), CHECKED["checked"]
    for key, entry in CHECKED["keys"].items():
        assert entry["file"] in ("rosdep/base.yaml", "rosdep/python.yaml"), key
        assert re.fullmatch(r"(apt|pip) \S+( \S+)*", entry["ubuntu"]), key


def test_colcon_orders_the_workspace():
    """colcon orders packages by every dependency category (test_depend included): no cycle."""
    result = subprocess.run([str(Path(sys.executable).with_name("colcon")), "--log-base", "/dev/null", "list",
                             "--topological-order", "--names-only", "--base-paths", "src"],
                            capture_output=True, text=True, cwd=REPO)
    assert result.returncode == 0, result.stderr
    assert set(result.stdout.split()) == WORKSPACE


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
