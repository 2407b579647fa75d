"""CPU time per frame of each node's per-frame path, for this tree and optionally another (an A/B).

Per frame of a moving approach (the general scenario's start pose towards its goal, a new pose every
frame, so nothing is reused), each piece of the path a node runs for one frame is timed with the
thread's CPU clock (``time.thread_time_ns``: time the process was preempted is not in it):

- sim: ``simulate`` (the command taken, the robot advanced to the two joint-state times of a frame
  at 500 Hz, each ending in the forward geometric model), ``render`` (into the Image CDR buffer),
  ``joint states`` (the two joint states of a frame at 500 Hz), ``frame msgs`` (the image bytes,
  camera_info, ground-truth pose and /tf), as the tree publishes them (CDR templates where it has
  ``par4_sim.frame_messages``, else messages serialised);
- vision: ``decode`` (Image CDR -> array), ``predict`` (joints -> prediction), ``track``,
  ``encode`` (LegEdges CDR);
- servo: ``decode`` (LegEdges CDR -> arrays: in place where the tree has ``received_edges_from_cdr``,
  else through rclpy's message and ``edges_to_arrays``), ``step`` (``Controller.step``, plus the
  outcome monitor where there is one), ``encode`` (ServoStatus and the command: CDR bytes where the
  tree writes them, else built and serialised);
- recorder: ``annotate`` (``par4_bag.annotations.EdgeAnnotator`` on the frame's camera_info and
  LegEdges: the edge annotations the recorder derives and writes; 0 where the tree has none). The
  bag's writes and compression are ``benchmarks/recorder.py``'s.

Serialising with ``rclpy.serialization.serialize_message`` stands for the conversion ``publish``
does (Python message -> C -> CDR); the DDS write itself is not in these numbers.

With ``--tree PATH`` (another checkout, e.g. ``git worktree add /tmp/old <commit>``) the same frames
are timed with that tree's packages (on ``PYTHONPATH`` ahead of this venv's) in a second process,
the two processes taking turns round by round, so that the machine's load hits both alike.
``--profile`` prints a cProfile of the whole per-frame path of each tree.

    .venv/bin/python benchmarks/frame_cost.py [--frames 300] [--rounds 5] [--tree /tmp/old] [--profile]

Prints a Markdown table and writes benchmarks/results/frame_cost.json with the CPU model, clock and load.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
REPO = ROOT.parent
PKGS = ("par4_description", "par4_runtime", "par4_sim", "par4_vision", "par4_servo", "par4_bag", "par4_bringup")
STAGES = {
    "sim": ("simulate", "render", "joint states", "frame msgs"),
    "vision": ("decode", "predict", "track", "encode"),
    "servo": ("decode", "step", "encode"),
    "recorder": ("annotate",),
}


# --- the worker: one tree's code -------------------------------------------------------------
class Frames:
    """The per-frame paths with this process's packages (old or new API, whichever is importable)."""

    def __init__(self, frames: int) -> None:
        from rclpy.serialization import deserialize_message, serialize_message
        from sensor_msgs.msg import CameraInfo, JointState

        from par4_description.geometry import igm
        from par4_description.params import load_params
        from par4_interfaces.msg import LegEdges
        from par4_servo import messages as smsg
        from par4_servo.control import Controller
        from par4_servo.goal import goal_from_pose
        from par4_servo.node_params import SCHEMA, servo_config
        from par4_sim.render import Renderer
        from par4_vision import messages as vmsg
        from par4_vision.node_params import all_specs, tracker_config
        from par4_vision.prediction import PosePredictor
        from par4_vision.tracker import Tracker

        try:
            from par4_runtime.image_cdr import STAMP_OFFSET, encode_image_prefix
        except ImportError:
            from par4_description.image_cdr import STAMP_OFFSET, encode_image_prefix
        self.ser, self.deser = serialize_message, deserialize_message
        self.LegEdges, self.smsg, self.vmsg = LegEdges, smsg, vmsg
        self.STAMP_OFFSET = STAMP_OFFSET
        p = load_params()
        self.params = p
        start = np.array([0.0, 0.0, -0.9, 0.0])
        goal = np.array([0.1, -0.1, -0.85, math.radians(20.0)])
        s = np.linspace(0.0, 0.9, frames)
        s = s * s * (3.0 - 2.0 * s)  # eases in and out, as an approach does
        self.X = start + s[:, None] * (goal - start)
        self.q = np.array([igm(p.robot, x) for x in self.X])
        self.qdot = np.gradient(self.q, 1.0 / 250.0, axis=0)
        cam = p.camera
        self.renderer = Renderer(p)
        from par4_sim.simulation import Simulation

        self.sim = Simulation(p, start)
        prefix = encode_image_prefix("camera_optical", cam.height, cam.width, "mono8", cam.width)
        self.cdr = bytearray(prefix + bytes(cam.width * cam.height))
        self.pixels = np.frombuffer(self.cdr, dtype=np.uint8, offset=len(prefix)).reshape(cam.height, cam.width)
        vvals = {spec.name: spec.default for spec in all_specs()}
        self.tracker = Tracker(cam.K, cam.width, cam.height, tracker_config(vvals))
        self.predictor = PosePredictor(p)
        svals = {}
        for spec in SCHEMA:
            svals[spec.name] = spec.default
        svals.update(feature_space="camera", interaction="mean")
        if hasattr(SCHEMA[0], "validate"):
            svals = {spec.name: spec.validate(svals[spec.name]) if svals[spec.name] is not None else None
                     for spec in SCHEMA}
        cfg = servo_config(svals, p)
        self.feature_space = cfg.feature_space
        self.controller = Controller(p, cfg)
        self.controller.set_goal(goal_from_pose(p, goal))
        self.outcome = None
        try:
            from par4_servo.node_params import outcome_config
            from par4_servo.outcome import OutcomeMonitor

            self.outcome = OutcomeMonitor(p, outcome_config(svals))
            self.outcome.reset(goal_measured=False)
        except ImportError:
            pass
        self.js = JointState(name=["q1", "q2", "q3", "q4"])
        self.info = CameraInfo(width=cam.width, height=cam.height, distortion_model="plumb_bob", d=[0.0] * 5,
                               k=[float(v) for v in np.asarray(cam.K).ravel()], r=[1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
                               p=[cam.fx, 0.0, cam.cx, 0.0, 0.0, cam.fy, cam.cy, 0.0, 0.0, 0.0, 1.0, 0.0])
        from geometry_msgs.msg import PoseStamped

        self.pose = PoseStamped()
        self.tf = None
        try:
            from par4_description.tf import robot_transforms
            from par4_runtime.cdr import tf_message_cdr

            self.tf = (robot_transforms, tf_message_cdr)
        except ImportError:
            pass
        self.status_ok = {}
        try:  # the node's per-frame messages as CDR templates
            from par4_sim.frame_messages import FrameMessages

            self.msgs = FrameMessages(self.info, p.robot, self.q[0], self.X[0])
        except ImportError:
            self.msgs = None
        self.annotator = None
        try:
            from par4_bag.annotations import EdgeAnnotator

            self.annotator = EdgeAnnotator(cam.width, cam.height)
            self.info_cdr = self.ser(self.info)
        except ImportError:
            pass
        self.rewire = False
        try:
            self.deser(vmsg.edges_to_cdr(self.tracker.track(self.pixels), self._header()), LegEdges)
        except Exception:
            self.rewire = True

    @staticmethod
    def _header():
        from std_msgs.msg import Header

        return Header(frame_id="camera_optical")

    def run(self, ks: list[int]) -> dict[str, list[int]]:
        """Each piece of frames ``ks`` -> {"node/stage": [ns per frame]}."""
        now = time.thread_time_ns
        out: dict[str, list[int]] = {f"{n}/{s}": [] for n, st in STAGES.items() for s in st}
        vm, sm = self.vmsg, self.smsg
        for k in ks:
            q, X, qdot = self.q[k], self.X[k], self.qdot[k]
            stamp_ns = 1_000_000_000 + k * 4_000_000
            sec, nsec = divmod(stamp_ns, 1_000_000_000)
            # --- sim ---
            ts0 = now()
            self.sim.command(self.qdot[k].tolist(), k / 250.0 - 0.002)
            self.sim.advance_to(k / 250.0 - 0.002)
            self.sim.measured_q()
            self.sim.advance_to(k / 250.0)
            self.sim.measured_q()
            t0 = now()
            try:
                self.renderer.render(q, X, k / 250.0, out=self.pixels, qdot=qdot)
            except TypeError:
                self.renderer.render(q, X, k / 250.0, out=self.pixels)
            t1 = now()
            m = self.msgs
            for _ in range(2):
                if m is not None:
                    m.joint_state(stamp_ns, q, qdot)
                    continue
                self.js.header.stamp.sec, self.js.header.stamp.nanosec = sec, nsec
                self.js.position = q.tolist()
                self.js.velocity = np.asarray(qdot, dtype=float).tolist()
                self.ser(self.js)
            t2 = now()
            import struct

            struct.pack_into("<iI", self.cdr, self.STAMP_OFFSET, sec, nsec)
            data = bytes(self.cdr)
            if m is not None:
                m.camera_info(stamp_ns)
                m.pose(stamp_ns, X)
                m.tf(stamp_ns, q, X)
            else:
                self.info.header.stamp.sec, self.info.header.stamp.nanosec = sec, nsec
                self.ser(self.info)
                self.pose.header.stamp.sec, self.pose.header.stamp.nanosec = sec, nsec
                x, y, z, th = X.tolist()
                self.pose.pose.position.x, self.pose.pose.position.y, self.pose.pose.position.z = x, y, z
                self.pose.pose.orientation.z, self.pose.pose.orientation.w = math.sin(0.5 * th), math.cos(0.5 * th)
                self.ser(self.pose)
                if self.tf is not None:
                    self.tf[1](stamp_ns, self.tf[0](self.params.robot, q, X))
            t3 = now()
            # --- vision ---
            msg = vm.image_msg_from_cdr(data)
            img, _ = vm.image_from_msg(msg)
            t4 = now()
            try:
                pred = self.predictor.predict(q)
            except ValueError:
                pred = None
            t5 = now()
            edges = self.tracker.track(img, pred)
            t6 = now()
            wire = vm.edges_to_cdr(edges, msg.header)
            t7 = now()
            if self.rewire:  # a tree whose LegEdges lacks fields of this build's: the same message re-encoded
                wire = self.ser(vm.edges_to_msg(edges, msg.header))
            if self.annotator is not None and not self.annotator.desired.size:  # s*, drawn on every frame
                self.annotator("/servo/desired_edges", wire)
            # --- servo ---
            t7b = now()
            if hasattr(sm, "received_edges_from_cdr"):  # the node's raw subscription
                r = sm.received_edges_from_cdr(wire)
                arrays, header, quality = r.arrays, r.header, (r.residual, r.num_samples)
            else:  # rclpy's LegEdges message
                em = self.deser(wire, self.LegEdges)
                arrays, _, _ = sm.edges_to_arrays(em)
                header = em.header
                quality = sm.edges_quality(em) if hasattr(sm, "edges_quality") else None
            t8 = now()
            res = self.controller.step(*arrays, q)
            if self.outcome is not None:
                if int(res.state) == 1 and quality is not None:
                    res = self.outcome.observe(stamp_ns * 1e-9, res, self.controller, *quality)
                else:
                    res = self.outcome.update(0.0, res)
            t9 = now()
            if hasattr(sm, "status_cdr"):  # published as CDR bytes
                sm.command_cdr(res.qdot)
                sm.status_cdr(res, header.stamp, self.feature_space, 1e-4)
            else:
                self.ser(sm.command_msg(res.qdot))
                self.ser(sm.status_msg(res, header.stamp, self.feature_space, 1e-4))
            t10 = now()
            if self.annotator is not None:
                self.annotator("/camera/camera_info", self.info_cdr)
                self.annotator("/leg_edges", wire)
            t11 = now()
            self.status_ok[res.state.name] = self.status_ok.get(res.state.name, 0) + 1
            ts = (ts0, t0, t1, t2, t3, t4, t5, t6, t7, t8 - (t7b - t7), t9 - (t7b - t7), t10 - (t7b - t7),
                  t11 - (t7b - t7))
            keys = list(out)
            for i, key in enumerate(keys):
                out[key].append(ts[i + 1] - ts[i])
        return out


def worker(frames: int, profile: bool) -> None:
    f = Frames(frames)
    f.run(list(range(min(5, frames))))  # kernels loaded, tracker initialised
    files = {m: sys.modules[m].__file__ for m in ("par4_vision.tracker", "par4_servo.control", "par4_sim.render")}
    print(json.dumps({"ready": files}), flush=True)
    for line in sys.stdin:
        cmd = json.loads(line)
        if cmd.get("quit"):
            break
        f.tracker.reset()
        from par4_sim.simulation import Simulation

        f.sim = Simulation(f.params, f.X[0])
        f.controller.converged = False
        ks = list(range(frames))
        if cmd.get("profile"):
            import cProfile
            import io
            import pstats

            pr = cProfile.Profile()
            pr.enable()
            f.run(ks)
            pr.disable()
            s = io.StringIO()
            pstats.Stats(pr, stream=s).sort_stats("tottime").print_stats(35)
            print(json.dumps({"profile": s.getvalue()}), flush=True)
            continue
        print(json.dumps({"times": f.run(ks), "states": f.status_ok}), flush=True)


# --- the parent -------------------------------------------------------------------------------
def _env(tree: Path | None) -> dict[str, str]:
    env = dict(os.environ)
    env["OMP_NUM_THREADS"] = env["OPENBLAS_NUM_THREADS"] = "1"
    if tree is not None:
        paths = [str(tree / "ros2_ws" / "src" / p) for p in PKGS if (tree / "ros2_ws" / "src" / p).is_dir()]
        env["PYTHONPATH"] = os.pathsep.join(paths + [env.get("PYTHONPATH", "")])
    return env


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--tree", type=Path, action="append", default=[], help="another checkout to time alike")
    ap.add_argument("--profile", action="store_true", help="print a cProfile of each tree's path")
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "frame_cost.json")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.worker:
        worker(a.frames, a.profile)
        return 0
    from par4_bringup.doctor import machine_info, source_commit

    trees: dict[str, Path | None] = {"this tree": None}
    for t in a.tree:
        sha = source_commit(t)
        trees[f"{t} ({sha})"] = t.resolve()
    procs = {}
    for name, tree in trees.items():
        procs[name] = subprocess.Popen([sys.executable, __file__, "--worker", "--frames", str(a.frames)],
                                       stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=_env(tree),
                                       cwd=str(tree or REPO))
    for name, p in procs.items():
        ready = json.loads(p.stdout.readline())
        print(f"{name}: {ready['ready']}", file=sys.stderr)
    info = machine_info()
    times: dict[str, dict[str, list[int]]] = {name: {} for name in trees}
    states: dict[str, dict] = {}
    loads = []
    for _ in range(a.rounds):
        loads.append(os.getloadavg()[0])
        for name, p in procs.items():  # one after the other: each round, each tree alike
            p.stdin.write(json.dumps({}) + "\n")
            p.stdin.flush()
            r = json.loads(p.stdout.readline())
            states[name] = r["states"]
            for key, v in r["times"].items():
                times[name].setdefault(key, []).extend(v)
    if a.profile:
        for name, p in procs.items():
            p.stdin.write(json.dumps({"profile": True}) + "\n")
            p.stdin.flush()
            print(f"\n### cProfile, {name}\n```\n{json.loads(p.stdout.readline())['profile']}```")
    for p in procs.values():
        p.stdin.write(json.dumps({"quit": True}) + "\n")
        p.stdin.flush()
        p.wait()
    rows = {}
    for name in trees:
        rows[name] = {}
        for key, v in times[name].items():
            ms = np.asarray(v) * 1e-6
            rows[name][key] = {"mean_ms": float(ms.mean()), "median_ms": float(np.median(ms)),
                               "p90_ms": float(np.percentile(ms, 90))}
    names = list(trees)
    print(f"\nCPU {info['cpu_model']} at {info['cpu_mhz']} MHz, {info['cores']} cores, load "
          f"{min(loads):.2f}-{max(loads):.2f} during the runs; {a.frames} frames x {a.rounds} rounds, thread CPU time "
          f"per frame [ms], mean (median)\n")
    print("| node | piece | " + " | ".join(names) + " |")
    print("|---|---|" + "---|" * len(names))
    for node, stages in STAGES.items():
        for s in stages:
            key = f"{node}/{s}"
            cells = [f"{rows[n][key]['mean_ms']:.3f} ({rows[n][key]['median_ms']:.3f})" for n in names]
            print(f"| {node} | {s} | " + " | ".join(cells) + " |")
        tot = [sum(rows[n][f"{node}/{s}"]["mean_ms"] for s in stages) for n in names]
        print(f"| **{node}** | **all** | " + " | ".join(f"**{t:.3f}**" for t in tot) + " |")
    print("\nservo states over the frames: " + "; ".join(f"{n}: {states[n]}" for n in names))
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps({"machine": info, "load_during": loads, "frames": a.frames, "rounds": a.rounds,
                                 "trees": {n: str(t) if t else str(REPO) for n, t in trees.items()},
                                 "stages": rows, "servo_states": states}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
