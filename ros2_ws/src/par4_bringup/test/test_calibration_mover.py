"""The calibration collection's joint mover (pure core): bounded, arrives, holds still, refuses bad input."""

from __future__ import annotations

import numpy as np
import pytest

from par4_bringup.calibration_collect_mover import JointMover, MoverSettings


def drive(mover: JointMover, q0, target, dt=0.01, steps=5000, lag=0):
    """Integrate the commands on an ideal robot (the command acts ``lag`` steps late) -> (q, qdots, still step)."""
    q = np.array(q0, dtype=float)
    mover.set_target(np.asarray(target, dtype=float))
    queue = [np.zeros(4)] * lag
    qdots = []
    for k in range(steps):
        out = mover.step(q, k * dt)
        qdots.append(out.qdot)
        queue.append(out.qdot)
        q = q + queue.pop(0) * dt
        if out.still:
            return q, np.array(qdots), k
    return q, np.array(qdots), None


@pytest.mark.parametrize("lag", [0, 3])
def test_bounded_arrives_and_holds(lag):
    s = MoverSettings(max_velocity=0.4, max_acceleration=2.0, settle_time=0.3)
    rng = np.random.default_rng(3)
    for _ in range(20):
        q0, target = rng.uniform(-1, 1, 4), rng.uniform(-1, 1, 4)
        q, qdots, k = drive(JointMover(s), q0, target, lag=lag)
        assert k is not None, "never still"
        assert np.max(np.abs(qdots)) <= s.max_velocity + 1e-12
        assert np.max(np.abs(np.diff(qdots, axis=0))) <= s.max_acceleration * 0.01 + 1e-12
        assert np.max(np.abs(q - target)) <= s.tolerance
        assert not np.any(qdots[-1])
        # the hold lasted settle_time with zero command at the end
        assert np.all(qdots[-int(0.3 / 0.01):] == 0.0)


def test_straight_line_in_joint_space():
    """Saturated, the command keeps the direction of q* - q: the joints move on one line."""
    q0, target = np.zeros(4), np.array([0.8, -0.2, 0.1, 0.4])
    mover = JointMover(MoverSettings(max_acceleration=1e6))
    mover.set_target(target)
    mover.step(q0, 0.0)
    out = mover.step(q0, 0.01)
    assert np.max(np.abs(out.qdot)) == pytest.approx(0.5)
    assert np.allclose(out.qdot / np.linalg.norm(out.qdot), target / np.linalg.norm(target))


def test_hold_restarts_when_it_moves():
    s = MoverSettings(settle_time=0.2)
    m = JointMover(s)
    m.set_target(np.zeros(4))
    assert not m.step(np.zeros(4), 0.0).still
    assert not m.step(np.full(4, 5e-5), 0.15).still  # spread 5e-5 > still_tolerance: the hold starts again
    assert not m.step(np.full(4, 5e-5), 0.3).still
    assert m.step(np.full(4, 5e-5), 0.36).still
    assert not m.step(np.full(4, 1e-3), 0.4).still  # pushed out of the tolerance


def test_bad_input_refused():
    m = JointMover()
    with pytest.raises(ValueError, match="no target"):
        m.step(np.zeros(4), 0.0)
    m.set_target(np.zeros(4))
    with pytest.raises(ValueError, match="finite"):
        m.step(np.array([0.0, np.nan, 0.0, 0.0]), 0.0)
    with pytest.raises(ValueError, match="4 finite"):
        m.set_target(np.zeros(3))
    with pytest.raises(ValueError, match="max_velocity"):
        MoverSettings(max_velocity=0.0)

