"""The parameter file's schema: each leaf a checker (value, dotted key) -> converted value, raising
:class:`ParamError` naming the key; the check of a whole file and dotted-key overrides."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from .hardware_limits import DEFAULTS as HARDWARE_DEFAULTS
from .robot_params import LEG_KEYS


class ParamError(ValueError):
    """A parameter file or override is invalid. ``key`` is the dotted key at fault."""

    def __init__(self, key: str, message: str) -> None:
        self.key = key
        super().__init__(f"{key}: {message}")


_Checker = Callable[[Any, str], Any]


def _number(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamError(key, f"expected a number, got {type(value).__name__} {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ParamError(key, f"must be finite, got {value!r}")
    return v


def _positive(value: Any, key: str) -> float:
    v = _number(value, key)
    if v <= 0.0:
        raise ParamError(key, f"must be > 0, got {v!r}")
    return v


def _positive_int(value: Any, key: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamError(key, f"expected an integer, got {type(value).__name__} {value!r}")
    if isinstance(value, float) and not (math.isfinite(value) and value.is_integer()):
        raise ParamError(key, f"expected an integer, got {value!r}")
    v = int(value)
    if v <= 0:
        raise ParamError(key, f"must be > 0, got {v}")
    return v


def _vector(n: int) -> _Checker:
    def check(value: Any, key: str) -> tuple[float, ...]:
        if not isinstance(value, (list, tuple)):
            raise ParamError(key, f"expected a list of {n} numbers, got {type(value).__name__} {value!r}")
        if len(value) != n:
            raise ParamError(key, f"expected a list of {n} numbers, got {len(value)}")
        return tuple(_number(v, f"{key}[{k}]") for k, v in enumerate(value))

    return check


def _interval(value: Any, key: str) -> tuple[float, float]:
    lo, hi = _vector(2)(value, key)
    if not lo < hi:
        raise ParamError(key, f"expected [min, max] with min < max, got [{lo}, {hi}]")
    return lo, hi


def _scenarios(value: Any, key: str) -> dict[str, tuple[float, ...]]:
    if not isinstance(value, Mapping):
        raise ParamError(key, f"expected a mapping name -> [x, y, z, theta_deg], got {type(value).__name__}")
    out = {}
    for name, pose in value.items():
        if not isinstance(name, str):
            raise ParamError(f"{key}.{name}", "scenario names must be strings")
        out[name] = _vector(4)(pose, f"{key}.{name}")
    return out


def _point(value: Any, key: str) -> tuple[float, ...]:
    return _vector(3)(value, key)


_LEG_SCHEMA: dict[str, _Checker] = {
    "motor_point": _point,
    "motor_axis_angle_deg": _number,
    "arm_length": _positive,
    "forearm_length": _positive,
    "parallelogram_width": _positive,
    "nacelle_point": _point,
}


def _legs(value: Any, key: str) -> tuple[dict[str, Any], ...] | None:
    """``robot.legs``: None (absent: symmetric) or a list of 4 mappings with keys of LEG_KEYS."""
    if value is None:
        return None
    if not isinstance(value, (list, tuple)) or len(value) != 4:
        got = f"{len(value)} entries" if isinstance(value, (list, tuple)) else type(value).__name__
        raise ParamError(key, f"expected a list of 4 mappings (legs 1..4), got {got}")
    out = []
    for i, leg in enumerate(value):
        where = f"{key}[{i}]"
        if leg is None:
            leg = {}
        if not isinstance(leg, Mapping):
            raise ParamError(where, f"expected a mapping of {', '.join(LEG_KEYS)}, got {type(leg).__name__}")
        for k in leg:
            if k not in _LEG_SCHEMA:
                raise ParamError(f"{where}.{k}", f"unknown key (known: {', '.join(LEG_KEYS)})")
        out.append({k: _LEG_SCHEMA[k](v, f"{where}.{k}") for k, v in leg.items()})
    return tuple(out)


@dataclass(frozen=True)
class _Optional:
    """A schema leaf that may be absent from the file; ``default`` (file units) is used then."""

    check: _Checker
    default: Any

    def __call__(self, value: Any, key: str) -> Any:
        return self.check(value, key)


SCHEMA: dict[str, Any] = {
    "robot": {
        "motor_radius": _positive,
        "motor_angle_offset_deg": _number,
        "arm_length": _positive,
        "forearm_length": _positive,
        "parallelogram_width": _positive,
        "leg_radius": _positive,
        "nacelle_rod": _positive,
        "nacelle_half_width": _positive,
        "nacelle_half_depth": _positive,
        "kappa": _number,
        "legs": _Optional(_legs, None),
    },
    "joint_limits_deg": _interval,
    "joint_offsets_deg": _Optional(_vector(4), [0.0, 0.0, 0.0, 0.0]),
    "camera": {
        "width": _positive_int,
        "height": _positive_int,
        "fx": _positive,
        "fy": _positive,
        "cx": _number,
        "cy": _number,
        "position": _vector(3),
        "rpy_deg": _vector(3),
        "distortion": _Optional(_vector(5), [0.0, 0.0, 0.0, 0.0, 0.0]),
    },
    "workspace": {
        "x": _interval,
        "y": _interval,
        "z": _interval,
        "theta_deg": _interval,
    },
    "start_pose": _vector(4),
    "scenarios": _scenarios,
    "hardware_limits": {k: _Optional(_positive, v) for k, v in HARDWARE_DEFAULTS.items()},  # section optional
}


def check_tree(schema: Mapping[str, Any], raw: Any, prefix: str) -> dict[str, Any]:
    """``raw`` checked against ``schema`` (keys known, present unless optional, leaves converted);
    ``prefix``: the dotted key of ``raw`` ('' at the top)."""
    where = prefix.rstrip(".") or "<top level>"
    if not isinstance(raw, Mapping):
        raise ParamError(where, f"expected a mapping, got {type(raw).__name__}")
    for k in raw:
        if k not in schema:
            raise ParamError(f"{prefix}{k}", f"unknown key (known: {', '.join(schema)})")
    out = {}
    for k, sub in schema.items():
        if k not in raw:
            if isinstance(sub, _Optional):
                out[k] = sub(sub.default, f"{prefix}{k}")
                continue
            if isinstance(sub, dict) and all(isinstance(v, _Optional) for v in sub.values()):
                out[k] = check_tree(sub, {}, f"{prefix}{k}.")  # a section of optional keys may be absent
                continue
            raise ParamError(f"{prefix}{k}", "missing key")
        if isinstance(sub, dict):
            out[k] = check_tree(sub, raw[k], f"{prefix}{k}.")
        else:
            out[k] = sub(raw[k], f"{prefix}{k}")
    return out


def apply_overrides(raw: dict[str, Any], overrides: Mapping[str, Any]) -> None:
    """Set each dotted key of ``overrides`` in ``raw`` (in place); unknown keys raise."""
    for dotted, value in overrides.items():
        if not isinstance(dotted, str) or not dotted:
            raise ParamError(str(dotted), "override keys must be non-empty dotted strings")
        parts = dotted.split(".")
        schema: Any = SCHEMA
        node: Any = raw
        for depth, part in enumerate(parts):
            last = depth == len(parts) - 1
            if schema is _scenarios:  # free mapping: scenarios.<name> may add a scenario
                if not last:
                    raise ParamError(dotted, "unknown override key")
                schema = None
            elif isinstance(schema, dict) and part in schema:
                schema = schema[part]
            else:
                raise ParamError(dotted, "unknown override key")
            if last:
                if isinstance(schema, dict):
                    raise ParamError(dotted, "override a leaf key, not a section")
                if not isinstance(node, dict):
                    raise ParamError(".".join(parts[:depth]) or dotted, "expected a mapping")
                node[part] = value
            else:
                if not isinstance(node, dict):
                    raise ParamError(".".join(parts[:depth]) or dotted, "expected a mapping")
                node = node.setdefault(part, {})
