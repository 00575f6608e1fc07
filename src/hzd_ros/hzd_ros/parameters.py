"""Parameters as ROS 2 users expect them, for every node of the stack: one table per node.

A node lists its parameters as :class:`ParameterSpec` rows (name, default, description, a range or
choices, whether it may change while running); :func:`declare_parameters` declares each with a
``ParameterDescriptor`` built from its row (``ros2 param describe`` shows it), accepts an integer
literal where a number is meant (``-p kp:=1000``), and refuses a bad value with a message that names
the parameter and what is allowed. :func:`check_changes` judges a runtime ``set_parameters``: a
read-only parameter, an unknown name or a value out of range is refused with the reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException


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


def declare_parameters(node, specs) -> dict:
    """Declare every row on ``node``; the checked values by name. ValueError (the node refuses to
    start, and says why) for a value the row does not allow."""
    values = {}
    for spec in specs:
        try:
            value = node.declare_parameter(spec.name, spec.default, descriptor(spec)).value
        except (InvalidParameterValueException, InvalidParameterTypeException) as error:
            allowed = f"in [{spec.low}, {spec.high}]" if spec.is_number else f"a {type(spec.default).__name__}"
            raise ValueError(f"{spec.name} must be {allowed} ({error})") from None
        values[spec.name] = spec.check(value)
    return values


def check_changes(parameters, specs_by_name: dict) -> tuple[dict, str]:
    """A runtime change: (the checked new values by name, "") or ({}, why it is refused)."""
    changes = {}
    for parameter in parameters:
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
