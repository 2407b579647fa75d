"""The servo node's safety against a hostile user: parameters bounded by the robot file's
hardware_limits, locked, never unset; goals outside the workspace; stale and sign-flipped edges."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rcl_interfaces.srv import SetParametersAtomically
from rclpy.parameter import Parameter

from par4_runtime.processes import wait_for

pytestmark = pytest.mark.ros


def _servo_node_tests():
    """The harness of test_servo_node.py (tests are imported by path: --import-mode=importlib)."""
    spec = importlib.util.spec_from_file_location("_servo_node_harness", Path(__file__).with_name("test_servo_node.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_h = _servo_node_tests()
GOAL_DEG, START, Harness, S, start_servo = _h.GOAL_DEG, _h.START, _h.Harness, _h.S, _h.start_servo


@pytest.fixture(scope="module")
def ros():
    import rclpy

    rclpy.init()
    yield
    rclpy.try_shutdown()


def _unset(tester: Harness, name: str):
    req = SetParametersAtomically.Request(parameters=[Parameter(name, Parameter.Type.NOT_SET).to_parameter_msg()])
    fut = tester.set_params_client.call_async(req)
    assert tester.spin_until(fut.done)
    return fut.result().result


def _servo(tmp_path, ns: str, **params):
    proc = start_servo(tmp_path, name=ns, namespace=f"/{ns}", watchdog_timeout=0.2, **params)
    tester = Harness(f"/{ns}")
    assert tester.ready(), proc.log_text()
    return proc, tester


def test_safety_parameters_bounded_never_unset_goals_checked(ros, tmp_path):
    proc, t = _servo(tmp_path, "bounded")
    try:
        for kw in ({"watchdog_timeout": 1e9}, {"max_joint_velocity": 1e308}, {"unit_tolerance": 1e9},
                   {"max_closure_error": 1e9}, {"spaces_tolerance": 1.0}):
            r = t.set_params(**kw)
            assert not r.successful and "hardware_limits" in r.reason, (kw, r.reason)
        assert t.set_params(max_joint_velocity=2.0, watchdog_timeout=0.3).successful  # at / within the bounds
        r = _unset(t, "goal_pose")
        assert not r.successful and "cannot be unset" in r.reason, r.reason
        r = _unset(t, "watchdog_timeout")
        assert not r.successful, r.reason
        r = t.set_params(goal_pose=[0.0, 0.0, -0.9, 80.0])
        assert not r.successful and "outside the workspace" in r.reason and "theta = 80" in r.reason, r.reason
        assert t.set_params(goal_pose=GOAL_DEG).successful  # still declared: later sets work
        s = t.cycle()
        assert s.state == S.STATE_SERVOING, s.reason
        # Sign-flipped normals (all 8): zero command and the reason.
        s = t.cycle(n_c=-START.n_c, n_p=-START.n_p)
        assert s.state == S.STATE_HOLDING and "wrong side" in s.reason and not any(s.joint_velocities), s.reason
        # Edges 300 ms older than the newest joint state: never used.
        t.t += 10_000_000
        t.joints(START.q, t.t)
        t.spin(0.03)
        t.pub_edges.publish(t.edges_msg(t_ns=t.t - 300_000_000))
        stamp = t.stamp(t.t - 300_000_000)
        assert t.spin_until(lambda: any(x.header.stamp == stamp for x in t.statuses))
        s = next(x for x in t.statuses if x.header.stamp == stamp)
        assert s.state == S.STATE_HOLDING and "300.0 ms old" in s.reason and not any(s.joint_velocities), s.reason
    finally:
        t.node.destroy_node()
        assert proc.stop() == 0, proc.log_text()


def test_locked_safety_parameters_and_out_of_bounds_start(ros, tmp_path):
    proc, t = _servo(tmp_path, "locked", lock_safety_parameters=True)
    try:
        for kw in ({"max_joint_velocity": 0.5}, {"watchdog_timeout": 0.1}, {"cond_halt": 2e4}):
            r = t.set_params(**kw)
            assert not r.successful and "locked" in r.reason, (kw, r.reason)
        assert t.set_params(gain=2.0).successful  # not a safety parameter
        assert not t.set_params(lock_safety_parameters=False).successful
    finally:
        t.node.destroy_node()
        assert proc.stop() == 0, proc.log_text()
    bad = start_servo(tmp_path, name="beyond", namespace="/beyond", max_joint_velocity=10.0)
    assert wait_for(lambda: not bad.alive(), 20.0)
    assert bad.returncode() == 2 and "hardware_limits.max_joint_velocity" in bad.log_text(), bad.log_text()


@pytest.fixture(scope="module")
def fuzzed(ros, tmp_path_factory):
    proc, t = _servo(tmp_path_factory.mktemp("fuzz"), "fuzzed")
    try:
        yield t
    finally:
        t.node.destroy_node()
        assert proc.stop() == 0, proc.log_text()  # it survived every input


def _kinds():
    from par4_servo.adversarial import KINDS

    return sorted(k for k, (_, zero) in KINDS.items() if zero and k != "wrong_shapes")  # a message has 8 x 3


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(kind=st.sampled_from(_kinds()), seed=st.integers(0, 2**32 - 1))
def test_adversarial_messages_into_a_running_servo_never_command(fuzzed, kind, seed):
    import numpy as np

    from par4_description import load_params
    from par4_servo.adversarial import bad_input

    n_c, n_p, valid, q = bad_input(load_params(), kind, np.random.default_rng(seed))
    if np.shape(q) != (4,):
        return
    s = fuzzed.cycle(q=q, n_c=n_c, n_p=n_p, valid=valid)
    assert s.state != S.STATE_SERVOING and not any(s.joint_velocities), (kind, s.reason)
