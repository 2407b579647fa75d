"""The simulation core: integration, limits, refused commands, timeout, FGM failure, lockstep bookkeeping."""

import math

import numpy as np
import pytest

from par4_description import igm, load_params
from par4_sim.simulation import Lockstep, SimConfig, SimStatus, Simulation, validate_command

PARAMS = load_params()
X0 = np.asarray(PARAMS.start_pose, dtype=float)
DT = 0.002


def sim(**cfg) -> Simulation:
    return Simulation(PARAMS, X0, SimConfig(**cfg))


def test_starts_at_rest_at_the_initial_pose():
    s = sim()
    np.testing.assert_allclose(s.q, igm(PARAMS.robot, X0))
    assert np.all(s.qdot == 0.0) and s.status == SimStatus.HOLD_NO_COMMAND


def test_constant_command_is_integrated_exactly():
    s = sim(acceleration_limit=math.inf)
    q0 = s.q.copy()
    v = np.array([0.1, -0.05, 0.2, 0.0])
    s.command(v)
    for _ in range(50):
        s.step(DT)
    # 50 steps of 2 ms at v: q = q0 + 0.1 s * v
    np.testing.assert_allclose(s.q, q0 + 0.1 * v, atol=1e-12)
    np.testing.assert_allclose(s.qdot, v)
    np.testing.assert_allclose(igm(PARAMS.robot, s.X), s.q, atol=1e-9)  # the pose is the FGM of q
    assert s.status == SimStatus.MOVING


def test_command_beyond_the_velocity_limit_is_refused_not_clamped():
    s = sim(velocity_limit=1.0, acceleration_limit=math.inf)
    s.command([0.5, 0.5, 0.0, 0.0])
    s.step(DT)
    np.testing.assert_allclose(s.qdot, [0.5, 0.5, 0.0, 0.0])
    for bad in ([0.8, 2.0, -1.0, 0.0], [1e300, 0.0, 0.0, 0.0], [0.0, 0.0, -1.5, 0.0]):
        ok, why = s.command(bad)
        assert not ok and "beyond the velocity limit 1 rad/s" in why, why
        s.step(DT)
        assert not s.qdot.any() and s.status == SimStatus.HOLD_BAD_COMMAND
    assert s.refused == 3
    ok, _ = s.command([1.0, -1.0, 0.0, 0.0])  # at the limit: accepted
    assert ok


def test_velocity_limit_lowered_at_run_time_scales_the_active_command():
    s = sim(velocity_limit=2.0, acceleration_limit=math.inf)
    s.command([0.8, 2.0, -1.0, 0.0])
    s.config.velocity_limit = 1.0
    s.step(DT)
    # largest component 2.0 -> 1.0: factor 1/2 on all, direction kept
    np.testing.assert_allclose(s.qdot, [0.4, 1.0, -0.5, 0.0])


def test_acceleration_limit_ramps_the_velocity():
    s = sim(acceleration_limit=50.0)
    s.command([1.0, 0.5, 0.0, 0.0])
    s.step(DT)
    # a change of at most 50 rad/s^2 * 2 ms = 0.1 rad/s on the largest joint, same factor on the others
    np.testing.assert_allclose(s.qdot, [0.1, 0.05, 0.0, 0.0])
    for _ in range(9):
        s.step(DT)
    np.testing.assert_allclose(s.qdot, [1.0, 0.5, 0.0, 0.0])


def test_joint_limits_hold_and_stop_the_joint():
    params = load_params(overrides={"joint_limits_deg": [30.0, 45.0]})
    s = Simulation(params, X0, SimConfig(acceleration_limit=math.inf))
    s.command([0.5, 0.5, 0.5, 0.5])
    statuses = set()
    for _ in range(250):
        s.command([0.5, 0.5, 0.5, 0.5], s.t)
        statuses.add(s.step(DT).status)
        assert np.all(s.q <= math.radians(45.0) + 1e-12)
    assert SimStatus.JOINT_LIMIT in statuses
    assert s.q[2] == pytest.approx(math.radians(45.0)) and s.qdot[2] == 0.0


@pytest.mark.parametrize(
    ("values", "why"),
    [([0.1, 0.1, 0.1], "expected 4"), ([0.1] * 5, "expected 4"), ([math.nan, 0, 0, 0], "non-finite"),
     ([0, 0, math.inf, 0], "non-finite"), (["a", 0, 0, 0], "not numbers")],
)  # fmt: skip
def test_bad_commands_are_refused_and_the_robot_holds(values, why):
    s = sim(acceleration_limit=math.inf)
    s.command([0.2, 0.2, 0.2, 0.2])
    s.step(DT)
    ok, reason = s.command(values)
    assert not ok and why in reason
    info = s.step(DT)
    assert info.status == SimStatus.HOLD_BAD_COMMAND and np.all(s.qdot == 0.0)
    q = s.q.copy()
    for _ in range(20):
        s.step(DT)
    np.testing.assert_array_equal(s.q, q)
    assert s.refused == 1
    assert s.command([0.1, 0.0, 0.0, 0.0])[0]  # a valid command moves it again
    s.step(DT)
    assert s.status == SimStatus.MOVING


def test_validate_command():
    v, why = validate_command((1, 2, 3, 4))
    assert why == "" and v.tolist() == [1.0, 2.0, 3.0, 4.0]
    assert validate_command([])[0] is None


def test_command_stream_that_stops_times_out():
    s = sim(acceleration_limit=math.inf, command_timeout=0.1)
    s.command([0.2, 0.2, 0.2, 0.2], 0.0)
    s.advance_to(0.098)
    assert s.status == SimStatus.MOVING and np.all(s.qdot == 0.2)
    s.advance_to(0.104)
    assert s.status == SimStatus.HOLD_NO_COMMAND and np.all(s.qdot == 0.0)


def test_stamped_command_older_than_its_bound_is_refused_and_the_robot_holds():
    s = sim(acceleration_limit=math.inf, command_timeout=0.5)
    v = [0.2, 0.2, 0.2, 0.2]
    assert s.command_stamped(v, 0.0, -0.02, 0.05)[0]  # 20 ms old: moves
    s.advance_to(0.01)
    assert s.status == SimStatus.MOVING and np.all(s.qdot == 0.2)
    q = s.q.copy()
    ok, why = s.command_stamped(v, 0.01, 0.01 - 0.0501, 0.05)  # 50.1 ms old: refused, zero at once
    assert not ok and "50.1 ms old" in why and s.refused_stale == 1 and s.refused == 0
    s.advance_to(0.02)
    assert s.status == SimStatus.HOLD_STALE_COMMAND and not s.qdot.any()
    np.testing.assert_array_equal(s.q, q)
    ok, why = s.command_stamped(v, 0.02, 0.02 + 0.06, 0.05)  # ahead of the clock: the clocks disagree
    assert not ok and "ahead of the clock" in why and s.refused_stale == 2
    assert s.command_stamped(v, 0.02, 0.02 - 0.049, 0.05)[0]  # within the bound: accepted
    ok, why = s.command_stamped([math.nan, 0.0, 0.0, 0.0], 0.02, 0.02, 0.05)  # fresh but bad: the usual refusal
    assert not ok and s.refused == 1 and s.refused_stale == 2


def test_accepted_stamped_command_acts_only_until_its_stamp_plus_the_bound():
    """Not until command_timeout after its arrival: a command from an image 30 ms old acts 20 ms."""
    s = sim(acceleration_limit=math.inf, command_timeout=0.5, max_step=0.01)
    q0 = s.q.copy()
    v = np.array([0.2, -0.1, 0.2, 0.1])
    assert s.command_stamped(v, 0.01, -0.02, 0.05)[0]
    s.advance_to(0.029)
    assert s.status == SimStatus.MOVING
    s.advance_to(0.2)
    np.testing.assert_allclose(s.q, q0 + v * (0.03 - 0.01), atol=1e-12)  # from its arrival to stamp + 50 ms
    assert s.status == SimStatus.HOLD_STALE_COMMAND and not s.qdot.any()
    # a newer command takes over before the old one expires, and acts until its own bound
    assert s.command_stamped(v, 0.2, 0.19, 0.05)[0]
    assert s.command_stamped(2 * v, 0.21, 0.21, 0.05)[0]
    s.advance_to(0.25)
    np.testing.assert_allclose(s.qdot, 2 * v)
    s.advance_to(0.3)
    np.testing.assert_allclose(s.q, q0 + v * 0.02 + v * 0.01 + 2 * v * 0.05, atol=1e-12)
    assert s.status == SimStatus.HOLD_STALE_COMMAND


def test_latency_delays_the_command():
    s = sim(acceleration_limit=math.inf, command_latency=0.05)
    q0 = s.q.copy()
    s.command([0.2, 0.2, 0.2, 0.2], 0.0)
    s.advance_to(0.05)
    np.testing.assert_array_equal(s.q, q0)  # nothing yet
    s.advance_to(0.1)
    np.testing.assert_allclose(s.q, q0 + 0.2 * 0.05, atol=1e-12)


def test_unsolvable_pose_stops_at_the_last_valid_state():
    """Opposite motions of neighbouring arms turn the nacelle towards theta = 90 deg, where the FGM fails."""
    s = sim(velocity_limit=5.0, acceleration_limit=math.inf, command_timeout=10.0)
    s.command([0.3, -0.3, 0.3, -0.3])
    for _ in range(3000):
        info = s.step(DT)
        if info.status == SimStatus.FGM_FAILED:
            break
    assert s.status == SimStatus.FGM_FAILED and "FGM" in s.reason
    q, X = s.q.copy(), s.X.copy()
    assert np.all(s.qdot == 0.0)
    for _ in range(5):
        s.step(DT)
    np.testing.assert_array_equal(s.q, q)
    np.testing.assert_array_equal(s.X, X)
    np.testing.assert_allclose(igm(PARAMS.robot, X), q, atol=1e-9)  # the state kept is consistent
    s.command([-0.3, 0.3, -0.3, 0.3])  # and it can move back
    s.step(DT)
    assert s.status == SimStatus.MOVING


def test_encoder_noise_is_seeded():
    a, b = sim(encoder_noise=1e-3, seed=5), sim(encoder_noise=1e-3, seed=5)
    ra = np.array([a.measured_q() for _ in range(2000)])
    rb = np.array([b.measured_q() for _ in range(2000)])
    np.testing.assert_array_equal(ra, rb)
    assert (ra - a.q).std() == pytest.approx(1e-3, rel=0.05)
    np.testing.assert_array_equal(sim().measured_q(), sim().q)


def test_initial_pose_is_checked():
    with pytest.raises(ValueError, match="unreachable"):
        Simulation(PARAMS, np.array([0.0, 0.0, -3.0, 0.0]))
    with pytest.raises(ValueError, match="outside the limits"):
        Simulation(load_params(overrides={"joint_limits_deg": [50.0, 90.0]}), X0)
    with pytest.raises(ValueError, match="velocity_limit"):
        sim(velocity_limit=0.0)


def test_lockstep_bookkeeping():
    ls = Lockstep(camera_rate=300.0, t0_ns=1_000_000_000_000, joint_state_rate=900.0)
    assert ls.substeps == 3
    assert ls.stamp_ns() == 1_000_000_000_000
    assert ls.stamp_ns(3) == 1_000_000_000_000 + 10_000_000  # 3 frames at 300 Hz = 10 ms
    assert ls.substep_stamp_ns(3) == ls.stamp_ns(1)
    assert not ls.accept(ls.stamp_ns() + 1)
    assert ls.accept(ls.stamp_ns()) and not ls.accept(ls.stamp_ns())  # only the first answer
    ls.next_frame()
    assert not ls.accept(ls.stamp_ns(0)) and ls.late == 1
    assert ls.accept(ls.stamp_ns()) and ls.sim_time() == pytest.approx(1 / 300)


def test_advance_to_applies_each_command_from_its_time_with_one_fgm():
    s = sim(acceleration_limit=math.inf, command_timeout=0.05, max_step=0.01)
    q0 = s.q.copy()
    v = np.array([0.2, 0.2, 0.2, 0.2])
    s.command(v, 0.0123)  # arrives between two updates of the state
    s.advance_to(0.03)
    np.testing.assert_allclose(s.q, q0 + v * (0.03 - 0.0123), atol=1e-12)
    s.advance_to(0.1)  # times out at 0.0623: moved for exactly 0.05 s in all
    np.testing.assert_allclose(s.q, q0 + v * 0.05, atol=1e-12)
    assert s.status == SimStatus.HOLD_NO_COMMAND
    np.testing.assert_allclose(igm(PARAMS.robot, s.X), s.q, atol=1e-9)


def test_fast_fgm_agrees_with_the_library():
    from par4_description import fgm
    from par4_description.geometry import random_poses

    s = sim()
    rng = np.random.default_rng(0)
    for X in random_poses(PARAMS, 50, rng):
        q = igm(PARAMS.robot, X)
        s.X = X + rng.normal(0.0, 1e-3, 4)  # a warm start near the solution
        np.testing.assert_allclose(s._fgm(q), fgm(PARAMS.robot, q, s.X), atol=1e-10)
