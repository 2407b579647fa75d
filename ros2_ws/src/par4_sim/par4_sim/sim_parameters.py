"""The simulator node's own ROS parameters: declared from :data:`par4_sim.node_params.SCHEMA`,
changed at run time (ROS glue; the schema and its checks are :mod:`par4_sim.node_params`).

A change is checked whole before any of it is applied: each value against the schema, the
resulting configuration against the model file's ``hardware_limits``; the parameters of
``lock_safety_parameters`` and read-only ones are refused by :func:`par4_runtime.param_guard.unset_or_locked`.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor

from par4_description.params import Par4Params, ParamError
from par4_runtime.param_guard import unset_or_locked

from . import node_params
from .node_params import SimNodeConfig
from .render import Renderer
from .simulation import Simulation

__all__ = ["declare_sim_parameters", "changed_config", "apply_config"]

_NAMES = frozenset(s.name for s in node_params.SCHEMA)


def declare_sim_parameters(node: Any) -> SimNodeConfig:
    """Declare the schema's parameters on ``node`` (read-only but for ``RUNTIME``) -> the checked
    configuration. Raises ParamError naming a parameter given a value of the wrong type."""
    values = {}
    for spec in node_params.SCHEMA:
        desc = ParameterDescriptor(
            description=spec.description,
            read_only=spec.name not in node_params.RUNTIME,
            dynamic_typing=spec.default is None,
        )
        try:
            values[spec.name] = node.declare_parameter(spec.name, spec.default, desc).value
        except Exception as exc:  # rclpy's InvalidParameterTypeException: 250 given for a double...
            raise ParamError(spec.name, f"invalid value ({exc})") from None
    return node_params.sim_config_from(values)


def changed_config(cfg: SimNodeConfig, params: Iterable[Any], world: Par4Params,
                   locked: Iterable[str]) -> tuple[SimNodeConfig | None, str | None]:  # fmt: skip
    """The configuration after a set-parameters request -> (new configuration or None when nothing
    of the schema changes, None) or (None, why it is refused)."""
    params = list(params)
    refused = unset_or_locked(params, locked)
    if refused is not None:
        return None, refused
    changed = {}
    for p in params:
        if p.name in _NAMES:
            why = node_params.check_value(p.name, p.value)
            if why is not None:
                return None, why
            changed[p.name] = p.value
    if not changed:
        return None, None
    try:
        new = node_params.sim_config_from({**cfg.__dict__, **changed})
    except ValueError as exc:
        return None, str(exc)
    return (None, beyond) if (beyond := node_params.hardware_problem(new, world)) is not None else (new, None)


def apply_config(new: SimNodeConfig, renderer: Renderer, sim: Simulation, lockstep: bool) -> None:
    """Put a changed configuration into the renderer and the simulation (the caller holds their lock)."""
    o = renderer.options
    r = node_params.render_options(new)
    o.noise_sigma, o.blur_sigma, o.gain, o.offset = r.noise_sigma, r.blur_sigma, r.gain, r.offset
    o.distractor, o.flicker_amplitude = r.distractor, r.flicker_amplitude
    if new.image != renderer.image:
        renderer.set_image(new.image)
    s = sim.config
    s.velocity_limit, s.acceleration_limit = new.velocity_limit, new.acceleration_limit
    if not lockstep:
        s.command_timeout = new.command_timeout
