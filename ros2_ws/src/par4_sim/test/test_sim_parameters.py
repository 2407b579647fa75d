"""The sim's run-time parameter changes, checked whole before any is applied (no node: plain records)."""

from dataclasses import dataclass
from typing import Any

from par4_description import load_params
from par4_sim import node_params
from par4_sim.image_options import ImageOptions
from par4_sim.render import Renderer
from par4_sim.sim_parameters import apply_config, changed_config
from par4_sim.simulation import Simulation

PARAMS = load_params()


@dataclass
class P:  # what a SetParameters request holds, as rclpy's Parameter (type_ 3: a double)
    name: str
    value: Any
    type_: int = 3


def defaults() -> node_params.SimNodeConfig:
    return node_params.sim_config_from({s.name: s.default for s in node_params.SCHEMA})


def test_a_valid_change_gives_the_new_configuration_and_nothing_else_changes():
    cfg = defaults()
    new, why = changed_config(cfg, [P("noise_sigma", 3.0), P("camera.fx", 900.0)], PARAMS, ())
    assert why is None and new.noise_sigma == 3.0
    assert {k: v for k, v in new.__dict__.items() if k != "noise_sigma"} == \
        {k: v for k, v in cfg.__dict__.items() if k != "noise_sigma"}


def test_nothing_of_the_schema_changes_nothing():
    assert changed_config(defaults(), [P("camera.fx", 900.0)], PARAMS, ()) == (None, None)


def test_refusals_name_the_parameter_and_change_nothing():
    cfg = defaults()
    cases = [
        ([P("noise_sigma", -1.0)], "noise_sigma"),  # out of its range (the whole request is refused)
        ([P("gain", 2.0), P("noise_sigma", float("nan"))], "noise_sigma"),
        ([P("velocity_limit", 1e6)], "velocity_limit"),  # beyond the file's hardware_limits
        ([P("max_command_age", 1e9)], "max_command_age"),  # the stale-command bound cannot be switched off
        ([P("max_command_age", 0.0)], "max_command_age"),
        ([P("noise_sigma", 0.0, type_=0)], "noise_sigma"),  # NOT_SET
    ]
    for request, name in cases:
        new, why = changed_config(cfg, request, PARAMS, ())
        assert new is None and why is not None and name in why, (request, why)
    for name in ("velocity_limit", "max_command_age"):
        new, why = changed_config(cfg, [P(name, 0.04)], PARAMS, node_params.SAFETY)
        assert new is None and "locked" in why
    new, why = changed_config(cfg, [P("max_command_age", 0.08)], PARAMS, ())
    assert why is None and new.max_command_age == 0.08


def test_apply_puts_the_change_into_the_renderer_and_the_simulation():
    cfg = defaults()
    renderer = Renderer(PARAMS)
    sim = Simulation(PARAMS, PARAMS.start_pose, node_params.sim_config(cfg))
    image = ImageOptions(shading=0.5)
    new, _ = changed_config(cfg, [P("noise_sigma", 2.0), P("shading", 0.5), P("acceleration_limit", 5.0),
                                  P("command_timeout", 0.2)], PARAMS, ())
    assert new.image == image
    apply_config(new, renderer, sim, lockstep=True)
    assert renderer.options.noise_sigma == 2.0 and renderer.image == image
    assert sim.config.acceleration_limit == 5.0 and sim.config.command_timeout != 0.2  # lockstep: no timeout change
    apply_config(new, renderer, sim, lockstep=False)
    assert sim.config.command_timeout == 0.2
