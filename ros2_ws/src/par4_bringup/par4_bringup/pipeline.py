"""The lockstep loop in one process, without ROS: the nodes' cores in the nodes' order.

For benchmarks that need hundreds of closed-loop runs through images (convergence domain,
robustness to calibration errors). Frame k, as in the lockstep protocol: the simulated robot
reports its encoders q_k and is rendered at its true state; the vision core (prediction from the
joints with the model, then the tracker) extracts the 8 edges; the control core answers with qdot_k;
the robot integrates one camera period (``substeps`` steps, as the sim node does) and frame k + 1
follows. The same classes and parameter defaults as the nodes: :class:`par4_sim.simulation.Simulation`
and :class:`par4_sim.render.Renderer` on the *world*, :class:`par4_vision.prediction.PosePredictor`,
:class:`par4_vision.tracker.Tracker`, :class:`par4_servo.control.Controller` and the servo node's
:class:`par4_servo.outcome.OutcomeMonitor` (SETTLED / STALLED) on the *model*; the run ends as
`par4 demo` ends (:class:`par4_bringup.outcome_watch.OutcomeWatch`).

``world`` is what the robot and camera really are; ``model`` is what the vision and the servo
believe (the same object for a perfectly calibrated system). Only the simulation, the renderer and
the ground truth read ``world``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from par4_description.camera import CameraModel
from par4_description.geometry import wrap_angle
from par4_description.params import Par4Params
from par4_servo.control import Controller, ServoOutput
from par4_servo.goal import Goal, goal_from_edges, goal_from_pose
from par4_servo.node_params import SCHEMA as SERVO_SCHEMA
from par4_servo.node_params import outcome_config, servo_config
from par4_servo.outcome import OutcomeMonitor
from par4_sim.node_params import render_options, sim_config, sim_config_from
from par4_sim.render import Renderer, RenderOptions
from par4_sim.simulation import Lockstep, SimConfig, Simulation
from par4_vision.edges import EdgeStatus
from par4_vision.node_params import tracker_config
from par4_vision.prediction import PosePredictor
from par4_vision.tracker import Tracker

from .outcome_watch import OutcomeWatch

__all__ = ["NACELLE_LEGS", "PipelineConfig", "PipelineRun", "Pipeline", "TaughtEdges", "taught_edges",
           "taught_edge_fits", "teach_goal", "model_goal",
           "run_pipeline"]

TEACH_SEED = 12345  # noise seed of the first goal image (the demo's teach_goal uses the same)
# Goal images averaged with image noise: s*'s noise is not averaged by the loop as s's is, and
# sets the final pose error (sigma 8, pair 2 of the convergence benchmark: 0.8-0.9 mm from the goal
# for 8 s after settling with 16 images, 0.1-0.2 mm with 128; docs/results.md)
TEACH_FRAMES = 128


@dataclass
class PipelineConfig:
    """One run's settings: node parameters over the nodes' defaults. ``sim`` and ``servo`` take the
    names of those nodes' parameters (``par4_sim.node_params``, ``par4_servo.node_params``),
    ``tracker`` the vision's tracker settings without the ``tracker.`` prefix.

    camera_rate [Hz] and noise (image noise sigma [grey levels]) are the sim's ``camera_rate`` and
    ``noise_sigma``; duration: longest run [s of simulated time]; settle: the servo's converged,
    settled or stalled must hold this long to end the run [s]; hold_limit: holding (or fault) longer
    than this ends it as held [s] (the demo's ``settle`` and ``hold_limit``).
    """

    camera_rate: float = 250.0
    noise: float = 0.0
    duration: float = 30.0
    settle: float = 0.5
    hold_limit: float = 2.0
    sim: dict[str, Any] = field(default_factory=dict)
    servo: dict[str, Any] = field(default_factory=dict)
    tracker: dict[str, Any] = field(default_factory=dict)


@dataclass
class PipelineRun:
    """What one run recorded, one row per frame (before that frame's command is integrated).

    t (n,) [s]; X (n, 4) true pose in the world; q (n, 4) true joints; q_meas (n, 4) the encoders as
    the model reads them (reading + the model's joint_offsets);
    qdot (n, 4) commands; error_norm (n,); state (n,) ServoState values; valid (n, 8) edges the
    vision reported valid; used (n, 8) edges the servo used; reasons: the distinct status reasons
    in order; outcome: as `par4 demo`'s ("converged", "settled", "stalled", "held"), "stopped: <why>"
    (the ``stop`` hook), "timeout" or "failed: <why>"; X_final: the true pose after the last
    integration; reason: the servo's reason behind the outcome; sim_status (n,): the simulated
    robot's SimStatus after each frame's integration (joint limit, FGM failure); cond (n,) cond(N);
    q_final: true joints at the end; edges_final: the vision's last EdgeSet; outcome_stats: the
    servo's outcome monitor at the end (the level of the last plateau judged, the floor, the
    root-sum-square of the tracker's roughness in it, its weight ``still``) and the
    median pose correction the law asked for over the last second (|V| / lambda:
    ``step_mm``, ``step_deg``; what the remaining error is worth as a pose).
    """

    t: np.ndarray
    X: np.ndarray
    q: np.ndarray
    q_meas: np.ndarray
    qdot: np.ndarray
    error_norm: np.ndarray
    state: np.ndarray
    valid: np.ndarray
    used: np.ndarray
    reasons: list[str]
    outcome: str
    X_final: np.ndarray
    reason: str = ""
    sim_status: np.ndarray | None = None
    cond: np.ndarray | None = None
    q_final: np.ndarray | None = None
    edges_final: Any = None
    outcome_stats: dict[str, float | None] = field(default_factory=dict)

    def pose_error(self, X_goal: np.ndarray) -> tuple[float, float]:
        """(|C4 - C4*| [m], |theta - theta*| [rad]) of the final true pose."""
        X, g = self.X_final, np.asarray(X_goal, dtype=float)
        return float(np.linalg.norm(X[:3] - g[:3])), float(abs(wrap_angle(X[3] - g[3])))


def _servo_values(overrides: Mapping[str, Any]) -> dict[str, Any]:
    values = {s.name: s.default for s in SERVO_SCHEMA}
    unknown = sorted(set(overrides) - set(values))
    if unknown:
        raise ValueError(f"unknown servo parameters {unknown}")
    values.update(overrides)
    return values


def make_tracker(model: Par4Params, settings: Mapping[str, Any] | None = None) -> Tracker:
    """The vision node's tracker: the model's camera, the node's default settings plus ``settings``."""
    cam = model.camera
    config = tracker_config({f"tracker.{k}": v for k, v in dict(settings or {}).items()})
    return Tracker(cam.K, cam.width, cam.height, config, distortion=cam.D if cam.has_distortion else None)


NACELLE_LEGS = (0, 3)  # legs 1 and 4: x_e is measured from them (seed eqs. 19-22), a goal needs both


class TaughtEdges(NamedTuple):
    """s* seen in an image: n_c, n_p (4, 2, 3), q* (4,) the joints as the model reads the encoders
    there, valid (4, 2), and the edges' fit residual [px] (RMS over the images) and samples kept
    (mean over the images) (4, 2), as LegEdges carries them."""

    n_c: np.ndarray
    n_p: np.ndarray
    q: np.ndarray
    valid: np.ndarray
    residual: np.ndarray
    num_samples: np.ndarray


def taught_edges(world: Par4Params, model: Par4Params, X_goal: np.ndarray, noise: float = 0.0,
                 tracker: Mapping[str, Any] | None = None, frames: int = TEACH_FRAMES
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(n_c, n_p, q*, valid) of :func:`taught_edge_fits`."""
    return taught_edge_fits(world, model, X_goal, noise, tracker, frames)[:4]


def taught_edge_fits(world: Par4Params, model: Par4Params, X_goal: np.ndarray, noise: float = 0.0,
                     tracker: Mapping[str, Any] | None = None, frames: int = TEACH_FRAMES) -> TaughtEdges:
    """Teach by showing in the world: the robot stands at ``X_goal`` in the world and the vision (on
    the model) finds the edges in the world's image. The tracker's sub-pixel bias is then the same in
    s and s*.

    A leg the vision does not find at the goal (seen end-on, out of the image) is left out of s*:
    the servo works with the other legs' edges, but it needs legs 1 and 4 (x_e, seed eqs. 19-22).
    With image noise the normals of ``frames`` images are averaged over the images where the leg is
    found (it is kept when found in at least 3/4 of them: a leg refused on a single noisy image is
    still taught).
    Raises ValueError when leg 1 or 4 is not kept.
    """
    X_goal = np.asarray(X_goal, dtype=float)
    sim = Simulation(world, X_goal, SimConfig())
    q_meas = model.joints_from_encoders(sim.measured_q())  # as the nodes read them
    prediction = PosePredictor(model).predict(q_meas)
    frames = 1 if noise == 0.0 else int(frames)
    need = 1 if noise == 0.0 else int(math.ceil(0.75 * frames))
    n_c = np.zeros((4, 2, 3))
    found = np.zeros((4, 2), dtype=int)
    res2, count = np.zeros((4, 2)), np.zeros((4, 2))
    why: dict[int, str] = {}
    for k in range(frames):
        image = Renderer(world, RenderOptions(noise_sigma=noise, seed=TEACH_SEED + k)).render(sim.q, sim.X).image
        trk = make_tracker(model, tracker)
        for _ in range(3):  # initialise, then track the same image to the tracker's fixed point
            edges = trk.track(image, prediction)
        found += edges.valid
        for i in np.flatnonzero(~edges.valid.all(axis=1)):
            why.setdefault(int(i) + 1, EdgeStatus(int(edges.status[i].max())).text)
        missing = [i + 1 for i in NACELLE_LEGS if found[i].min() + (frames - 1 - k) < need]
        if missing:
            text = "; ".join(f"leg {i}: {why[i]}" for i in missing)
            seen = "" if frames == 1 else f" (in fewer than {need} of {frames} images)"
            raise ValueError(f"teach by showing: leg {' and '.join(map(str, missing))} not found in the goal "
                             f"image{seen} ({text}); x_e needs legs 1 and 4 (seed eqs. 19-22)")
        n_c += np.where(edges.valid[..., None], edges.normal_camera, 0.0)
        res2 += np.where(edges.valid, np.asarray(edges.residual, dtype=float) ** 2, 0.0)
        count += np.where(edges.valid, np.asarray(edges.num_samples, dtype=float), 0.0)
    valid = found >= need
    seen = np.maximum(found, 1)
    n_c = np.where(valid[..., None], n_c, 0.0)
    norm = np.linalg.norm(n_c, axis=-1, keepdims=True)
    n_c = np.where(valid[..., None], n_c / np.where(norm > 0.0, norm, 1.0), 0.0)
    n_p = np.where(valid[..., None], CameraModel(model.camera).pixel_line_from_camera(
        np.where(valid[..., None], n_c, np.array([0.0, 0.0, 1.0]))), 0.0)  # the same lines, exactly
    return TaughtEdges(n_c, n_p, q_meas, valid, np.where(valid, np.sqrt(res2 / seen), 0.0),
                       np.where(valid, count / seen, 0.0))


def teach_goal(world: Par4Params, model: Par4Params, X_goal: np.ndarray, noise: float = 0.0,
               tracker: Mapping[str, Any] | None = None, unit_tolerance: float | None = None,
               frames: int = TEACH_FRAMES) -> Goal:
    """The servo's goal from :func:`taught_edges`."""
    n_c, n_p, q, valid = taught_edges(world, model, X_goal, noise, tracker, frames)
    kw = {} if unit_tolerance is None else {"unit_tolerance": unit_tolerance}
    return goal_from_edges(model, n_c, n_p, valid, q=q, source="taught in the world", **kw)


def model_goal(model: Par4Params, X_goal: np.ndarray) -> Goal:
    """s* computed by the model at ``X_goal`` (the seed's way; exact only for a calibrated model)."""
    return goal_from_pose(model, np.asarray(X_goal, dtype=float), source="model")


class Pipeline:
    """The loop's state: the world's robot and camera, the model's vision and servo (see the module docstring)."""

    def __init__(self, model: Par4Params, X_start: np.ndarray, goal: Goal, world: Par4Params | None = None,
                 config: PipelineConfig | None = None) -> None:
        self.model = model
        self.world = world if world is not None else model
        self.config = config if config is not None else PipelineConfig()
        c = self.config
        node = sim_config_from({**c.sim, "mode": "lockstep", "camera_rate": c.camera_rate, "noise_sigma": c.noise})
        self.sim = Simulation(self.world, np.asarray(X_start, dtype=float), sim_config(node))
        self.renderer = Renderer(self.world, render_options(node), image=node.image)
        self.predictor = PosePredictor(model)
        self.tracker = make_tracker(model, c.tracker)
        self.controller = Controller(model, servo_config(_servo_values(c.servo), model))
        self.controller.set_goal(goal)
        self.outcome = OutcomeMonitor(model, outcome_config(_servo_values(c.servo)), goal_measured=goal.pose is None)
        self.substeps = Lockstep(node.camera_rate, 0, node.joint_state_rate).substeps
        self.period = 1.0 / c.camera_rate
        self.k = 0

    def frame(self) -> tuple[np.ndarray, Any, ServoOutput]:
        """Frame k: encoders, image, edges, command. -> (q_meas, EdgeSet, ServoOutput); nothing integrated yet."""
        t = self.k * self.period
        q_meas = self.model.joints_from_encoders(self.sim.measured_q())  # the encoders as the nodes read them
        image = self.renderer.render(self.sim.q, self.sim.X, t, qdot=self.sim.qdot).image
        try:
            prediction = self.predictor.predict(q_meas)
        except ValueError:  # FGMNotConvergedError too: the vision tracks without a prediction
            self.predictor.last_pose = None
            prediction = None
        edges = self.tracker.track(image, prediction)
        out = self.controller.step(edges.normal_camera, edges.normal_pixel, edges.valid, q_meas, edges.residual,
                                   edges.num_samples)
        out = self.outcome.observe(t, out, self.controller, edges.residual, edges.num_samples)  # as the node
        return q_meas, edges, out

    def advance(self, qdot: np.ndarray) -> Any:
        """Take the frame's command and integrate one camera period (the sim node's substeps).
        -> the last substep's StepInfo (status, reason)."""
        self.sim.command(qdot, self.k * self.period)
        dt = self.period / self.substeps
        info = None
        for _ in range(self.substeps):
            info = self.sim.step(dt)
        self.k += 1
        return info


StopHook = Callable[[float, ServoOutput], str | None]


def run_pipeline(model: Par4Params, X_start: np.ndarray, goal: Goal, world: Par4Params | None = None,
                 config: PipelineConfig | None = None, stop: StopHook | None = None) -> PipelineRun:
    """Run the loop from ``X_start`` (true pose in the world) until the run's outcome is decided as
    `par4 demo` decides it (converged, settled or stalled for ``config.settle`` s, holding longer than
    ``config.hold_limit``), ``stop(t, output)`` returns a reason, or ``config.duration`` has passed."""
    p = Pipeline(model, X_start, goal, world, config)
    c = p.config
    rows: dict[str, list] = {k: [] for k in ("t", "X", "q", "qm", "qdot", "en", "state", "valid", "used", "sim",
                                             "cond")}
    reasons: list[str] = []
    outcome, reason = "timeout", ""
    watch = OutcomeWatch(c.settle, c.hold_limit)
    steps: list[tuple[float, float]] = []  # |V_xyz| / lambda [m], |omega| / lambda [rad] of SERVOING frames
    edges = None
    n = int(math.ceil(c.duration * c.camera_rate)) + 1
    for _ in range(n):
        t = p.k * p.period
        X, q = p.sim.X.copy(), p.sim.q.copy()
        try:
            q_meas, edges, out = p.frame()
        except ValueError as exc:  # the renderer refuses a state it cannot draw
            outcome = f"failed: {exc}"
            break
        rows["t"].append(t)
        rows["X"].append(X)
        rows["q"].append(q)
        rows["qm"].append(q_meas)
        rows["qdot"].append(out.qdot)
        rows["en"].append(out.error_norm)
        rows["state"].append(int(out.state))
        rows["valid"].append(np.asarray(edges.valid, dtype=bool).reshape(8))
        rows["used"].append(np.asarray(out.used, dtype=bool).reshape(8))
        rows["cond"].append(out.cond)
        if out.gain > 0.0:
            steps.append((float(np.linalg.norm(out.twist[:3])) / out.gain, abs(float(out.twist[3])) / out.gain))
        if out.reason and (not reasons or reasons[-1] != out.reason):
            reasons.append(out.reason)
        decided = watch.update(t + 1e-9, int(out.state), out.reason, out.reasons)
        if decided is not None:
            rows["sim"].append(int(p.sim.status))
            outcome, reason = decided
            break
        why = stop(t, out) if stop is not None else None
        if why:
            rows["sim"].append(int(p.sim.status))
            outcome = f"stopped: {why}"
            break
        info = p.advance(out.qdot)
        rows["sim"].append(int(info.status) if info is not None else int(p.sim.status))
    if outcome == "timeout":
        end = watch.at_end()
        if end is not None:
            outcome, reason = end
        elif reasons:
            reason = reasons[-1]

    def arr(key: str, width: int) -> np.ndarray:
        a = np.array(rows[key], dtype=float)
        return a.reshape(-1, width) if width > 1 else a.reshape(-1)

    mon = p.outcome
    last = np.array(steps[-int(c.camera_rate):]) if steps else np.full((1, 2), np.nan)
    rough = None if mon.rough is None else float(np.sqrt((mon.rough * mon.rough).sum()))
    stats = {"level": mon.plateau_level, "floor": mon.floor, "rough": rough, "still": mon.still,
             "step_mm": float(np.median(last[:, 0])) * 1e3, "step_deg": math.degrees(float(np.median(last[:, 1])))}
    return PipelineRun(
        outcome_stats=stats,
        t=arr("t", 1), X=arr("X", 4), q=arr("q", 4), q_meas=arr("qm", 4), qdot=arr("qdot", 4),
        error_norm=arr("en", 1), state=np.array(rows["state"], dtype=int),
        valid=np.array(rows["valid"], dtype=bool).reshape(-1, 8),
        used=np.array(rows["used"], dtype=bool).reshape(-1, 8),
        reasons=reasons, outcome=outcome, X_final=p.sim.X.copy(), reason=reason,
        sim_status=np.array(rows["sim"], dtype=int), cond=arr("cond", 1), q_final=p.sim.q.copy(), edges_final=edges,
    )

