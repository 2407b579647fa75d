"""Safety campaign, simulator core and parameters (hypothesis): a command the robot cannot follow is
refused (zero velocity, counted), never clamped; parameters beyond the robot file are refused."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from par4_description import load_params
from par4_sim import node_params
from par4_sim.simulation import SimConfig, SimStatus, Simulation

PARAMS = load_params()
CAMPAIGN = settings(max_examples=200, deadline=None)
floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


@CAMPAIGN
@given(values=st.lists(st.one_of(floats, st.integers(-10**30, 10**30)), max_size=8))
def test_random_commands_are_followed_within_the_limits_or_refused(values):
    s = Simulation(PARAMS, PARAMS.start_pose, SimConfig(velocity_limit=2.0, acceleration_limit=math.inf))
    ok, why = s.command(values)
    s.step(0.002)
    assert np.isfinite(s.q).all() and np.isfinite(s.qdot).all()
    good = len(values) == 4 and all(math.isfinite(float(v)) and abs(float(v)) <= 2.0 for v in values)
    if ok:
        assert good and np.abs(s.qdot).max() <= 2.0
    else:
        assert not good and why and s.refused == 1
        assert not s.qdot.any() and s.status == SimStatus.HOLD_BAD_COMMAND


values = st.one_of(floats, st.integers(-10**12, 10**12), st.booleans(), st.text(max_size=6), st.none(),
                   st.lists(floats, max_size=5))


@CAMPAIGN
@given(data=st.data())
def test_random_sim_parameters_are_refused_or_within_the_hardware_limits(data):
    vals = {s.name: s.default for s in node_params.SCHEMA}
    for spec in data.draw(st.lists(st.sampled_from(node_params.SCHEMA), max_size=4)):
        vals[spec.name] = data.draw(values)
    try:
        cfg = node_params.sim_config_from(vals)
    except ValueError as exc:
        assert str(exc)
        return
    beyond = node_params.hardware_problem(cfg, PARAMS)
    hw = PARAMS.hardware_limits
    ok = (cfg.velocity_limit <= hw.max_joint_velocity and cfg.command_timeout <= hw.max_command_timeout
          and cfg.max_command_age <= hw.max_command_timeout)
    assert (beyond is None) == ok, (beyond, cfg.velocity_limit, cfg.command_timeout, cfg.max_command_age)
