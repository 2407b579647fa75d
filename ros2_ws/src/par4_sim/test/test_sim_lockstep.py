"""sim_node as a process, lockstep mode, driven by a tiny fake servo: the same trajectory twice, and a
status that never comes makes the simulator warn, hold and go on."""

import threading

import numpy as np
import pytest

from par4_description import igm, load_params
from par4_runtime.processes import wait_for
from par4_sim.testing import Probe, start_sim

pytestmark = pytest.mark.ros
PARAMS = load_params()
GOAL_Q = igm(PARAMS.robot, np.array([0.03, -0.02, -0.86, 0.0]))
FRAMES = 60


class FakeServo:
    """Answers frame k (image stamp t_k) with qdot = 3 (q* - q(t_k)) from the joint state stamped t_k,
    for the first ``frames`` frames, as servo/status (and servo/commands, like the real servo)."""

    def __init__(self, probe, frames: int) -> None:
        self.probe, self.frames = probe, frames
        self.q: dict[int, np.ndarray] = {}
        self.pending: list[int] = []
        self.answered: list[int] = []
        self.lock = threading.Lock()
        probe.on_image = self._image
        probe.on_joint = self._joint

    def _image(self, t, msg) -> None:
        with self.lock:
            self.pending.append(t)
        self._answer()

    def _joint(self, t, msg) -> None:
        with self.lock:
            self.q[t] = np.array(msg.position)
        self._answer()

    def _answer(self) -> None:
        with self.lock:
            ready = [t for t in self.pending if t in self.q]
            for t in ready:
                self.pending.remove(t)
                if len(self.answered) >= self.frames or t in self.answered:
                    continue
                self.answered.append(t)
                self.probe.send_status(t, 3.0 * (GOAL_Q - self.q[t]))


def run(tmp_path, probe, name, frames=FRAMES, images=None, **extra):
    """Start the simulator in lockstep with the fake servo answering ``frames`` frames; stop it once
    ``images`` images (default frames + 1) came. -> (frames [(t - t0, crc)], joints [(t - t0, q, v)], log)."""
    images = frames + 1 if images is None else images
    servo = FakeServo(probe, frames)
    params = dict(mode="lockstep", camera_rate=200.0, joint_state_rate=400.0, noise_sigma=2.0, encoder_noise=1e-4,
                  seed=3, lockstep_timeout=0.5)  # fmt: skip
    sim = start_sim(tmp_path, name, **{**params, **extra})
    try:
        n_frames = lambda: len({i[0] for i in probe.snapshot()[0]})  # noqa: E731
        assert wait_for(lambda: n_frames() >= images or not sim.alive(), 60.0), sim.log_text()
        assert sim.alive(), sim.log_text()
        last = _first_of_each_stamp(probe.snapshot()[0])[images - 1][0]  # its joint state may come after it
        assert wait_for(lambda: any(t == last for t, *_ in probe.snapshot()[1]), 10.0)
        imgs, joints = probe.snapshot()
        assert len(servo.answered) == frames
    finally:
        sim.stop()
    imgs, joints = _first_of_each_stamp(imgs), _first_of_each_stamp(joints)  # frame 0 may be offered twice
    t0 = imgs[0][0]
    seen = [(t - t0, crc) for t, crc, *_ in imgs[:images]]
    js = [(t - t0, q.tolist(), v.tolist()) for t, q, v in joints if t - t0 <= seen[-1][0]]
    return seen, js, sim.log_text()


def _first_of_each_stamp(items):
    seen, out = set(), []
    for item in items:
        if item[0] not in seen:
            seen.add(item[0])
            out.append(item)
    return out


def test_lockstep_gives_the_same_trajectory_twice(tmp_path, probe):
    frames_a, js_a, _ = run(tmp_path, probe, "sim_a")
    probe_b = Probe("sim_probe_b")
    try:
        frames_b, js_b, _ = run(tmp_path, probe_b, "sim_b")
    finally:
        probe_b.close()
    # Frame k at t0 + k / 200 Hz, two joint states per frame (400 Hz).
    assert [t for t, _ in frames_a] == [round(k * 1e9 / 200.0) for k in range(FRAMES + 1)]
    assert len(js_a) == 2 * FRAMES + 1
    # Identical: stamps, noisy images (same seed), joint positions with encoder noise, velocities.
    assert frames_a == frames_b
    assert js_a == js_b
    # ... and a real trajectory: the fake servo moved the joints towards its goal.
    q0, q1 = np.array(js_a[0][1]), np.array(js_a[-1][1])
    assert np.linalg.norm(q1 - GOAL_Q) < 0.8 * np.linalg.norm(q0 - GOAL_Q)


def test_missing_status_warns_holds_and_goes_on(tmp_path, probe):
    """Frames 0-4 answered; frames 5 and 6 time out (0.5 s): warning, zero velocity, next frame."""
    frames, js, log = run(tmp_path, probe, "sim_t", frames=5, images=8, acceleration_limit=1e6)
    assert "no servo/status for frame 5" in log and "holding" in log, log
    assert [t for t, _ in frames] == [round(k * 1e9 / 200.0) for k in range(8)]  # time went on
    t5 = frames[5][0]
    moving = [v for t, _, v in js if 0 < t <= t5]
    held = [v for t, _, v in js if t > t5]
    assert any(np.any(np.array(v) != 0.0) for v in moving)
    assert held and all(np.all(np.array(v) == 0.0) for v in held)
