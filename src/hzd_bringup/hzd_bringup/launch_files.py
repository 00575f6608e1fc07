"""The stack's launch files, read without ``ros2 launch``: ROS 2's YAML launch format, a subset.

The files under ``hzd_bringup/launch/`` are ordinary ROS 2 YAML launch files (``ros2 launch
hzd_bringup amber_sim.launch.yaml`` runs them on a full Jazzy install). The PyPI wheels have no
``launch`` package, so this module reads the same files into :class:`LaunchedProcess` entries
(``hzd-launch`` runs them; the demo starts its processes from them in its own order). Only tags,
attributes and substitutions of the ROS 2 format are accepted, and only these (anything else is refused
with its place in the file, so a file that runs here runs under ``ros2 launch``):

    launch:                      a list of the entries below
      - arg:     name, default, description
      - include: file, arg (a list of name/value)
      - node:    pkg, exec, name, namespace, param (a list of name/value, or from: a params file),
                 remap (a list of from/to), args (extra command line, split on spaces), output
    substitutions: $(var NAME), $(env NAME [DEFAULT]), $(find-pkg-share PKG), $(dirname)
"""

from __future__ import annotations

import os
import re
import shlex
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from ament_index_python.packages import PackageNotFoundError, get_package_prefix, get_package_share_directory

ATTRIBUTES = {
    "arg": {"name", "default", "description"},
    "include": {"file", "arg"},
    "node": {"pkg", "exec", "name", "namespace", "param", "remap", "args", "output"},
}
REQUIRED = {"arg": {"name"}, "include": {"file"}, "node": {"pkg", "exec"}}
SUBSTITUTION = re.compile(r"\$\(([a-z-]+)((?: [^()\s]+)*)\)")


class LaunchFileError(ValueError):
    """A launch file this reader (and so, possibly, ``ros2 launch``) cannot run; says where and why."""


@dataclass
class LaunchedProcess:
    """One ``node`` entry with its substitutions done."""

    package: str
    executable: str
    name: str = ""
    namespace: str = ""
    parameters: dict[str, str] = field(default_factory=dict)
    params_files: list[str] = field(default_factory=list)
    remappings: list[tuple[str, str]] = field(default_factory=list)
    arguments: list[str] = field(default_factory=list)

    @property
    def label(self) -> str:
        return self.name or self.executable

    def argv(self) -> list[str]:
        """The command line ``ros2 launch`` would run (``--ros-args`` only when there are ROS arguments)."""
        ros = [item for key, value in self.parameters.items() for item in ("-p", f"{key}:={value}")]
        ros += [item for path in self.params_files for item in ("--params-file", path)]
        ros += [item for source, target in self.remappings for item in ("-r", f"{source}:={target}")]
        ros += ["-r", f"__node:={self.name}"] if self.name else []
        ros += ["-r", f"__ns:={self.namespace}"] if self.namespace else []
        return [executable_path(self.package, self.executable), *self.arguments, *(["--ros-args", *ros] if ros else [])]


def executable_path(package: str, executable: str) -> str:
    try:
        path = Path(get_package_prefix(package)) / "lib" / package / executable
    except PackageNotFoundError:
        raise LaunchFileError(f"package {package!r} is not installed (source ros2_ws/env.sh)") from None
    if not path.exists():
        raise LaunchFileError(f"package {package!r} has no executable {executable!r} ({path})")
    return str(path)


def load(path: str | Path, arguments: dict[str, str] | None = None) -> list[LaunchedProcess]:
    """Every process of the file (includes followed), in file order, for ``arguments`` (name -> value)."""
    path = Path(path)
    try:
        document = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as error:
        raise LaunchFileError(f"{path}: {error}") from None
    if not isinstance(document, dict) or set(document) != {"launch"} or not isinstance(document["launch"], list):
        raise LaunchFileError(f"{path}: a launch file is a mapping with one key, 'launch', holding a list")
    given = {str(key): str(value) for key, value in (arguments or {}).items()}
    scope: dict[str, str] = {}
    processes: list[LaunchedProcess] = []
    for index, item in enumerate(document["launch"]):
        where = f"{path}: launch[{index}]"
        tag, body = _entry(item, where)
        if tag == "arg":
            name = str(body["name"])
            if name in given:
                scope[name] = given[name]
            elif "default" in body:
                scope[name] = _substitute(str(body["default"]), scope, path, where)
            else:
                raise LaunchFileError(f"{where}: argument {name!r} has no default: give {name}:=VALUE")
        elif tag == "include":
            included = Path(_substitute(str(body["file"]), scope, path, where))
            values = {str(a["name"]): _substitute(str(a["value"]), scope, path, where)
                      for a in _list(body, "arg", where)}
            processes += load(included if included.is_absolute() else path.parent / included, values)
        else:
            processes.append(_node(body, scope, path, where))
    unused = sorted(set(given) - set(scope))
    if unused:
        raise LaunchFileError(f"{path}: no argument named {unused} (arguments: {sorted(scope)})")
    return processes


def _entry(item, where: str) -> tuple[str, dict]:
    if not isinstance(item, dict) or len(item) != 1:
        raise LaunchFileError(f"{where}: each entry is one tag ({sorted(ATTRIBUTES)}) with its attributes")
    tag, body = next(iter(item.items()))
    if tag not in ATTRIBUTES:
        raise LaunchFileError(f"{where}: tag {tag!r} is not one of {sorted(ATTRIBUTES)}")
    if not isinstance(body, dict):
        raise LaunchFileError(f"{where}: {tag} needs attributes")
    unknown = sorted(set(body) - ATTRIBUTES[tag])
    missing = sorted(REQUIRED[tag] - set(body))
    if unknown or missing:
        raise LaunchFileError(f"{where}: {tag}: " + "; ".join(
            part for part in (f"unknown attributes {unknown}" if unknown else "",
                              f"missing {missing}" if missing else "") if part))
    return tag, body


def _list(body: dict, key: str, where: str) -> list[dict]:
    items = body.get(key, [])
    if not isinstance(items, list) or not all(isinstance(item, dict) for item in items):
        raise LaunchFileError(f"{where}: {key} is a list of mappings")
    return items


def _node(body: dict, scope: dict, path: Path, where: str) -> LaunchedProcess:
    def text(value) -> str:
        return _substitute(str(value), scope, path, where)

    process = LaunchedProcess(package=text(body["pkg"]), executable=text(body["exec"]),
                              name=text(body.get("name", "")), namespace=text(body.get("namespace", "")),
                              arguments=shlex.split(text(body.get("args", ""))))
    for parameter in _list(body, "param", where):
        if set(parameter) == {"from"}:
            process.params_files.append(text(parameter["from"]))
        elif set(parameter) == {"name", "value"}:
            process.parameters[text(parameter["name"])] = text(parameter["value"])
        else:
            raise LaunchFileError(f"{where}: a param is name/value or from, got {sorted(parameter)}")
    for remap in _list(body, "remap", where):
        if set(remap) != {"from", "to"}:
            raise LaunchFileError(f"{where}: a remap is from/to, got {sorted(remap)}")
        process.remappings.append((text(remap["from"]), text(remap["to"])))
    return process


def _substitute(text: str, scope: dict, path: Path, where: str) -> str:
    def replace(match: re.Match) -> str:
        kind, words = match.group(1), match.group(2).split()
        if kind == "var" and len(words) == 1:
            if words[0] not in scope:
                raise LaunchFileError(f"{where}: $(var {words[0]}) before its arg")
            return scope[words[0]]
        if kind == "env" and len(words) in (1, 2):
            return os.environ.get(words[0], words[1] if len(words) == 2 else "")
        if kind == "find-pkg-share" and len(words) == 1:
            try:
                return get_package_share_directory(words[0])
            except PackageNotFoundError:
                raise LaunchFileError(f"{where}: package {words[0]!r} is not installed") from None
        if kind == "dirname" and not words:
            return str(path.parent.resolve())
        raise LaunchFileError(f"{where}: substitution $({kind}{match.group(2)}) is not one of var, env, "
                              "find-pkg-share, dirname")

    result = SUBSTITUTION.sub(replace, text)
    if "$(" in result:
        raise LaunchFileError(f"{where}: cannot read the substitution in {text!r}")
    return result
