"""Parameters as ROS 2 users expect them, for every node of the stack: one table per node.

A node lists its parameters as :class:`ParameterSpec` rows (name, default, description, a range or
choices, whether it may change while running); :func:`declare_parameters` declares each with a
``ParameterDescriptor`` built from its row (``ros2 param describe`` shows it), accepts an integer
literal where a number is meant (``-p kp:=1000``), and refuses a bad value with a message that names
the parameter and what is allowed. :func:`check_changes` judges a runtime ``set_parameters``: a
read-only parameter, an unknown name or a value out of range is refused with the reason.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, replace

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.parameter import Parameter


@dataclass(frozen=True)
class ParameterSpec:
    name: str
    default: object
    description: str
    low: float | None = None             # numbers: closed range [low, high]
    high: float | None = None
    choices: tuple[str, ...] = ()        # strings: one of these (empty: any)
    runtime: bool = False                # may change while running

    @property
    def is_number(self) -> bool:
        return isinstance(self.default, (int, float)) and not isinstance(self.default, bool)

    def check(self, value):
        """The value converted to the parameter's kind, or ValueError saying what is allowed."""
        if isinstance(self.default, bool):
            if not isinstance(value, bool):
                raise ValueError(f"{self.name} must be true or false, got {value!r}")
            return value
        if self.is_number:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{self.name} must be a number, got {value!r}")
            if isinstance(self.default, int) and not float(value).is_integer():
                raise ValueError(f"{self.name} must be an integer, got {value!r}")
            number = type(self.default)(value)
            if not math.isfinite(number) or (self.low is not None and number < self.low) or \
                    (self.high is not None and number > self.high):
                raise ValueError(f"{self.name} must be in [{self.low}, {self.high}], got {value!r}")
            return number
        if isinstance(self.default, (list, tuple)):
            if not isinstance(value, (list, tuple)) or not all(isinstance(item, str) for item in value):
                raise ValueError(f"{self.name} must be a list of strings, got {value!r}")
            return list(value)
        if not isinstance(value, str):
            raise ValueError(f"{self.name} must be a string, got {value!r}")
        if self.choices and value not in self.choices:
            raise ValueError(f"{self.name} must be one of {list(self.choices)}, got {value!r}")
        return value


def descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    constraints = f"one of {list(spec.choices)}" if spec.choices else ""
    result = ParameterDescriptor(description=spec.description, read_only=not spec.runtime,
                                 additional_constraints=constraints)
    if spec.is_number:
        result.dynamic_typing = isinstance(spec.default, float)    # -p kp:=1000 (an integer) is a number too
        if isinstance(spec.default, int):
            result.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=0)]
        else:
            result.floating_point_range = [FloatingPointRange(from_value=spec.low, to_value=spec.high, step=0.0)]
    return result


def usage(specs) -> str:
    """The parameters of a table as ``--help`` shows them: name, default, what is allowed, description."""
    lines = []
    for spec in specs:
        allowed = f"one of {list(spec.choices)}" if spec.choices else (
            f"[{spec.low:g}, {spec.high:g}]" if spec.is_number and spec.low is not None else "")
        change = "changes at runtime" if spec.runtime else "read-only"
        details = ", ".join(item for item in (f"default {spec.default!r}", allowed, change) if item)
        lines.append(f"  {spec.name} ({details})\n      {spec.description}")
    return "\n".join(lines)


def declare_parameters(node, specs) -> dict:
    """Declare every row on ``node``; the checked values by name. ValueError (the node refuses to
    start, and says why) for a value the row does not allow, and for an override (``-p``, a params file)
    that names no row: a typo must not leave the robot walking with the default."""
    refuse_unknown_overrides(node, specs)
    by_name = {spec.name: spec for spec in specs}
    node.add_pre_set_parameters_callback(lambda parameters: [as_declared(p, by_name) for p in parameters])
    values = {}
    for spec in specs:
        try:
            value = node.declare_parameter(spec.name, spec.default, descriptor(spec)).value
        except (InvalidParameterValueException, InvalidParameterTypeException) as error:
            allowed = f"in [{spec.low}, {spec.high}]" if spec.is_number else f"a {type(spec.default).__name__}"
            raise ValueError(f"{spec.name} must be {allowed} ({error})") from None
        values[spec.name] = spec.check(value)
    return values


# Parameters every rclpy node has, and the QoS overrides rclpy reads by prefix.
BUILT_IN = ("use_sim_time", "start_type_description_service")
BUILT_IN_PREFIXES = ("qos_overrides.",)


def override(node, name: str, default=None):
    """The value given for ``name`` on the command line or in a params file (``default`` when none), before it is
    declared: a node whose defaults depend on one parameter (a file it names) reads it first."""
    given = node._parameter_overrides.get(name)
    return default if given is None else given.value


def with_defaults(specs, defaults: dict) -> tuple[ParameterSpec, ...]:
    """The rows with ``defaults`` (by name) in place of their own defaults; an override still wins."""
    return tuple(replace(spec, default=type(spec.default)(defaults[spec.name])) if spec.name in defaults else spec
                 for spec in specs)


def unknown_overrides(node, specs) -> list[str]:
    """The names given on the command line or in a params file that the node does not declare."""
    declared = {spec.name for spec in specs} | set(BUILT_IN)
    return sorted(name for name in node._parameter_overrides
                  if name not in declared and not name.startswith(BUILT_IN_PREFIXES))


def refuse_unknown_overrides(node, specs) -> None:
    unknown = unknown_overrides(node, specs)
    if not unknown:
        return
    names = [spec.name for spec in specs]
    hints = []
    for name in unknown:
        close = difflib.get_close_matches(name, names, n=1, cutoff=0.5)
        hints.append(f"{name!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
    raise ValueError(f"unknown parameter{'s' if len(unknown) > 1 else ''} {', '.join(hints)}; "
                     f"{node.get_name()} declares: {', '.join(sorted(names))}")


def as_declared(parameter: Parameter, specs_by_name: dict) -> Parameter:
    """An integer set on a floating-point parameter (``ros2 param set /controller kp 300``) stored as the
    double it means, so that ``ros2 param get`` and every reader see the parameter's own type."""
    spec = specs_by_name.get(parameter.name)
    value = parameter.value
    if spec is not None and isinstance(spec.default, float) and isinstance(value, int) and not isinstance(value, bool):
        return Parameter(parameter.name, Parameter.Type.DOUBLE, float(value))
    return parameter


def check_changes(parameters, specs_by_name: dict) -> tuple[dict, str]:
    """A runtime change: (the checked new values by name, "") or ({}, why it is refused). ``use_sim_time``
    (every node's) may change at any time and is none of the table's business."""
    changes = {}
    for parameter in parameters:
        if parameter.name == "use_sim_time":
            continue
        spec = specs_by_name.get(parameter.name)
        if spec is None:
            return {}, f"unknown parameter {parameter.name}"
        if not spec.runtime:
            return {}, f"{parameter.name} is read-only: restart the node to change it"
        try:
            changes[parameter.name] = spec.check(parameter.value)
        except ValueError as error:
            return {}, str(error)
    return changes, ""
