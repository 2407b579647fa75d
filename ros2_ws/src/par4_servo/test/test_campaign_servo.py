"""Safety campaign, servo core (hypothesis): random and adversarial inputs never move the robot.

Properties: ``Controller.step`` never raises on any input; its command is always finite and within
max_joint_velocity; on every bad input of :mod:`par4_servo.adversarial` it is zero (or, for one
flipped leg, that leg's edges are not used); random LegEdges messages convert or are refused with a
reason; random parameter values give a config within the robot file's hardware limits or a
ParamError naming the parameter.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from par4_description import load_params, model_edges
from par4_description.params import ParamError
from par4_interfaces.msg import LegEdge, LegEdges
from par4_servo.adversarial import KINDS, _nominal, bad_input
from par4_servo.config import ServoConfig
from par4_servo.control import Controller
from par4_servo.goal import GoalError, goal_from_pose
from par4_servo.messages import edges_to_arrays
from par4_servo.node_params import SCHEMA, servo_config
from par4_servo.status import ServoState

PARAMS = load_params()
GOAL = goal_from_pose(PARAMS, PARAMS.scenarios["general"])
ME = model_edges(PARAMS, None, PARAMS.start_pose)
CAMPAIGN = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


def _controller() -> Controller:
    return Controller(PARAMS, ServoConfig(), GOAL)


def _safe(out) -> None:
    assert np.isfinite(out.qdot).all() and np.isfinite(out.twist).all()
    assert np.abs(out.qdot).max() <= ServoConfig().max_joint_velocity * (1 + 1e-12)


@CAMPAIGN
@given(kind=st.sampled_from(sorted(KINDS)), seed=st.integers(0, 2**32 - 1))
def test_adversarial_inputs_never_command(kind, seed):
    n_c, n_p, valid, q = bad_input(PARAMS, kind, np.random.default_rng(seed))
    out = _controller().step(n_c, n_p, valid, q)
    _safe(out)
    must_be_zero = KINDS[kind][1]
    if must_be_zero:
        assert not out.qdot.any(), (kind, out.state.name, out.reason)
        assert out.state != ServoState.SERVOING, (kind, out.reason)
    else:  # one leg flipped: its flipped edges never enter N
        nominal, _ = _nominal(PARAMS, np.random.default_rng(seed))  # the same draws: the edges before the flip
        flipped = (n_c * nominal.n_c).sum(-1) < 0
        assert flipped.any() and not (out.used & flipped).any(), (out.used, flipped, out.reason)


@CAMPAIGN
@given(n_c=hnp.arrays(np.float64, (4, 2, 3), elements=floats), n_p=hnp.arrays(np.float64, (4, 2, 3), elements=floats),
       valid=hnp.arrays(np.bool_, (4, 2)), q=hnp.arrays(np.float64, 4, elements=floats))
def test_random_arrays_never_raise_and_never_command(n_c, n_p, valid, q):
    out = _controller().step(n_c, n_p, valid, q)
    _safe(out)
    assert not out.qdot.any(), out.reason  # random numbers are never a consistent measurement


@CAMPAIGN
@given(noise=hnp.arrays(np.float64, (4, 2, 3), elements=st.floats(-1e-3, 1e-3)), dq=st.floats(-0.02, 0.02))
def test_good_inputs_with_small_errors_stay_bounded(noise, dq):
    """Near-good inputs (normals off by up to 1e-3, joints by 0.02 rad): never unsafe, whatever the state."""
    n_c = ME.n_c + noise
    n_c /= np.linalg.norm(n_c, axis=-1, keepdims=True)
    p = n_c @ PARAMS.camera.K_inv
    n_p = p / np.linalg.norm(p, axis=-1, keepdims=True)
    _safe(_controller().step(n_c, n_p, np.ones((4, 2), dtype=bool), ME.q + dq))


@st.composite
def leg_edges(draw):
    msg = LegEdges()
    for _ in range(draw(st.integers(0, 12))):
        e = LegEdge(leg=draw(st.integers(0, 255)), edge=draw(st.integers(0, 255)), valid=draw(st.booleans()))
        e.normal_camera = draw(st.lists(floats, min_size=3, max_size=3))
        e.normal_pixel = draw(st.lists(floats, min_size=3, max_size=3))
        msg.edges.append(e)
    return msg


@CAMPAIGN
@given(msg=leg_edges())
def test_random_leg_edges_messages_are_converted_or_refused(msg):
    arrays, reason, detail = edges_to_arrays(msg)
    if arrays is None:
        assert reason.name == "MALFORMED_EDGES" and detail
        return
    out = _controller().step(*arrays, ME.q)
    _safe(out)


values = st.one_of(floats, st.integers(-10**20, 10**20), st.booleans(), st.text(max_size=8),
                   st.lists(floats, max_size=5), st.none())


@CAMPAIGN
@given(data=st.data())
def test_random_parameter_values_are_refused_or_within_the_hardware_limits(data):
    vals = {s.name: s.default for s in SCHEMA}
    for spec in data.draw(st.lists(st.sampled_from(SCHEMA), max_size=4)):
        value, err = spec.problem(data.draw(values))
        if err is None:
            vals[spec.name] = value
    try:
        config = servo_config(vals, PARAMS)
    except ParamError as exc:
        assert str(exc)
        return
    hw = PARAMS.hardware_limits
    assert config.max_joint_velocity <= hw.max_joint_velocity
    assert vals["watchdog_timeout"] <= hw.max_command_timeout
    assert config.unit_tolerance <= hw.max_unit_tolerance and config.spaces_tolerance <= hw.max_unit_tolerance
    assert config.max_closure_error <= hw.max_closure_error and config.goal_closure <= hw.max_closure_error
    assert all(math.isfinite(getattr(config, f)) for f in ("gain", "max_joint_velocity", "joint_limit_horizon"))


@CAMPAIGN
@given(X=hnp.arrays(np.float64, 4, elements=st.floats(-3.0, 3.0)))
def test_random_goal_poses_are_refused_or_inside_the_workspace(X):
    try:
        goal = goal_from_pose(PARAMS, X)
    except GoalError as exc:
        assert str(exc)
        return
    ws = PARAMS.workspace
    assert (X >= ws.lower).all() and (X <= ws.upper).all()
    lo, hi = PARAMS.joint_limits
    assert (goal.q >= lo).all() and (goal.q <= hi).all()
