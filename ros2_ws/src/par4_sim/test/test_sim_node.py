"""sim_node as a process, realtime mode: every topic at its rate, commands integrated, limits, bad input."""

import math
import time

import numpy as np
import pytest

from par4_description import igm, load_params, names
from par4_runtime.processes import wait_for
from par4_sim.testing import rate, start_sim, wait_images

pytestmark = pytest.mark.ros
PARAMS = load_params()


def test_publishes_every_topic_at_its_rate(tmp_path, probe):
    sim = start_sim(tmp_path, camera_rate=100.0, joint_state_rate=500.0, marker_rate=10.0)
    try:
        assert wait_images(probe, 5, 30.0, sim), sim.log_text()
        time.sleep(3.0)
        images, joints = probe.snapshot()
        with probe.lock:
            infos, poses, markers = list(probe.infos), list(probe.poses), list(probe.markers)
    finally:
        assert sim.stop() == 0, sim.log_text()
    # Rates from the stamps (generous bounds: the machine is shared).
    assert 50.0 < rate([i[0] for i in images]) < 101.0
    assert 150.0 < rate([j[0] for j in joints]) < 505.0
    assert len(markers) >= 15 and markers[-1] >= 4 + 4 + 8 + 3  # arms, crossbars, legs, nacelle...
    # Image format, and camera_info / ground truth with the image's stamp.
    t, _, h, w, enc, step, size, frame = images[-1]
    assert (h, w, enc, step, size, frame) == (480, 640, "mono8", 640, 640 * 480, names.CAMERA_FRAME)
    image_stamps = {i[0] for i in images}
    assert len(image_stamps & {s for s, _ in infos}) >= len(images) - 2
    assert len(image_stamps & {s for s, _ in poses}) >= len(images) - 2
    info = infos[-1][1]
    np.testing.assert_allclose(np.reshape(info.k, (3, 3)), PARAMS.camera.K)
    assert (info.width, info.height, info.header.frame_id) == (640, 480, names.CAMERA_FRAME)
    pose = poses[-1][1].pose
    np.testing.assert_allclose([pose.position.x, pose.position.y, pose.position.z], PARAMS.start_pose[:3], atol=1e-9)
    assert 2.0 * math.atan2(pose.orientation.z, pose.orientation.w) == pytest.approx(0.0, abs=1e-9)
    # At rest at the start pose, every joint state is the IGM of the start pose (no encoder noise).
    np.testing.assert_allclose(joints[-1][1], igm(PARAMS.robot, PARAMS.start_pose), atol=1e-12)
    assert np.all(joints[-1][2] == 0.0)


def _joints_between(probe, t0, t1):
    """The joint states stamped in [t0, t1], once the probe has one stamped after t1: a loaded host
    delivers them late (stamped on their schedule), and the window would be cut short."""
    wait_for(lambda: any(j[0] > t1 for j in probe.snapshot()[1][-5:]), 5.0)
    _, joints = probe.snapshot()
    return [j for j in joints if t0 <= j[0] <= t1]


def _stream(probe, values, seconds, period=0.02):
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        probe.send_command(values)
        time.sleep(period)


def test_commands_limits_bad_input_and_timeout(tmp_path, probe):
    # max_command_age above command_timeout: the stream's end is the timeout's (the stamp's bound: below)
    sim = start_sim(tmp_path, velocity_limit=0.5, acceleration_limit=20.0, command_timeout=0.1, camera_rate=50.0,
                    max_command_age=0.3)
    try:
        assert wait_images(probe, 3, 30.0, sim), sim.log_text()
        now = lambda: probe.node.get_clock().now().nanoseconds  # noqa: E731

        # 1. A command at the velocity limit (the nacelle going up, about qdot = D_inv (0, 0, 1, 0)).
        t0 = now()
        _stream(probe, [-0.5, -0.5, -0.4, -0.4], 0.8)
        t1 = now()
        js = _joints_between(probe, t0, t1)
        v = np.array([j[2] for j in js])
        assert np.max(np.abs(v)) <= 0.5 + 1e-12
        np.testing.assert_allclose(v[-1], [-0.5, -0.5, -0.4, -0.4], atol=1e-12)
        # q moved as integrated: over the longest run of joint states at the limited velocity,
        # q(t2) - q(t1) = qdot (t2 - t1) with the stamps (the state is published at its own time)
        stamps = np.array([j[0] for j in js]) * 1e-9
        q = np.array([j[1] for j in js])
        full = np.all(np.abs(v - v[-1]) < 1e-12, axis=1)
        runs = np.split(np.arange(len(full)), np.flatnonzero(np.diff(full.astype(int))) + 1)
        run = max((r for r in runs if full[r[0]]), key=len)
        assert len(run) >= 5
        i1, i2 = run[0], run[-1]
        np.testing.assert_allclose(q[i2] - q[i1], v[-1] * (stamps[i2] - stamps[i1]), atol=1e-6)
        assert q[0][0] - q[-1][0] > 0.2  # about 0.5 rad/s for most of the 0.8 s

        # 2. Bad commands (NaN, wrong length, beyond the velocity limit): refused, the robot holds.
        t2 = now()
        for _ in range(10):
            probe.send_command([math.nan, 0.0, 0.0, 0.0])
            probe.send_command([0.1, 0.1, 0.1])
            probe.send_command([-2.0, -2.0, -1.6, -1.6])
            time.sleep(0.03)
        t3 = now()
        late = _joints_between(probe, t2 + 100_000_000, t3)  # after 0.1 s (stop within 0.5/20 = 25 ms)
        assert late and all(np.all(j[2] == 0.0) for j in late)
        assert np.ptp(np.array([j[1] for j in late]), axis=0).max() == 0.0
        assert wait_for(lambda: "refused servo/commands" in sim.log_text(), 5.0), sim.log_text()

        # 3. A valid stream that stops: zero velocity after the 0.1 s timeout.
        _stream(probe, [0.3, 0.3, 0.3, 0.3], 0.5)
        t4 = now()
        # at the commanded velocity while it streamed (a late joint state may already be the timeout's)
        moving = _joints_between(probe, t4 - 300_000_000, t4)
        assert moving and any(j[2][2] == pytest.approx(0.3) for j in moving), [j[2][2] for j in moving]
        time.sleep(0.5)
        after = _joints_between(probe, t4 + 200_000_000, now())  # 0.1 s timeout + 15 ms of deceleration
        assert after and all(np.all(j[2] == 0.0) for j in after)
        assert wait_for(lambda: "command stream stopped" in sim.log_text(), 5.0), sim.log_text()
    finally:
        assert sim.stop() == 0, sim.log_text()


def test_late_stamped_commands_are_not_applied_fresh_ones_are(tmp_path, probe):
    """servo/commands_stamped: a command whose stamp (its image) is older than max_command_age is
    refused (zero velocity, counted, logged); a fresh one is followed, and only until its stamp +
    max_command_age, not command_timeout after it came."""
    age = 0.1  # above the delivery delays of a loaded machine, below command_timeout
    sim = start_sim(tmp_path, velocity_limit=0.5, acceleration_limit=20.0, command_timeout=0.5, camera_rate=50.0,
                    max_command_age=age)
    try:
        assert wait_images(probe, 3, 30.0, sim), sim.log_text()
        now = lambda: probe.node.get_clock().now().nanoseconds  # noqa: E731
        v = [0.3, 0.3, 0.3, 0.3]

        # 1. Late: stamped 0.2 s before the clock (an image answered long after it was taken).
        t0 = now()
        t_end = time.monotonic() + 0.6
        while time.monotonic() < t_end:
            probe.send_command(v, now() - 200_000_000)
            time.sleep(0.02)
        late = _joints_between(probe, t0, now())
        assert len(late) > 50 and all(np.all(j[2] == 0.0) for j in late)
        assert np.ptp(np.array([j[1] for j in late]), axis=0).max() == 0.0  # not moved at all
        refused = "ms old (max_command_age 100 ms"
        assert wait_for(lambda: refused in sim.log_text(), 5.0), sim.log_text()

        # 2. Fresh: stamped now, followed.
        t_end = time.monotonic() + 0.5
        last = now()
        while time.monotonic() < t_end:
            last = now()
            probe.send_command(v, last)
            time.sleep(0.01)
        moving = _joints_between(probe, last - 300_000_000, last)
        # followed (a gap of more than max_command_age in the stream, this process not scheduled on a
        # loaded machine, stops it meanwhile: the stamp rule again)
        newest = [round((j[0] - last) * 1e-6, 1) for j in probe.snapshot()[1][-5:]]  # [ms] from the last command
        assert any(np.allclose(j[2], v) for j in moving), ([((j[0] - last) * 1e-6, j[2][0]) for j in moving], newest)

        # 3. The stream stops: the robot stops by the last stamp + max_command_age (+ the deceleration,
        # 0.3 / 20 = 15 ms, + one joint state), long before command_timeout (0.5 s) after it came.
        stop_by = last + int((age + 0.015 + 0.004) * 1e9)
        time.sleep(0.3)
        after = _joints_between(probe, stop_by, last + 250_000_000)
        assert after and all(np.all(j[2] == 0.0) for j in after), [(j[0] - last, j[2]) for j in after[:3]]
        assert wait_for(lambda: "no command stamped within max_command_age" in sim.log_text(), 5.0), sim.log_text()
    finally:
        assert sim.stop() == 0, sim.log_text()
    assert "commands stamped more than max_command_age" in sim.log_text()


def test_stamped_command_bound_is_a_bounded_safety_parameter(tmp_path):
    sim = start_sim(tmp_path, max_command_age=1e9)  # beyond hardware_limits.max_command_timeout
    assert wait_for(lambda: not sim.alive(), 30.0)
    assert sim.stop() == 2
    log = sim.log_text()
    assert "max_command_age" in log and "hardware_limits" in log and "Traceback" not in log, log


@pytest.mark.parametrize(
    ("params", "message"),
    [({"camera_rate": -1.0}, "camera_rate"), ({"mode": "fast"}, "mode"),
     ({"initial_pose": [0.0, 0.0, -3.0, 0.0]}, "unreachable"), ({"camera.fx": -5.0}, "camera.fx")],
)  # fmt: skip
def test_invalid_parameters_stop_the_node_with_a_clear_message(tmp_path, params, message):
    sim = start_sim(tmp_path, **params)
    assert wait_for(lambda: not sim.alive(), 30.0)
    assert sim.stop() == 2
    log = sim.log_text()
    assert message in log and "Traceback" not in log, log


def test_runtime_parameters_checked_and_applied(tmp_path, probe):
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    sim = start_sim(tmp_path, camera_rate=50.0)
    try:
        assert wait_images(probe, 3, 30.0, sim), sim.log_text()
        client = AsyncParameterClient(probe.node, "par4_sim")
        assert client.wait_for_services(10.0)

        def set_(name, value):
            future = client.set_parameters([Parameter(name, value=value)])
            assert wait_for(future.done, 10.0)
            return future.result().results[0]

        still = probe.snapshot()[0][-1][1]
        assert all(i[1] == still for i in probe.snapshot()[0][-3:])  # at rest, no noise: the same image
        bad = set_("noise_sigma", -1.0)
        assert not bad.successful and "noise_sigma" in bad.reason
        ro = set_("camera_rate", 200.0)
        assert not ro.successful  # read-only
        assert set_("noise_sigma", 4.0).successful
        n = len(probe.snapshot()[0])
        assert wait_for(lambda: len(probe.snapshot()[0]) >= n + 5, 10.0)
        noisy = [i[1] for i in probe.snapshot()[0][-3:]]
        assert still not in noisy and len(set(noisy)) == 3  # noise now, a new draw every frame
    finally:
        assert sim.stop() == 0, sim.log_text()


def test_a_stalled_sim_delivers_every_frame_due_stamped_on_its_schedule(tmp_path):
    """Hardware-timed camera: a process stopped for 0.2 s (a host stall) then publishes the frames due
    meanwhile, each stamped on the 100 Hz grid; stopped for longer than CATCH_UP_LIMIT, it skips
    the frames due then and says so."""
    import signal

    from par4_sim.sim_node import CATCH_UP_LIMIT
    from par4_sim.testing import Probe

    period = 10_000_000
    probe = Probe(hash_images=False)
    sim = start_sim(tmp_path, camera_rate=100.0, joint_state_rate=500.0)
    try:
        assert wait_images(probe, 20, 30.0, sim), sim.log_text()

        def stall(seconds: float) -> tuple[float, float, float]:
            """-> wall time at SIGSTOP, at SIGCONT, and monotonic time at SIGCONT (the probe's clock)"""
            t0 = time.time()
            sim.send(signal.SIGSTOP)
            time.sleep(seconds)
            sim.send(signal.SIGCONT)
            return t0, time.time(), time.monotonic()

        short = stall(0.2)
        time.sleep(0.5)
        images, _ = probe.snapshot()
        # the probe's executor takes the burst of joint states after a stall more slowly than the images
        assert wait_for(lambda: probe.snapshot()[1][-1][0] >= images[-1][0], 10.0)
        _, joints = probe.snapshot()
        stall(CATCH_UP_LIMIT + 0.4)
        time.sleep(0.5)
        after, _ = probe.snapshot()
    finally:
        assert sim.stop() == 0, sim.log_text()
        probe.close()
    stamps = np.array([i[0] for i in images])
    assert np.all(np.diff(stamps) == period)  # through the short stall: none missing, all on the grid
    js = np.array([j[0] for j in joints])
    assert np.all(np.diff(js[js >= stamps[0]]) == period // 5)
    assert set(stamps) <= set(js)  # each frame has the joint state of its stamp
    # the frames taken during the stall came after it, together
    during = [(s, r) for s, r in images if short[0] + 0.02 < s * 1e-9 < short[1] - 0.02]
    assert len(during) >= 10 and all(r >= short[2] - 0.01 for _, r in during)
    # the long stall: frames due more than CATCH_UP_LIMIT before the process ran again are skipped,
    # the frame clock kept (the frames after it on the same grid)
    gaps = np.diff(np.array([i[0] for i in after]))
    assert gaps.max() > CATCH_UP_LIMIT * 1e9 and np.sum(gaps != period) == 1 and np.all(gaps % period == 0), (
        gaps[gaps != period].tolist(), sim.log_text()[-2000:])
    assert "frames skipped" in sim.log_text()


def test_a_sim_slower_than_its_camera_drops_frames_instead_of_falling_behind(tmp_path):
    """A camera rate the renderer cannot hold (2000 Hz): the frames it cannot deliver in time are
    dropped and said so, instead of coming later and later until CATCH_UP_LIMIT (half a second of
    stale frames, then a jump)."""
    from par4_sim.sim_node import CATCH_UP_LIMIT
    from par4_sim.testing import Probe

    probe = Probe(hash_images=False)
    sim = start_sim(tmp_path, camera_rate=2000.0, joint_state_rate=2000.0, publish_markers=False)
    try:
        assert wait_images(probe, 20, 30.0, sim), sim.log_text()
        time.sleep(2.0)
        images, _ = probe.snapshot()
    finally:
        assert sim.stop() == 0, sim.log_text()
        probe.close()
    stamps = np.array([i[0] for i in images])
    gaps = np.diff(stamps)
    assert len(stamps) > 50 and np.all(gaps > 0)
    # frames of the 0.5 ms grid dropped all along: a drop once the lag grew OVERLOAD_FRAMES frames in
    # a row beyond 2 periods, so a few on-grid frames between drops (more the closer the render is to
    # the period), never the long runs of a sim falling behind
    on_grid = np.diff(np.flatnonzero(np.r_[True, gaps != 500_000, True])) - 1
    assert np.sum(gaps > 500_000) >= len(gaps) // 20 and on_grid.max() <= 40, on_grid.max()
    assert np.all(gaps % 500_000 == 0)  # frames dropped, the frame clock kept
    assert gaps.max() < 0.8 * CATCH_UP_LIMIT * 1e9, gaps.max()  # never half a second of frames late, then a jump
    assert "frames cost more than the camera period" in sim.log_text()
