"""The simulator node: ROS glue around :mod:`par4_sim.simulation` and :mod:`par4_sim.render`.

Publishes joint_states, camera/image_raw + camera/camera_info (same stamp), ground_truth/pose and
robot_markers; takes servo/commands_stamped (realtime: a command is refused when its stamp, the
image it answers, is older than ``max_command_age``, and acts at most until then) or servo/status
(lockstep, see docs/architecture.md). Parameters: :mod:`par4_sim.node_params` and the model file keys.
The robot and camera simulated are the world (``world_file``, default the model): the images, the
joint states (encoder readings q - dq, :meth:`par4_description.params.Par4Params.encoders_from_joints`)
and the ground truth are the world's; camera_info (K and plumb_bob D) is the model's camera, the
calibration a camera driver would publish.

What is published and how (messages built once, the image as CDR bytes the renderer draws into):
:class:`par4_sim.sim_outputs.SimOutputs`; the parameters at start and at run time:
:mod:`par4_sim.sim_parameters`. In realtime mode the joint states and frames are published by a
thread of their own at the due times, each stamped with its due time and simulated at it
(hardware-timed encoders and camera), while the main thread spins the node
(:func:`par4_runtime.ros_main.run_node`) for the callbacks (commands, parameters, the marker
timer). The simulation state is shared between the two under a lock.
"""

from __future__ import annotations

import math
import sys
import threading
import time

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from par4_description import names
from par4_interfaces.msg import ServoStatus
from par4_runtime.joint_command import velocities_from_msg
from par4_runtime.node_params import declare_model_parameters
from par4_runtime.ros_main import declare_realtime_priority, run_node
from par4_runtime.stamps import stamp_ns
from par4_sim import node_params
from par4_sim.render import Renderer, RenderOptions
from par4_sim.sim_outputs import SimOutputs
from par4_sim.sim_parameters import apply_config, changed_config, declare_sim_parameters
from par4_sim.simulation import Lockstep, SimConfig, SimStatus, Simulation

CATCH_UP_LIMIT = 0.5
"""[s] Realtime: how far behind its schedule the sim still produces every due frame (a camera's
frame buffer); events due longer ago are skipped. Well above the 10-150 ms host stalls of this
project's virtual machines (benchmarks/host_stalls.py)."""

OVERLOAD_FRAMES = 3
"""Realtime: frames in a row whose lag behind the schedule grew, beyond 2 camera periods, while
their own cost (the sim thread's CPU time over the period) was above half the period, after which
the sim drops the frames due (a camera whose frames cannot all be delivered loses some, it does
not deliver them later and later). Without this rule a render slower than the camera period
became a standing lag of up to CATCH_UP_LIMIT (docs/results.md, "250 and 500 Hz on the final
code"). The cost condition keeps a catch-up after a stall, and a hold of a few tens of ms by
another thread or process (the lag grows then while the frames cost 2-5 ms of 10 at 100 Hz), from
being cut short."""


class SimNode(Node):
    """Par4 simulator (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__("par4_sim")
        self._lock = threading.Lock()  # the simulation and the renderer options (realtime: two threads)
        # Parameters: the model file, then the simulator's own schema.
        self.params = declare_model_parameters(self)
        declare_realtime_priority(self)
        self.cfg = declare_sim_parameters(self)
        beyond = node_params.hardware_problem(self.cfg, self.params)
        if beyond is not None:
            raise ValueError(beyond)
        self._locked = node_params.SAFETY if self.cfg.lock_safety_parameters else ()
        # The world (robot and camera simulated): what this node simulates, renders, reports by its
        # encoders and gives as ground truth comes from it; the model file is the world when no
        # world_file is given. camera_info is the model's camera: the calibration a camera driver
        # publishes, so intrinsics or a lens the model lacks are calibration errors like the others.
        self.model = self.params
        self.params = node_params.load_world(self.cfg, self.model)
        self._peers_since: float | None = None  # lockstep: when the peers were first all present
        self.add_on_set_parameters_callback(self._on_set_parameters)
        X0 = node_params.initial_pose(self.cfg, self.params)
        self.lockstep_mode = self.cfg.mode == "lockstep"
        self.sim = Simulation(self.params, X0, self._sim_config())
        self.renderer = Renderer(self.params, self._render_options(), image=self.cfg.image)
        self.out = SimOutputs(self, self.params, self.model.camera, self.renderer, self.cfg.camera_rate,
                              self.cfg.joint_state_rate, CATCH_UP_LIMIT, self.lockstep_mode, self.sim.q, self.sim.X)
        # Compile (or load from numba's cache) the rasteriser now, not when the first frame is due;
        # reset() then restarts the noise sequence, so frame 0 is the frame 0 of a fresh renderer.
        self.renderer.render(self.sim.q, self.sim.X, 0.0, out=self.out.pixels)
        self.renderer.reset()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._thread_error: BaseException | None = None
        self._failed = self.create_guard_condition(self._raise_thread_error)  # wakes the executor
        # mode is read-only: take only the input of this mode (every message taken costs CPU at 250 Hz)
        if self.lockstep_mode:
            self.create_subscription(ServoStatus, names.SERVO_STATUS, self._on_status, QoSProfile(depth=100))
        else:
            self.create_subscription(JointState, names.SERVO_COMMANDS_STAMPED, self._on_command,
                                     QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self.t0_ns = self.get_clock().now().nanoseconds
        self.started_at = time.monotonic()  # reset when it starts publishing (main)
        self.ticks = 0
        self.frames_skipped = 0
        self._cam_lag_ns = 0  # the last frame's lag behind its due time (realtime)
        self._cam_cpu_ns = 0  # the sim thread's CPU time at the last frame (realtime)
        self._lag_growth = 0  # frames in a row whose lag grew beyond 2 periods at a cost above half of one
        self._last_status = self.sim.status
        self._last_log: dict[str, float] = {}
        if self.lockstep_mode:
            self.lockstep: Lockstep | None = None
            self._wait_since = 0.0
            self.create_timer(0.02, self._lockstep_watchdog)
        else:  # realtime: the publishing thread calls service() at the due times (no rcl timer: a
            # timer whose callback overruns its period skips whole periods)
            self._js_period_ns = round(1e9 / self.cfg.joint_state_rate)
            self._cam_period_ns = round(1e9 / self.cfg.camera_rate)
            self._next_js_ns = self.t0_ns
            self._next_cam_ns = self.t0_ns
        self.create_timer(1.0 / self.cfg.marker_rate, self._publish_markers)
        self.get_logger().info(
            f"par4 sim: world {self.cfg.world_file or 'the model file'}, {self.cfg.mode}, "
            f"camera {self.cfg.camera_rate:g} Hz, joint states "
            f"{self.cfg.joint_state_rate:g} Hz, start pose {np.round(X0[:3], 4).tolist()} m "
            f"theta {math.degrees(X0[3]):.3f} deg, q {np.degrees(self.sim.q).round(3).tolist()} deg"
        )

    # -- configuration ------------------------------------------------------------------------
    def _sim_config(self) -> SimConfig:
        return node_params.sim_config(self.cfg)

    def _render_options(self) -> RenderOptions:
        return node_params.render_options(self.cfg)

    def _on_set_parameters(self, params) -> SetParametersResult:
        new, refused = changed_config(self.cfg, params, self.params, self._locked)
        if new is not None:
            with self._lock:
                self.cfg = new
                apply_config(new, self.renderer, self.sim, self.lockstep_mode)
        return SetParametersResult(successful=refused is None, reason=refused or "")

    # -- logging ------------------------------------------------------------------------------
    def _throttled(self, key: str, level: str, text: str, period: float = 1.0) -> None:
        now = time.monotonic()
        if now - self._last_log.get(key, -math.inf) < period:
            return
        self._last_log[key] = now
        log = self.get_logger()
        # One call site per severity (rclpy refuses a call site whose severity changes).
        if level == "error":
            log.error(text)
        elif level == "warning":
            log.warning(text)
        else:
            log.info(text)

    def _report(self) -> None:
        s = self.sim.status
        if s != self._last_status or s == SimStatus.FGM_FAILED:
            if s == SimStatus.FGM_FAILED:
                self._throttled("fgm", "error", self.sim.reason)
            elif s == SimStatus.JOINT_LIMIT:
                self._throttled("limit", "warning", self.sim.reason)
            elif s == SimStatus.HOLD_NO_COMMAND and self._last_status == SimStatus.MOVING:
                self._throttled("timeout", "warning", "command stream stopped: holding (zero velocity)")
            elif s == SimStatus.HOLD_STALE_COMMAND and self._last_status == SimStatus.MOVING:
                self._throttled("expired", "warning", f"no command stamped within max_command_age "
                                f"({self.cfg.max_command_age * 1e3:g} ms): holding (zero velocity)")
        self._last_status = s

    # -- inputs -------------------------------------------------------------------------------
    def _on_command(self, msg: JointState) -> None:
        if self.lockstep_mode:
            return
        values, why = velocities_from_msg(msg)
        with self._lock:
            now_ns = self.get_clock().now().nanoseconds
            t = max((now_ns - self.t0_ns) * 1e-9, self.sim.t)  # acts from t (advance_to splits)
            stale = self.sim.refused_stale
            # the stamp on the same time axis: the sim's clock is the one its images are stamped on
            stamp = t - (now_ns - stamp_ns(msg.header.stamp)) * 1e-9
            ok, reason = self.sim.command_stamped(values, t, stamp, self.cfg.max_command_age)
            stale = self.sim.refused_stale > stale
        if ok:
            return
        if stale:
            self._throttled("stale", "warning", f"refused servo/commands_stamped ({reason}; "
                            f"{self.sim.refused_stale} in all): holding (zero velocity)")
        else:
            self._throttled("bad", "warning", f"refused servo/commands_stamped ({why or reason}): holding "
                            "(zero velocity)")

    def _on_status(self, msg: ServoStatus) -> None:
        if not self.lockstep_mode or self.lockstep is None:
            return
        if not self.lockstep.accept(stamp_ns(msg.header.stamp)):
            return
        k = self.lockstep.k
        ok, reason = self.sim.command(list(msg.joint_velocities), self.lockstep.sim_time(k))
        if not ok:
            self._throttled("bad", "warning", f"refused servo/status joint velocities ({reason}): holding")
        self._lockstep_advance()

    # -- realtime -----------------------------------------------------------------------------
    def idle_timeout(self) -> float:
        """Seconds until :meth:`service` has work to do (at most 0.05)."""
        if self.lockstep_mode:
            return 0.05
        due = min(self._next_js_ns, self._next_cam_ns) - self.get_clock().now().nanoseconds
        return min(max(due * 1e-9, 0.0), 0.05)

    def service(self) -> bool:
        """Realtime: produce the next joint state (and frame) if due; -> whether one was due.

        The encoders and the camera are hardware-timed: a joint state or a frame due at ``t`` is
        the robot at ``t``, stamped ``t``, whenever the process gets to it. After a stall (the host
        not running the process for a while) the due ones come out in a burst, in order, each one
        simulated at its own time, as a camera's frame buffer delivers them; only beyond
        :data:`CATCH_UP_LIMIT` behind are they skipped (counted in ``frames_skipped``, warned), and
        when frames cost more than the camera period (:data:`OVERLOAD_FRAMES`).
        """
        if self.lockstep_mode:
            return False
        with self._lock:  # one event per call: commands are taken between the events of a burst
            now_ns = self.get_clock().now().nanoseconds
            due = min(self._next_js_ns, self._next_cam_ns)
            if due > now_ns:
                return False
            if now_ns - due > CATCH_UP_LIMIT * 1e9:
                self._skip_to(now_ns, f"over {CATCH_UP_LIMIT:g} s")
            elif self._next_cam_ns <= due and self._falling_behind(now_ns - self._next_cam_ns):
                self._skip_to(now_ns, f"the lag grew {OVERLOAD_FRAMES} frames in a row: frames cost more than the "
                                      f"camera period")
            due = min(self._next_js_ns, self._next_cam_ns)
            self.ticks += 1
            self.sim.advance_to((due - self.t0_ns) * 1e-9)
            self._report()
            self._publish_joint_state(due)  # also with each frame: its joint state has its stamp
            if self._next_js_ns <= due:
                self._next_js_ns += self._js_period_ns
            if self._next_cam_ns <= due:
                self._publish_frame(due)
                self._next_cam_ns += self._cam_period_ns
            return True

    def _falling_behind(self, lag_ns: int) -> bool:
        """Whether the camera frame due ``lag_ns`` ago ends :data:`OVERLOAD_FRAMES` frames in a row
        whose lag grew beyond 2 camera periods at a cost above half a period (then the count starts
        again)."""
        cpu_ns = time.thread_time_ns()
        costly = cpu_ns - self._cam_cpu_ns > self._cam_period_ns // 2
        growing = costly and lag_ns > 2 * self._cam_period_ns and lag_ns > self._cam_lag_ns
        self._cam_lag_ns, self._cam_cpu_ns = lag_ns, cpu_ns
        self._lag_growth = self._lag_growth + 1 if growing else 0
        if self._lag_growth < OVERLOAD_FRAMES:
            return False
        self._lag_growth = 0
        return True

    def _skip_to(self, now_ns: int, why: str) -> None:
        """Give up the events due before ``now_ns`` (``why``: the rule that gave them up) but the
        last of each schedule: the schedules go on from there, on their grids (a camera that drops
        frames keeps its frame clock)."""
        late_ms = (now_ns - min(self._next_js_ns, self._next_cam_ns)) * 1e-6
        skipped = max((now_ns - self._next_cam_ns) // self._cam_period_ns, 0)
        self.frames_skipped += skipped
        self._throttled(
            "skip",
            "warning",
            f"{late_ms:.0f} ms behind the camera schedule ({why}): {skipped} frames "
            f"skipped ({self.frames_skipped} in all)",
        )
        self._next_cam_ns += skipped * self._cam_period_ns
        self._next_js_ns += max((now_ns - self._next_js_ns) // self._js_period_ns, 0) * self._js_period_ns
        self._cam_lag_ns, self._lag_growth = 0, 0

    def start_realtime(self) -> None:
        """Realtime mode: start the thread that calls :meth:`service` at the due times."""
        if self.lockstep_mode or self._thread is not None:
            return
        # The schedule starts now, not at construction: frames due while the node was being set
        # up would otherwise come as a burst of catch-up frames a few ms apart.
        self._next_js_ns = self._next_cam_ns = self.get_clock().now().nanoseconds
        self._thread = threading.Thread(target=self._realtime_loop, name="par4_sim_publish", daemon=True)
        self._thread.start()

    def stop_realtime(self) -> None:
        """Stop the publishing thread and wait for it."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def _realtime_loop(self) -> None:
        try:
            while not self._stop.is_set():
                if self.service():
                    continue  # the next one may be due too (a burst after a stall)
                wait = self.idle_timeout()
                if wait > 0.0 and self._stop.wait(wait):
                    break
        except Exception as exc:  # a publish racing the context's shutdown (SIGINT) is a normal stop
            if self.context.ok():
                self._thread_error = exc
                self._failed.trigger()  # re-raised in the executor's thread, out of main()'s spin

    def _raise_thread_error(self) -> None:
        if self._thread_error is not None:
            raise RuntimeError(f"publishing thread failed: {self._thread_error!r}") from self._thread_error

    # -- lockstep -----------------------------------------------------------------------------
    def _lockstep_watchdog(self) -> None:
        if self.lockstep is None:  # start once the vision and the servo are there
            self.out.clock(self.get_clock().now().nanoseconds)  # until frame 0: the wall clock
            peers = (
                self.out.pub_image.get_subscription_count() >= self.cfg.min_image_subscribers
                and self.out.pub_js.get_subscription_count() > 0
                and self.count_publishers(names.SERVO_STATUS) > 0
                and self.count_subscribers(names.SERVO_STATUS) >= self.cfg.min_status_subscribers
            )
            if peers and self._peers_since is None:
                self._peers_since = time.monotonic()
            if peers and time.monotonic() - self._peers_since >= self.cfg.lockstep_start_delay:
                self.lockstep = Lockstep(
                    self.cfg.camera_rate, self.get_clock().now().nanoseconds, self.cfg.joint_state_rate
                )
                self.t0_ns = self.lockstep.t0_ns
                self.get_logger().info("lockstep: image, joint_states and servo/status peers found: frame 0")
                self._lockstep_publish()
            else:
                self._throttled(
                    "wait",
                    "info",
                    "lockstep: waiting for image and joint_states subscribers and a servo/status publisher",
                    5.0,
                )
            return
        if time.monotonic() - self._wait_since < self.cfg.lockstep_timeout:
            return
        ls = self.lockstep
        ls.timeouts += 1
        if ls.k == 0:  # the loop may not be connected yet: offer frame 0 again
            self._throttled(
                "ls0",
                "warning",
                f"lockstep: no servo/status for frame 0 after "
                f"{self.cfg.lockstep_timeout:g} s: publishing frame 0 again",
                2.0,
            )
            self._lockstep_publish()
            return
        self._throttled(
            "ls",
            "warning",
            f"lockstep: no servo/status for frame {ls.k} after "
            f"{self.cfg.lockstep_timeout:g} s: holding (zero velocity) and going on",
            2.0,
        )
        ls.answered = True
        self.sim.hold(ls.sim_time())
        self._lockstep_advance()

    def _lockstep_advance(self) -> None:
        ls = self.lockstep
        assert ls is not None
        dt = ls.period / ls.substeps
        for m in range(1, ls.substeps + 1):
            self.sim.step(dt)
            if m < ls.substeps:
                self._publish_joint_state(ls.substep_stamp_ns(m))
        self._report()
        ls.next_frame()
        self._lockstep_publish()

    def _lockstep_publish(self) -> None:
        ls = self.lockstep
        assert ls is not None
        stamp = ls.stamp_ns()
        if stamp != self.out.last_js_ns:
            self._publish_joint_state(stamp)
            self._publish_frame(stamp)
        else:  # frame offered again
            self.out.repeat()
        self._wait_since = time.monotonic()

    # -- outputs ------------------------------------------------------------------------------
    def _publish_joint_state(self, stamp_ns: int) -> None:
        self.out.joint_state(stamp_ns, self.sim.measured_q(), self.sim.qdot)

    def _publish_frame(self, stamp_ns: int) -> None:
        self.out.frame(stamp_ns, (stamp_ns - self.t0_ns) * 1e-9, self.sim.q, self.sim.X, self.sim.qdot)

    def _publish_markers(self) -> None:
        if not self.cfg.publish_markers:
            return
        with self._lock:
            q, X = self.sim.q.copy(), self.sim.X.copy()
        self.out.markers(q, X)


def _start(node: SimNode) -> None:
    node.started_at = time.monotonic()
    node.start_realtime()  # realtime: joint states and frames from their own thread (at the node's priority)


def _finish(node: SimNode) -> None:
    node.stop_realtime()
    # The context may already be shut down (SIGINT): plain print, not the ROS logger.
    print(
        f"[par4_sim] published {node.out.frames} frames and {node.out.joint_states} joint states in "
        f"{time.monotonic() - node.started_at:.1f} s" + (f" ({node.ticks} publishing events)" if node.ticks else "")
        + f", {node.frames_skipped} frames skipped",
        flush=True,
    )
    if node.sim.refused:
        print(f"[par4_sim] refused {node.sim.refused} commands (NaN, wrong size or beyond velocity_limit): "
              "zero velocity each time", flush=True)
    if node.sim.refused_stale:
        print(f"[par4_sim] refused {node.sim.refused_stale} commands stamped more than max_command_age "
              f"({node.cfg.max_command_age * 1e3:g} ms) from the sim's clock: zero velocity each time", flush=True)


def main(args: list[str] | None = None) -> int:
    # ValueError: a bad parameter (ParamError), an unreachable initial pose (FGMNotConvergedError)...
    return run_node(SimNode, args, "sim_node", refused=(ValueError,), start=_start, on_exit=_finish)


if __name__ == "__main__":
    sys.exit(main())
