"""`par4 calibrate collect --ros`: the simulator (a perturbed world, realtime at a low camera rate) driven
through M = 3 configurations over servo/commands gives the observations of the in-process collection
at the readings reached, and no command published exceeds the mover's velocity bound."""

from __future__ import annotations

import os
import signal
import threading

import numpy as np
import pytest

from par4_bringup.calibration_collect import ObservationRecorder, collect_in_process, select_configurations
from par4_bringup.calibration_collect_mover import MoverSettings
from par4_bringup.calibration_collect_ros import CollectError, RosCollectConfig, collect_over_ros
from par4_description import names
from par4_description.params import load_params
from par4_description.world import draw_world, write_world

POINT_TOL_PX = 1e-3  # same image, same tracker: only the FGM's convergence (1e-12 m) differs


class _Listener:
    """Every servo/commands message, seen from another node (reliable, as the simulator subscribes)."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Float64MultiArray

        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.node = rclpy.create_node("calibrate_test_listener", context=self.context)
        self.commands: list[list[float]] = []
        self.node.create_subscription(Float64MultiArray, names.SERVO_COMMANDS,
                                      lambda m: self.commands.append(list(m.data)),
                                      QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while self.rclpy.ok(context=self.context):
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # shut down while spinning
                return

    def close(self) -> None:
        self.rclpy.try_shutdown(context=self.context)
        self.thread.join(timeout=2.0)


pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_ros_collection_equals_in_process_and_is_bounded(tmp_path):
    model = load_params()
    world = draw_world(model, 2)
    path = write_world(tmp_path / "world.yaml", world)
    q = select_configurations(model, 3, candidates=20, seed=1)
    bound = 0.4
    listener = _Listener()
    seen: list[np.ndarray] = []
    progress: list[tuple[int, int]] = []
    try:
        config = RosCollectConfig(mover=MoverSettings(max_velocity=bound, settle_time=0.3), world_file=str(path),
                                  log_dir=str(tmp_path / "logs"), domain_id=int(os.environ["ROS_DOMAIN_ID"]),
                                  camera_rate=10.0)
        obs = collect_over_ros(model, q, config, progress=lambda k, m, _: progress.append((k, m)),
                               on_command=seen.append)
    finally:
        listener.close()
    assert progress == [(1, 3), (2, 3), (3, 3)]
    # the robot stopped at each target (the mover's tolerance) and the readings are what the sim measured
    targets = np.array([model.encoders_from_joints(qm) for qm in q])
    assert np.max(np.abs(obs.q_read - targets)) <= MoverSettings().tolerance
    ref = collect_in_process(world, model, np.array([model.joints_from_encoders(r) for r in obs.q_read]))
    np.testing.assert_allclose(obs.q_read, ref.q_read, atol=1e-12)
    np.testing.assert_allclose(obs.X_true, ref.X_true, atol=1e-6)  # the pose message: float64, quaternion
    assert len(obs.points) == len(ref.points) > 3 * 8 * 10
    for a in ("config", "leg", "edge"):
        np.testing.assert_array_equal(getattr(obs, a), getattr(ref, a))
    err = np.abs(obs.points - ref.points).max()
    print(f"largest point difference ROS vs in-process: {err:.2e} px; {len(listener.commands)} commands")
    assert err <= POINT_TOL_PX
    # bounded: what was published (as another node received it) and what the driver sent
    assert len(listener.commands) > 50 and len(seen) >= len(listener.commands) - 5
    assert np.max(np.abs(np.array(listener.commands))) <= bound
    assert np.max(np.abs(np.array(seen))) <= bound
    assert not np.any(seen[-1])  # it stopped with zero velocity


def test_no_robot_is_a_clear_error():
    """No one publishes the topics: a CollectError naming them."""
    model = load_params()
    q = select_configurations(model, 1, 5)
    with pytest.raises(CollectError, match="nothing on joint_states, camera/image_raw"):
        collect_over_ros(model, q, RosCollectConfig(start_timeout=1.0))


def test_stale_joint_states_stop_the_robot_and_end_the_collection(tmp_path):
    """The robot path (no world: the test starts the simulator as a robot's driver would run): once it
    moves, the simulator is frozen (SIGSTOP): the driver sends zero velocity from then on and gives
    up with a CollectError naming joint_states."""
    from par4_runtime.processes import NodeProcess, find_executable, ros_args

    model = load_params()
    q = select_configurations(model, 2, candidates=10, seed=2)
    sim = NodeProcess("sim", [find_executable("sim_node"), *ros_args(
        {"mode": "realtime", "camera_rate": 10.0, "joint_state_rate": 100.0, "publish_markers": False})],
        os.environ, tmp_path).start()
    moving = 0
    seen: list[np.ndarray] = []
    frozen_at: list[int] = []  # the index in seen of the first command after the freeze

    def on_command(qdot: np.ndarray) -> None:
        nonlocal moving
        seen.append(qdot)
        if np.any(qdot):
            moving += 1
            if moving == 20:
                sim.send(signal.SIGSTOP)
                frozen_at.append(len(seen))

    try:
        # the first configuration is the start pose (held, not moved to): the freeze comes on the way to the second
        with pytest.raises(CollectError, match="no joint_states for 2 s at configuration 2 of 2"):
            collect_over_ros(model, q, RosCollectConfig(give_up_after=2.0, start_timeout=60.0), on_command=on_command)
    finally:
        sim.send(signal.SIGCONT)
        sim.stop()
    after = seen[frozen_at[0]:]
    # the commands in flight when the readings stopped, then zero only (from stale_after on)
    zeros_from = next(k for k, v in enumerate(after) if not np.any(v))
    assert zeros_from <= 0.3 * 100 + 5  # at most stale_after of joint states (100 Hz) before the zeros
    # repeated zeros and nothing else. Not a count per second: the driver paces them by the wall clock
    # (one per 0.05 s), so a starved test process, or a publish that waits on the stopped process
    # (Fast DDS checks a silent shared-memory listener for up to healthy_check_timeout_ms, 1 s by
    # default), sends fewer than the 34 of the 1.7 s between stale and giving up. Seen once: 2.
    assert len(after) - zeros_from >= 2 and not any(np.any(v) for v in after[zeros_from:])


def test_cli_collect_ros_with_world(tmp_path, capsys, monkeypatch):
    """`par4 calibrate collect --ros --world`: progress k of M, an observation file solve can read."""
    import argparse

    import par4_runtime.ros_env
    from par4_bringup.commands import calibrate as cmd
    from par4_description.calibration import Observations

    monkeypatch.setattr(par4_runtime.ros_env, "free_domain_id", lambda: int(os.environ["ROS_DOMAIN_ID"]))
    monkeypatch.chdir(tmp_path)  # the simulator's log folder
    write_world(tmp_path / "world.yaml", draw_world(load_params(), 3))

    def run(*argv: str) -> int:
        parser = argparse.ArgumentParser(prog="par4")
        cmd.add_parser(parser.add_subparsers(dest="command"))
        args = parser.parse_args(["calibrate", "collect", *argv])
        return args.func(args)

    assert run("--ros", "--world", str(tmp_path / "world.yaml"), "--selection", "random", "--configs", "2",
               "--seed", "4", "--settle", "0.2", "--images", str(tmp_path / "img.npz"),
               "-o", str(tmp_path / "obs.npz")) == 0
    out = capsys.readouterr().out
    assert "configuration 1 of 2: " in out and "configuration 2 of 2: " in out, out
    obs = Observations.load(tmp_path / "obs.npz")
    assert obs.num_configs == 2 and len(obs.points) > 0 and obs.meta["source"] == "ROS topics + tracker"
    assert (tmp_path / "calibrate_logs" / "calibrate_sim.log").exists()
    # the still images kept re-track to the same observations
    model = load_params()
    with np.load(tmp_path / "img.npz") as z:
        images, q_read = z["images"], z["q_read"]
    assert images.shape == (2, model.camera.height, model.camera.width) and images.dtype == np.uint8
    np.testing.assert_array_equal(q_read, obs.q_read)
    again = ObservationRecorder(model)
    for image, q in zip(images, q_read, strict=True):
        again.add(image, q)
    np.testing.assert_array_equal(again.observations({}).points, obs.points)
    assert run("-o", str(tmp_path / "x.npz")) == 2  # neither --world nor --ros
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--world FILE is needed (or --ros" in err[0] and not (tmp_path / "x.npz").exists()


def test_sigterm_mid_move_sends_zero_velocity_and_writes_nothing(tmp_path):
    """`par4 calibrate collect --ros` (a process, no --world: the robot on this domain is the
    simulator the test starts) stopped by SIGTERM while the robot moves: exit 2 with one line, the
    last command another node received is zero velocity, no observation file."""
    import subprocess
    import time

    from par4_runtime.processes import NodeProcess, find_executable, ros_args, wait_for

    sim = NodeProcess("sim", [find_executable("sim_node"), *ros_args(
        {"mode": "realtime", "camera_rate": 10.0, "joint_state_rate": 100.0, "publish_markers": False})],
        os.environ, tmp_path).start()
    listener = _Listener()
    out = tmp_path / "obs.npz"
    try:
        cli = subprocess.Popen([find_executable("par4"), "calibrate", "collect", "--ros", "--selection", "random",
                                "--configs", "3", "--seed", "5", "-o", str(out)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert wait_for(lambda: sum(1 for c in listener.commands if any(c)) >= 20, timeout=120.0), \
            "the robot never moved"
        cli.send_signal(signal.SIGTERM)
        _, err = cli.communicate(timeout=30.0)
        time.sleep(0.5)  # the last commands reach the listener
    finally:
        listener.close()
        sim.stop()
    assert cli.returncode == 2, err
    lines = [ln for ln in err.strip().splitlines() if ln.startswith("par4 calibrate")]
    assert lines == ["par4 calibrate: error: interrupted: the robot was sent zero velocity, nothing written"], err
    assert not any(listener.commands[-1]) and not out.exists()


@pytest.mark.parametrize("ending", ["stop seen", "another error"])
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_asks_the_collection_to_stop_and_is_reported_as_an_interruption(sig, ending, monkeypatch, capsys,
                                                                                 tmp_path):
    """A SIGTERM or SIGINT sets the collection's stop flag and raises nothing into it (where rclpy's
    C++ may be calling back into Python); the collection ending on it, or on any error after it, is
    `interrupted`, exit 2, and the handlers are restored."""
    import argparse

    import par4_bringup.calibration_collect_ros as ros_collect
    from par4_bringup.commands import calibrate as cmd

    raised_inside: list[bool] = []

    def collect(*_a, stop=None, **_k):
        try:
            os.kill(os.getpid(), sig)
            for _ in range(1000):  # the handler runs at the next bytecode, and raises nothing here
                pass
        except KeyboardInterrupt:
            raised_inside.append(True)
            raise
        assert stop is not None and stop.is_set()
        if ending == "stop seen":
            raise ros_collect.CollectionInterruptedError("stop asked")
        raise RuntimeError("Unable to convert call argument '0' to Python object")

    monkeypatch.setattr(ros_collect, "collect_over_ros", collect)
    parser = argparse.ArgumentParser(prog="par4")
    cmd.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["calibrate", "collect", "--ros", "--selection", "random", "--configs", "2",
                              "-o", str(tmp_path / "obs.npz")])
    before = signal.getsignal(sig)
    assert args.func(args) == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == \
        "par4 calibrate: error: interrupted: the robot was sent zero velocity, nothing written"
    assert signal.getsignal(sig) is before and not (tmp_path / "obs.npz").exists()
    assert not raised_inside, "the signal handler raised into the collection"
