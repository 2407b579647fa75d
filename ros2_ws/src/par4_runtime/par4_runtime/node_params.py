"""The robot/camera parameter file as ROS parameters of a node (no rclpy import here).

Every node reads the same YAML file (``params_file``, '' = the packaged one) and declares each of
its leaf keys as a ROS parameter with the file's value as default, so ``-p camera.fx:=900.0`` or a
ROS params file overrides one value without copying the file. Lists stay lists (``camera.position``);
scenarios are not exposed (they are goals, not the robot), nor ``robot.legs`` (a list of mappings).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol

import yaml

from par4_description.params import Par4Params, ParamError, default_params_path, load_params

PARAMS_FILE = "params_file"
_NOT_EXPOSED = ("scenarios",)


class _NodeLike(Protocol):
    def declare_parameter(self, name: str, value: Any = ...) -> Any: ...
    def get_parameter(self, name: str) -> Any: ...


def flatten(raw: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mapping -> {dotted key: leaf value}."""
    out: dict[str, Any] = {}
    for key, value in raw.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, dotted + "."))
        else:
            out[dotted] = value
    return out


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, (list, tuple)) or isinstance(b, (list, tuple)):
        return list(a) == list(b)
    return a == b


def declare_model_parameters(node: _NodeLike) -> Par4Params:
    """Declare ``params_file`` and one parameter per file key on ``node``; return the merged model.

    Raises ParamError (naming the key) when the file or an override is invalid.
    """
    node.declare_parameter(PARAMS_FILE, "")
    path_value = node.get_parameter(PARAMS_FILE).value or ""
    path = Path(path_value) if path_value else default_params_path()
    params = load_params(path)  # validates the file itself first
    raw = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    overrides: dict[str, Any] = {}
    for key, default in flatten({k: v for k, v in raw.items() if k not in _NOT_EXPOSED}).items():
        if isinstance(default, list) and any(isinstance(v, (dict, list)) or v is None for v in default):
            continue  # robot.legs: a list of mappings has no ROS parameter type (edit the file)
        default = [float(v) for v in default] if isinstance(default, list) else default
        try:
            node.declare_parameter(key, default)
        except Exception as exc:  # rclpy's InvalidParameterTypeException: int given for a float...
            raise ParamError(key, f"invalid ROS parameter override ({exc})") from None
        value = node.get_parameter(key).value
        if not _same(value, default):
            overrides[key] = list(value) if isinstance(value, (list, tuple)) else value
    return load_params(path, overrides) if overrides else params
