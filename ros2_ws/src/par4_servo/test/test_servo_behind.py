"""A servo that falls behind the vision: stopped with SIGSTOP while edges keep coming, it answers
the newest edges when it runs again and counts the others (realtime, ``queue_policy newest``), or
answers every one with its own frame's joint state (``every``)."""

from __future__ import annotations

import re
import signal

import pytest
import rclpy

from par4_runtime.stamps import stamp_ns

from .test_servo_node import START, Harness, start_servo

pytestmark = pytest.mark.ros
STALLED = 8  # edges messages published while the servo is stopped


def _behind(tmp_path, queue_policy: str, frame_joints) -> tuple[list, list[int], int, str]:
    """Start a servo, stop it (SIGSTOP) while STALLED frames are published (``frame_joints(h, t)``
    publishes a frame's joint states, then its edges go out), let it run again; -> (its statuses
    after the stop, the frames' stamps, its exit code, its log)."""
    rclpy.init()
    proc = start_servo(tmp_path, queue_policy=queue_policy, watchdog_timeout=1.0,
                       **{"hardware_limits.max_command_timeout": 1.0})
    h = Harness()
    try:
        assert h.ready(), proc.log_text()
        h.cycle()
        before = len(h.statuses)
        proc.send(signal.SIGSTOP)
        try:
            stalled = []
            for _ in range(STALLED):
                h.t += 4_000_000
                frame_joints(h, h.t)
                h.pub_edges.publish(h.edges_msg(t_ns=h.t))
                stalled.append(h.t)
            h.spin(0.2)
        finally:
            proc.send(signal.SIGCONT)
        assert h.spin_until(lambda: any(stamp_ns(s.header.stamp) == stalled[-1] for s in h.statuses), 60.0), \
            proc.log_text()
        h.spin(0.3)
        statuses = h.statuses[before:]
    finally:
        h.node.destroy_node()
        rclpy.try_shutdown()
        code = proc.stop()
    return statuses, stalled, code, proc.log_text()


def test_a_servo_behind_answers_the_newest_edges_and_counts_the_skipped(tmp_path):
    statuses, stalled, code, log = _behind(tmp_path, "newest", lambda h, t: h.joints(START.q, t - 1_000_000))
    after = [stamp_ns(s.header.stamp) for s in statuses if stamp_ns(s.header.stamp) in stalled]
    assert code == 0, log
    m = re.search(r"answered (\d+) edges messages, (\d+) lost before the servo .*, (\d+) skipped for newer edges", log)
    assert m, log
    lost, skipped = int(m.group(2)), int(m.group(3))
    assert after[-1] == stalled[-1] and after == sorted(after) and lost == 0, (after, stalled)
    assert len(after) + skipped == STALLED and skipped >= 1, (after, skipped)
    assert "for newer ones" in log.split("answered")[0]


def test_newest_pairs_each_edges_with_their_frames_joint_state_and_tells_which_input_stopped(tmp_path):
    """``queue_policy newest`` takes the joint states when edges come and at each watchdog tick: a
    joint state published after its edges still pairs with them, and when the edges stop while the
    joint states go on, the hold names the edges only."""
    rclpy.init()
    proc = start_servo(tmp_path, queue_policy="newest", watchdog_timeout=1.0,
                       **{"hardware_limits.max_command_timeout": 1.0})
    h = Harness()
    try:
        assert h.ready(), proc.log_text()
        assert h.set_params(watchdog_timeout=0.2, joint_sync_timeout=1.0).successful
        h.t += 10_000_000
        t = h.t
        h.joints(START.q + 0.2, t - 2_000_000)  # the frame before: does not fit the edges
        h.spin(0.05)
        h.pub_edges.publish(h.edges_msg(t_ns=t))
        h.spin(0.05)
        h.joints(START.q, t)  # the frame's own, after its edges
        assert h.spin_until(lambda: any(stamp_ns(s.header.stamp) == t for s in h.statuses)), proc.log_text()
        s = next(s for s in h.statuses if stamp_ns(s.header.stamp) == t)
        assert s.state == s.STATE_SERVOING, s.reason
        assert h.set_params(joint_sync_timeout=0.005).successful
        assert h.cycle().state == s.STATE_SERVOING  # edges and joint state last received together
        n = len(h.statuses)

        def held() -> bool:
            h.t += 10_000_000
            h.joints(START.q, h.t)
            h.spin(0.01)
            return any(x.state == x.STATE_HOLDING for x in h.statuses[n:])

        assert h.spin_until(held, 5.0), proc.log_text()
        hold = next(x for x in h.statuses[n:] if x.state == x.STATE_HOLDING)
        assert "edges stale" in hold.reason and "joint states stale" not in hold.reason, hold.reason
    finally:
        h.node.destroy_node()
        rclpy.try_shutdown()
        assert proc.stop() == 0, proc.log_text()


def test_every_pairs_each_edges_of_a_backlog_with_their_frames_joint_state(tmp_path):
    """Behind a backlog of frames, each with a joint state that does not fit the edges and 2 ms
    later the frame's own, ``queue_policy every`` answers each edges message with its own frame's:
    the joint states waiting are taken before the pairing, not one per wake-up."""

    def frame_joints(h, t):
        h.joints(START.q + 0.2, t - 2_000_000)  # the joint state between two frames
        h.joints(START.q, t)

    statuses, stalled, code, log = _behind(tmp_path, "every", frame_joints)
    answers = {stamp_ns(s.header.stamp): s for s in statuses}
    assert code == 0, log
    assert sorted(answers.keys() & set(stalled)) == stalled, (sorted(answers), stalled)
    wrong = [(t, answers[t].reason) for t in stalled if answers[t].state != answers[t].STATE_SERVOING]
    assert not wrong, wrong
