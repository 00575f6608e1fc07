"""Robots by name: one :class:`Robot` descriptor per robot, registered through an entry-point group.

Generic code (planning, evaluation, the controller's hardware factory) asks the descriptor of a gait's
robot what it needs -- its family, model, planner, simulator, evaluation engines, ``robot_description``,
hardware plugin and controller settings -- and never tests a robot's name. A package adds a robot
without editing any of that code by registering a descriptor, as hardware plugins are registered
(:mod:`hzd_core.hardware`)::

    entry_points={"hzd_robots": ["mybot = mybot_pkg.robot:ROBOT"]}      # ROBOT: a hzd_core.robots.Robot

or, inside one process (a notebook, a test), :func:`register`. A descriptor names its code as
``"module:attribute"`` strings, imported on first use only: reading the registry imports no robot's
model, NLP or simulator, so no module that the robots' code imports has to import them back.
"""

from __future__ import annotations

import importlib
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from importlib.metadata import entry_points
from pathlib import Path
from types import MappingProxyType

ROBOT_GROUP = "hzd_robots"
DEFAULT_ROBOT = "amber3m"                   # what a request or a command line that names no robot plans for

PLANAR_POINT_FOOT = "planar point-foot"     # sagittal-plane biped on point feet (x, z, pitch, joints)
FLAT_FOOT_3D = "flat-foot 3D"               # floating-base biped on flat soles
POINT_FOOT_3D = "point-foot 3D"             # floating-base biped on point feet (underactuated by three)
FAMILIES = (PLANAR_POINT_FOOT, FLAT_FOOT_3D, POINT_FOOT_3D)
ENGINE_LABELS = {"mujoco": "MuJoCo", "hybrid": "the exact hybrid model"}


def load_reference(reference: str):
    """The object a ``"module:attribute"`` reference names (the module is imported now)."""
    module, sep, attribute = reference.partition(":")
    if not sep or not module or not attribute:
        raise ValueError(f"bad reference {reference!r}: expected 'module:attribute'")
    return getattr(importlib.import_module(module), attribute)


@dataclass(frozen=True)
class Robot:
    """What generic code needs to know of a robot. Code is named by ``"module:attribute"`` references."""

    name: str                       # the name gait files carry in ``robot.name``
    family: str                     # one of FAMILIES
    label: str                      # for people: tables, figures, messages
    model_file: Path                # the parameter file its model is built from (hzd_core.models.model_digest)
    planner: str                    # module: default_num_nodes, request_problems, plan, warm_up (hzd_core.planning)
    model: str                      # callable(model_file: str) -> the robot's model
    simulation: str                 # its MuJoCo simulator class
    engines: Mapping[str, str] = field(hash=False)   # engine name -> class(gait, terrain) (evaluation.engines)
    description: str                # callable(gait, model_file) -> URDF text with visuals (robot_description)
    base_link: str                  # the floating-base link of that URDF
    hardware: str                   # its default plugin of the hzd_hardware entry-point group
    protocol: str                   # its (driver, simulated board) pair of the hzd_protocol_pairs group
    controller: str | None = None   # callable(gait) -> ControllerConfig settings the robot imposes (limits, feet)
    evaluation_controller: str | None = None   # callable(gait) -> ControllerConfig defaults of simulated runs
    # a dict of the reality-gap study's defaults for its gaits (axes, levels, caps); None: the study refuses them
    gap_study: str | None = None
    wearers: bool = False           # its gaits may carry a human wearer (an exoskeleton's: targets.subject)
    library_build: str | None = None    # the command that rebuilds its packaged gait library
    library_formats: tuple[str, ...] = ()   # older gait-library formats read as its library (never written)
    speed_library: str | None = None    # callable(name) -> its speed library's recipe (trajopt.speed_library)
    synthetic_run: str | None = None    # a dict of its synthetic walking run's leg lengths (hzd_logging.synthetic)
    demo: str | None = None             # a dict of the demo's settings for it (hzd_bringup.demo: launch file, ...)

    def __post_init__(self):
        if self.family not in FAMILIES:
            raise ValueError(f"robot {self.name!r}: unknown family {self.family!r}; expected one of {FAMILIES}")
        object.__setattr__(self, "model_file", Path(self.model_file))
        object.__setattr__(self, "engines", MappingProxyType(dict(self.engines)))
        object.__setattr__(self, "library_formats", tuple(self.library_formats))

    @property
    def planar(self) -> bool:
        return self.family == PLANAR_POINT_FOOT

    def build_model(self, model_file=None):
        """The robot's model from ``model_file`` (default: its packaged parameter file)."""
        return load_reference(self.model)(str(model_file or self.model_file))

    def planner_module(self):
        return importlib.import_module(self.planner)

    def simulation_class(self):
        return load_reference(self.simulation)

    def engine(self, name: str):
        """The evaluation engine class ``name`` of this robot; ValueError says which it has."""
        if name not in self.engines:
            offered = " and ".join(ENGINE_LABELS.get(engine, engine) for engine in self.engines)
            raise ValueError(f"{self.label} gaits are evaluated in {offered} only (robot {self.name!r} has no "
                             f"{name!r} engine)")
        return load_reference(self.engines[name])

    def robot_description(self, gait, model_file=None) -> tuple[str, str]:
        """(URDF with visual geometry, floating-base link) of this robot walking ``gait``."""
        return load_reference(self.description)(gait, model_file), self.base_link

    def controller_settings(self, gait) -> dict:
        """Controller settings the robot imposes whatever the user's parameters (per-joint torque limits,
        foot order); empty when its model file's defaults are right."""
        return dict(load_reference(self.controller)(gait)) if self.controller else {}

    def evaluation_defaults(self, gait) -> dict:
        """Controller settings of a simulated run of ``gait`` unless the caller overrides them (gains)."""
        return dict(load_reference(self.evaluation_controller)(gait)) if self.evaluation_controller else {}

    def gap_study_defaults(self) -> dict:
        return dict(load_reference(self.gap_study)) if self.gap_study else {}


_registered: dict[str, Robot] = {}
# a node's executor threads register the robot files their requests name at the same time: the check that a name
# is free and the taking of it are one step, or two robots under one name would both be "registered"
_registering = threading.Lock()


def register(robot: Robot) -> Robot:
    """Add ``robot`` to this process's registry (an installed package uses the entry-point group instead).
    A name already taken by another descriptor is refused. Safe to call from several threads at once."""
    if not isinstance(robot, Robot):
        raise TypeError(f"register() takes a hzd_core.robots.Robot, got {type(robot).__name__}")
    installed = _installed()                # outside the lock: an entry point's module may register a robot
    with _registering:
        known = _registered.get(robot.name) or installed.get(robot.name)
        if known is not None and known != robot:
            raise ValueError(f"robot {robot.name!r} is already registered (model {known.model_file}); a process keeps "
                             "the first robot of a name: restart it to load an edited robot file, or rename the "
                             "robot")
        _registered[robot.name] = robot
    return robot


def unregister(name: str) -> None:
    """Remove a robot that :func:`register` added (installed robots stay)."""
    with _registering:
        _registered.pop(name, None)


def robot_names() -> tuple[str, ...]:
    """Every known robot, sorted."""
    return tuple(sorted({*_installed(), *_registered}))


def robot(name: str) -> Robot:
    """The descriptor of robot ``name``; ValueError names the known ones."""
    found = _registered.get(name) or _installed().get(name)
    if found is None:
        raise ValueError(f"unknown robot {name!r}; known robots: {list(robot_names())} (packages register "
                         f"robots in the {ROBOT_GROUP!r} entry-point group)")
    return found


def is_known(name) -> bool:
    return isinstance(name, str) and (name in _registered or name in _installed())


def is_installed(name) -> bool:
    """Whether an installed package (the entry-point group) registers ``name``: a packaged robot's name."""
    return isinstance(name, str) and name in _installed()


@lru_cache(maxsize=1)
def _installed() -> dict[str, Robot]:
    """The robots installed packages register (read once per process: installing a package needs a restart)."""
    robots = {}
    for entry in entry_points(group=ROBOT_GROUP):
        descriptor = entry.load()
        if not isinstance(descriptor, Robot) or descriptor.name != entry.name:
            raise ValueError(f"entry point {entry.name} = {entry.value} of group {ROBOT_GROUP!r} must be a "
                             f"hzd_core.robots.Robot named {entry.name!r}")
        robots[entry.name] = descriptor
    return robots


class RobotTable(Mapping):
    """A read-only ``{name: value}`` view of the registry (e.g. every robot's model file)."""

    def __init__(self, value):
        self._value = value

    def __getitem__(self, name):
        if not is_known(name):
            raise KeyError(name)
        return self._value(robot(name))

    def __iter__(self):
        return iter(robot_names())

    def __len__(self) -> int:
        return len(robot_names())
