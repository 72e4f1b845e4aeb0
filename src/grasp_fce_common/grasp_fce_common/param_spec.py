"""One parameter description for every node: name, default, description, range, choices.

A table of ParamSpec serves the node (declaration with a descriptor, the
on-set callback), the check of a parameter file and the docs alike, so a range
is written once. The type is the default's: bool, int, float, str, a list of
numbers, or a list of strings. Numbers must be finite.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any


class ParamError(ValueError):
    """A parameter value of the wrong type or outside its range; the message names the parameter."""


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: Any
    description: str
    low: float | None = None          # inclusive numeric range (of each item, for number lists)
    high: float | None = None
    choices: tuple[str, ...] | None = None
    length: int | None = None         # fixed length of a list parameter
    read_only: bool = False           # fixed at start-up (geometry, rates)

    @property
    def kind(self) -> str:
        """bool | int | float | str | float_list | str_list."""
        d = self.default
        if isinstance(d, bool):
            return "bool"
        if isinstance(d, int):
            return "int"
        if isinstance(d, float):
            return "float"
        if isinstance(d, str):
            return "str"
        if isinstance(d, list | tuple):
            return "str_list" if d and all(isinstance(v, str) for v in d) else "float_list"
        raise TypeError(f"{self.name}: unsupported default {d!r}")

    def check(self, value: Any) -> str | None:
        """None if `value` is acceptable, else the reason (naming the parameter)."""
        try:
            self.coerce(value)
        except ParamError as error:
            return str(error)
        return None

    def coerce(self, value: Any) -> Any:
        """The value in the parameter's type (int -> float, list -> tuple), or ParamError with the reason."""
        kind, n = self.kind, self.name
        if kind == "bool":
            if not isinstance(value, bool):
                raise ParamError(f"{n} must be true or false, got {value!r}")
            return value
        if kind == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                raise ParamError(f"{n} must be an integer, got {value!r}")
            self._in_range(value)
            return value
        if kind == "float":
            if not _is_number(value):
                raise ParamError(f"{n} must be a number, got {value!r}")
            value = float(value)
            if not math.isfinite(value):
                raise ParamError(f"{n} must be a finite number, got {value!r}")
            self._in_range(value)
            return value
        if kind == "str":
            if not isinstance(value, str):
                raise ParamError(f"{n} must be a string, got {value!r}")
            if self.choices and value not in self.choices:
                raise ParamError(f"{n} must be one of {', '.join(self.choices)}, got {value!r}")
            return value
        if not isinstance(value, list | tuple):
            raise ParamError(f"{n} must be a list, got {value!r}")
        if self.length is not None and len(value) != self.length:
            raise ParamError(f"{n} must have {self.length} items, got {len(value)}")
        if kind == "str_list":
            if not all(isinstance(v, str) for v in value):
                raise ParamError(f"{n} must be a list of strings, got {value!r}")
            return tuple(value)
        if not all(_is_number(v) for v in value):
            raise ParamError(f"{n} must be a list of numbers, got {value!r}")
        items = tuple(float(v) for v in value)
        if not all(math.isfinite(v) for v in items):
            raise ParamError(f"{n} must hold finite numbers, got {value!r}")
        for v in items:
            self._in_range(v)
        return items

    def _in_range(self, value: float) -> None:
        if self.low is not None and value < self.low:
            raise ParamError(f"{self.name} = {value} is below its minimum {self.low}")
        if self.high is not None and value > self.high:
            raise ParamError(f"{self.name} = {value} is above its maximum {self.high}")

    def ros_default(self) -> Any:
        """The default as rclpy declares it (tuples as lists, int/float kept apart)."""
        return list(self.default) if isinstance(self.default, tuple) else self.default


def spec_table(specs: Iterable[ParamSpec]) -> dict[str, ParamSpec]:
    """name -> spec; refuses a name written twice (each default is written once)."""
    table: dict[str, ParamSpec] = {}
    for spec in specs:
        if spec.name in table:
            raise ValueError(f"parameter {spec.name!r} is described twice")
        table[spec.name] = spec
    return table


def check_values(specs: Mapping[str, ParamSpec], values: Mapping[str, Any], *,
                 refuse_unknown: bool = False) -> list[str]:
    """Reasons why `values` are not acceptable, [] when they are."""
    errors = []
    unknown = sorted(set(values) - set(specs))
    if refuse_unknown and unknown:
        errors.append(f"unknown parameter(s): {', '.join(unknown)}")
    for name, value in values.items():
        spec = specs.get(name)
        if spec is not None:
            reason = spec.check(value)
            if reason:
                errors.append(reason)
    return errors


def coerce_values(specs: Mapping[str, ParamSpec], values: Mapping[str, Any]) -> dict[str, Any]:
    """Every spec's value (given or default), coerced; ParamError listing every bad value."""
    errors = check_values(specs, values)
    if errors:
        raise ParamError("; ".join(errors))
    return {name: spec.coerce(values.get(name, spec.default)) for name, spec in specs.items()}
