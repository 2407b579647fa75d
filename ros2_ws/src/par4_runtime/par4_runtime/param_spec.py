"""One entry of a node's parameter schema, and its validation (no rclpy import).

Each node keeps its schema in its package's ``node_params.py`` as a tuple of :class:`ParamSpec`
(name, default, description with units, check). A bad value is always a
:class:`par4_description.params.ParamError` naming the parameter, the type the model file's keys
raise too, so a node's ``main`` refuses both the same way (one line, exit code 2).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from par4_description.params import ParamError

__all__ = ["ParamError", "ParamSpec", "is_number", "non_negative", "one_of", "positive", "validate_all"]

Check = Callable[[Any], "str | None"]


def is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def positive(v: Any) -> str | None:
    return None if is_number(v) and v > 0.0 and math.isfinite(v) else "must be finite and > 0"


def non_negative(v: Any) -> str | None:
    return None if is_number(v) and v >= 0.0 and math.isfinite(v) else "must be finite and >= 0"


def one_of(options: Iterable[str]) -> Check:
    options = tuple(options)
    return lambda v: None if v in options else f"must be one of {', '.join(options)}"


@dataclass(frozen=True)
class ParamSpec:
    """One node parameter.

    ``kind``: the value's type, ``bool``, ``int``, ``float``, ``str`` or ``list``; None takes the
    default's type (a default of None: any type, ``check`` decides). A float parameter takes an
    integer (``-p gain:=2``). ``check(value)`` returns why the value is refused, or None.
    ``group``: the heading the README's table lists it under (and, for the servo, "safety" marks
    what ``lock_safety_parameters`` locks).
    """

    name: str
    default: Any
    description: str
    check: Check | None = None
    kind: type | None = None
    read_only: bool = False
    group: str = ""

    @property
    def type(self) -> type | None:
        if self.kind is not None:
            return self.kind
        return None if self.default is None else type(self.default)

    def problem(self, value: Any) -> tuple[Any, str | None]:
        """-> (the value converted to the parameter's type, why it is refused or None)."""
        kind = self.type
        if kind is float:
            if not is_number(value):
                return value, f"must be a number, not {type(value).__name__}"
            value = float(value)
        elif kind is int:
            if isinstance(value, bool) or not isinstance(value, int):
                return value, f"must be an integer, not {type(value).__name__}"
        elif kind is bool:
            if not isinstance(value, bool):
                return value, f"must be true or false, not {type(value).__name__}"
        elif kind is str:
            if not isinstance(value, str):
                return value, f"must be a string, not {type(value).__name__}"
        elif kind is list:
            if value is None:
                value = []
            if isinstance(value, str) or not hasattr(value, "__len__"):
                return value, "must be a list"
            value = list(value)
        return value, (self.check(value) if self.check is not None else None)

    def validate(self, value: Any) -> Any:
        """The value converted to the parameter's type; ParamError naming the parameter if refused."""
        converted, why = self.problem(value)
        if why is not None:
            raise ParamError(self.name, f"{why} (got {value!r})")
        return converted


def validate_all(schema: Iterable[ParamSpec], values: Mapping[str, Any]) -> dict[str, Any]:
    """Every entry of ``schema`` validated (a missing value takes the default); ParamError on the first bad one."""
    return {s.name: s.validate(values.get(s.name, s.default)) for s in schema}
