"""The documentation: a short README, the docs it links, ROS interfaces that match the code, and figures
that agree with the measurements.

What counts as a figure in README.md (``figures_in``): outside code (fenced blocks and inline code
spans, where numbers are arguments such as ``--steps 20``) and outside the "Fault injection" section
(whose numbers are test-case counts and the inputs the tests try, checked by those tests), every
decimal number (``4.498``), range of them (``0.14-0.33``) or number with a unit of measure
(``40-42 s``, ``35.3 us``, ``95 %``). Plain integers without a unit (step counts, joint counts, the
weights ``(1, 1)``) are not figures. Each figure must appear, with its unit, in docs/performance.md or
in a results file under docs/results (its .md and .json files), so that the README cannot state a
number the measurements do not hold.
"""

import ast
import importlib.util
import re

import pytest
from hzd_bringup.interfaces import NODES
from hzd_bringup.interfaces_doc import DEFAULT_OUTPUT, main, render
from support import REPO

README = REPO / "README.md"
MAX_README_LINES = 200
DOCS = ("docs/getting-started.md", "docs/method.md", "docs/architecture.md", "docs/ros-interfaces.md",
        "docs/performance.md", "docs/hardware.md", "docs/evaluation.md", "docs/robots.md", "CHANGELOG.md", "LICENSE")
PACKAGES = sorted(path.parent for path in (REPO / "src").glob("*/package.xml"))

UNITS = r"(?:ms|us|s|min|h|%|x|kB|MB|GB|GiB|m/s|N m|m|kg)"
NUMBER = r"\d+(?:\.\d+)?(?:-\d+(?:\.\d+)?)?"
FIGURE = re.compile(rf"(?<![\w.\-/^]){NUMBER}(?:\s?{UNITS}(?![\w/]))?")


def test_readme_is_short():
    lines = README.read_text().count("\n")
    assert lines <= MAX_README_LINES, f"README.md has {lines} lines; at most {MAX_README_LINES}: move depth to docs/"


@pytest.mark.parametrize("path", DOCS)
def test_document_exists(path):
    assert (REPO / path).is_file(), f"{path} is missing"
    assert (REPO / path).read_text().strip(), f"{path} is empty"


@pytest.mark.parametrize("package", PACKAGES, ids=lambda path: path.name)
def test_every_package_has_a_readme(package):
    readme = package / "README.md"
    assert readme.is_file(), f"{package.name} has no README.md"
    assert readme.read_text().startswith(f"# {package.name}"), f"{readme} does not start with '# {package.name}'"


def test_readme_links_lead_somewhere():
    text = strip_code(README.read_text())
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text)
    assert targets, "README.md links nothing"
    missing = [target for target in targets if "://" not in target and not (REPO / target).exists()]
    assert not missing, f"README.md links to missing files: {missing}"


def test_readme_keeps_the_fault_injection_table():
    section = readme_section("Fault injection")
    rows = [line for line in section.splitlines() if line.startswith("| `") or line.startswith("| protocol")]
    assert len(rows) >= 10, "the README's Fault injection table lost its rows"


# ------------------------------------------------------------------ ROS interfaces
def test_ros_interfaces_doc_is_what_the_tables_give():
    current = (REPO / DEFAULT_OUTPUT).read_text()
    assert current == render(), "docs/ros-interfaces.md is stale: run python -m hzd_bringup.interfaces_doc"


def test_the_generator_check_tells_a_stale_file(tmp_path, capsys):
    output = tmp_path / "ros-interfaces.md"
    output.write_text(render().replace("controller/state", "controller/old_state"))
    assert main(["--output", str(output), "--check"]) == 1
    assert "stale" in capsys.readouterr().err
    assert main(["--output", str(output)]) == 0
    assert main(["--output", str(output), "--check"]) == 0
    assert output.read_text() == render()


CREATORS = {"create_publisher": "publishes", "create_lifecycle_publisher": "publishes",
            "create_subscription": "subscribes", "create_service": "service"}


def created_endpoints(module: str) -> tuple[set[tuple[str, str]], set[str]]:
    """(kind, name) of every endpoint the module's code creates with a literal name, and every string
    constant in it (names passed through a variable, e.g. a keyword default, are among those)."""
    tree = ast.parse(open(importlib.util.find_spec(module).origin).read())
    endpoints, constants = set(), set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            constants.add(node.value)
        if not isinstance(node, ast.Call):
            continue
        function = node.func
        name = function.attr if isinstance(function, ast.Attribute) else getattr(function, "id", "")
        kind, position = (CREATORS.get(name), 1) if name in CREATORS else (("action", 2) if name == "ActionServer"
                                                                           else (None, 0))
        if kind and len(node.args) > position and isinstance(node.args[position], ast.Constant):
            endpoints.add((kind, node.args[position].value))
    return endpoints, constants


@pytest.mark.parametrize("node", NODES, ids=lambda node: node.executable)
def test_interface_table_matches_the_nodes_code(node):
    created, constants = set(), set()
    for module in node.sources:
        endpoints, strings = created_endpoints(module)
        created |= endpoints
        constants |= strings
    assert created, f"no endpoint found in {node.sources}: the scan no longer reads the node's code"
    documented = {(endpoint.kind, endpoint.name) for endpoint in node.endpoints}
    assert created - documented == set(), f"{node.executable} creates endpoints hzd_bringup.interfaces lacks"
    unknown = {(kind, name) for kind, name in documented - created if name not in constants}
    assert not unknown, f"hzd_bringup.interfaces lists endpoints {node.executable}'s code never names"


@pytest.mark.parametrize("node", NODES, ids=lambda node: node.executable)
def test_machine_dependent_defaults_name_parameters_of_the_node(node):
    names = {spec.name for spec in node.parameters() or ()}
    assert set(node.machine_defaults) <= names, f"{node.executable}: machine_defaults name no parameter"


# ------------------------------------------------------------------ figures
def strip_code(text: str) -> str:
    text = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
    return re.sub(r"`[^`\n]*`", "", text)


def readme_section(title: str, text: str | None = None) -> str:
    text = README.read_text() if text is None else text
    match = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", text, flags=re.S | re.M)
    assert match, f"README.md has no '## {title}' section"
    return match.group(1)


def figures_in(markdown: str) -> list[str]:
    """The figures of a README text, by the rule in this module's docstring."""
    match = re.search(r"^## Fault injection\n.*?(?=^## |\Z)", markdown, flags=re.S | re.M)
    if match:
        markdown = markdown[:match.start()] + markdown[match.end():]
    text = re.sub(r"\]\([^)]*\)", "]", strip_code(markdown))          # link targets are paths
    return [token for token in (m.group(0) for m in FIGURE.finditer(text))
            if "." in token.split()[0] or re.search(rf"\d\s?{UNITS}$", token)]


def missing_figures(markdown: str, measured: str) -> list[str]:
    measured = re.sub(r"\s+", " ", measured)          # a figure may wrap across lines
    return [figure for figure in figures_in(markdown)
            if not re.search(r"(?<![\w.])" + re.escape(figure) + r"(?!\d)", measured)]


def measured_text() -> str:
    results = sorted((REPO / "docs" / "results").rglob("*.md")) + sorted((REPO / "docs" / "results").rglob("*.json"))
    return "\n".join(path.read_text() for path in [REPO / "docs" / "performance.md", *results])


def test_the_figure_rule():
    text = ("A gait in 0.58 s, 6.2-15.7 s cold, p99 35.3 us, 95 % of runs, ratio 4.498, 20 steps of "
            "(1, 1), `--steps 20 --w1 0.5`.\n```\nhzd-plan --time-limit 9.5\n```\n"
            "## Fault injection\n| a | 4 MiB+1 and 50 ms late |\n## Next\nback at 1.5 ms")
    assert figures_in(text) == ["0.58 s", "6.2-15.7 s", "35.3 us", "95 %", "4.498", "1.5 ms"]
    assert missing_figures(text, "0.58 s 6.2-15.7 s 35.3 us 95 % 4.498") == ["1.5 ms"]
    assert missing_figures("took 0.5 s", "took 0.58 s") == ["0.5 s"]


def test_every_figure_in_the_readme_is_measured():
    figures = figures_in(README.read_text())
    assert figures, "README.md states no figure: the rule or the README changed"
    missing = missing_figures(README.read_text(), measured_text())
    assert not missing, (f"README.md states {missing}, found neither in docs/performance.md nor in docs/results: "
                         "quote the measured figure")
