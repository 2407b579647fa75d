"""Configurations for calibration and their in-process collection (no ROS).

Configurations (:func:`select_configurations`): candidate poses drawn uniformly in the workspace box
(leg axes at least 10 R from the camera centre, joints within the limits, every observed leg in the
image), turned into joint angles by the model's IGM; from them, M are chosen greedily for
identifiability (D-optimal): each step adds the candidate that most increases log det of the
information matrix J^T J of the gauge-free, observable parameters (scaled to 1 mm, 1 mrad),
J from ideal edge points of the model at the candidate (:func:`par4_description.calibration.ideal_observations`).
The start pose is always the first. The choice uses the model only: it is made before any data.

Collection (:func:`collect_in_process`): the robot is driven to each configuration's encoder
readings as the model reads them (q_read = q - dq_model); the world robot then stands at
FGM_world(q_read + dq_world); its image is rendered in the world (par4_sim.render) and tracked by
the vision's tracker on the model (par4_vision.tracker, the node's settings, the prediction from the
joints), three times on the still image as the demo's teaching does; the kept edge sites of the
valid edges are recorded in raw image pixels, except, with a part clearance (:data:`PART_CLEARANCE`,
for a second pass), the sites within that distance of another part's outline as the model predicts
it (an arm, a crossbar, the twin leg, another forearm, the nacelle: :mod:`par4_vision.occluders`).
The tracker's check of the edges against the joints
(``max_arm_error``, ``max_closure_error``) is opened to 1 m (:data:`COLLECT_TRACKER`): it judges the
edges by the model, which is what is being calibrated (at the default magnitudes it refused a
quarter of the legs of world 1).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from par4_description.calibration import SCALE, Observations, Problem, ideal_observations
from par4_description.distortion import distort
from par4_description.geometry import UnreachablePoseError, igm, random_poses
from par4_description.lines import model_edges
from par4_description.params import Par4Params

__all__ = ["COLLECT_TRACKER", "PART_CLEARANCE", "ObservationRecorder", "candidate_configurations",
           "select_configurations", "collect_in_process"]

COLLECT_TRACKER = {"max_arm_error": 1.0, "max_closure_error": 1.0}  # tracker settings over the node's defaults
PART_CLEARANCE = 4.0
"""[px] For a collection tracked with a calibrated model's prediction (a second pass): edge sites
nearer another part's predicted outline than this are left out of the observations. There a part
behind or beside the leg (its arm, most often) moves the located edge by 0.1-0.6 px, a bias the
solve puts into the lengths and the camera's depth. On 10 drawn worlds, noise-free, with every kept
site in the first pass and this clearance in the second, the lengths' and points' error was 0.15 /
0.35 mm against 0.48 / 0.70 mm without it (median / worst; 2 px: 0.35 / 0.37 mm and 8 px: 0.18 /
0.21 mm on 3 worlds). Not for a first pass: the uncalibrated model's prediction is pixels off, and
leaving sites out by it made the camera position and the encoder offsets worse (3 worlds: 1.33
against 0.70 mm, 0.038 against 0.018 deg; docs/results.md, "Sites near other parts left out")."""


def candidate_configurations(model: Par4Params, n: int, seed: int = 0, min_edge_px: float = 60.0) -> np.ndarray:
    """n candidate joint configurations (n, 4) [rad] (the model's joint angles), see the module docstring."""
    rng = np.random.default_rng(seed)
    lo, hi = model.joint_limits
    out = []
    tries = 0
    while len(out) < n:
        tries += 1
        if tries > 50 * n:
            raise ValueError(f"only {len(out)} usable candidate configurations in {tries} draws")
        X = random_poses(model, 1, rng, min_axis_distance=10.0 * model.robot.leg_radius)[0]
        try:
            q = igm(model.robot, X)
            e = model_edges(model, q, X)
        except (UnreachablePoseError, ValueError):
            continue
        if np.any(q < lo) or np.any(q > hi) or not e.visible.all():
            continue
        if np.min(np.linalg.norm(e.end_pixels[:, 1] - e.end_pixels[:, 0], axis=1)) < min_edge_px:
            continue
        out.append(q)
    return np.array(out)


def select_configurations(model: Par4Params, m: int = 30, candidates: int = 300, seed: int = 0,
                          estimate_k1: bool = False) -> np.ndarray:
    """M joint configurations (M, 4) [rad] chosen for identifiability (module docstring)."""
    q0 = igm(model.robot, model.start_pose)
    cand = np.concatenate((q0[None], candidate_configurations(model, candidates, seed)))
    obs = ideal_observations(model, model, cand, points_per_edge=4)
    prob = Problem(obs, model, estimate_k1=estimate_k1)
    ident = prob.identify(prob.v0)
    J = (prob.jacobian(prob.v0, ident.free) * SCALE[ident.free]) @ ident.basis
    r = J.shape[1]
    info = np.zeros((len(cand), r, r))
    np.add.at(info, obs.config, J[:, :, None] * J[:, None, :])
    chosen = [0]
    F = info[0].copy()
    reg = 1e-6 * np.trace(info.sum(axis=0)) / r * np.eye(r)
    while len(chosen) < min(m, len(cand)):
        best, best_k = -np.inf, -1
        for k in range(len(cand)):
            if k in chosen:
                continue
            sign, logdet = np.linalg.slogdet(F + info[k] + reg)
            if sign > 0 and logdet > best:
                best, best_k = logdet, k
        chosen.append(best_k)
        F += info[best_k]
    return cand[chosen]


def checked_part_clearance(px: float) -> float:
    """``px`` as a part clearance [px]; ValueError unless it is a finite number >= 0."""
    if not (isinstance(px, int | float) and math.isfinite(px) and px >= 0.0):
        raise ValueError(f"the part clearance must be a finite number of px >= 0, got {px!r}")
    return float(px)


class ObservationRecorder:
    """Tracks still images of the configurations and gathers the :class:`Observations` (one rule
    for the in-process and the ROS collection): the vision's tracker on the model, the prediction
    from the encoder readings, three passes on the still image, the kept sites of the valid edges
    in raw image pixels (module docstring)."""

    def __init__(self, model: Par4Params, tracker: Mapping[str, Any] | None = None, keep_images: bool = False,
                 part_clearance: float = 0.0) -> None:
        from par4_vision.node_params import tracker_config
        from par4_vision.prediction import PosePredictor

        self.model = model
        cam = model.camera
        self._D = cam.D if cam.has_distortion else None
        settings = {**COLLECT_TRACKER, **dict(tracker or {})}
        self._config = tracker_config({f"tracker.{k}": v for k, v in settings.items()})
        self._predictor = PosePredictor(model)
        self.part_clearance = checked_part_clearance(part_clearance)
        self._qs: list[np.ndarray] = []
        self._Xs: list[np.ndarray | None] = []
        self._pts: list[np.ndarray] = []
        self._cfg: list[int] = []
        self._legs: list[int] = []
        self._edges: list[int] = []
        self._images: list[np.ndarray] | None = [] if keep_images else None

    def add(self, image: np.ndarray, q_read: np.ndarray, X_true: np.ndarray | None = None) -> int:
        """Track one still image (H, W) grey (uint8 or uint16) taken at the encoder readings q_read (4,)
        [rad]; X_true: the true pose (simulation) or None -> the number of valid edges (0..8)."""
        from par4_vision.tracker import SampleState, Tracker

        cam = self.model.camera
        K, K_inv, D = cam.K, cam.K_inv, self._D
        if image.shape != (cam.height, cam.width):
            raise ValueError(f"image of {image.shape[1]} x {image.shape[0]} px, the model's camera is "
                             f"{cam.width} x {cam.height}")
        k = len(self._qs)
        trk = Tracker(K, cam.width, cam.height, self._config, diagnostics=True, distortion=D)
        try:
            prediction = self._predictor.predict(self.model.joints_from_encoders(np.asarray(q_read, dtype=float)))
        except ValueError:
            prediction = None
        for _ in range(3):
            e = trk.track(image, prediction)
        n_valid = 0
        for i in range(4):
            for j in range(2):
                if not e.valid[i, j]:
                    continue
                keep = e.sample_state[i, j] == SampleState.KEPT
                uv = e.samples[i, j][keep]
                if self.part_clearance > 0.0 and prediction is not None:
                    uv = uv[self._clear_of_parts(prediction, uv, i)]
                if D is not None:  # the tracker's points are undistorted with the model's lens: back to raw
                    xy = uv @ K_inv[:2, :2].T + K_inv[:2, 2]
                    uv = distort(xy, D) @ K[:2, :2].T + K[:2, 2]
                self._pts.append(uv)
                self._cfg += [k] * len(uv)
                self._legs += [i] * len(uv)
                self._edges += [j] * len(uv)
                n_valid += 1
        self._qs.append(np.array(q_read, dtype=float))
        if self._images is not None:
            self._images.append(np.array(image))
        self._Xs.append(None if X_true is None else np.array(X_true, dtype=float))
        return n_valid

    def _clear_of_parts(self, prediction: Any, uv: np.ndarray, leg: int) -> np.ndarray:
        """(n,) bool: the points uv (n, 2) [undistorted px] of leg ``leg`` farther than ``part_clearance``
        px from the predicted outline of every other part (:mod:`par4_vision.occluders`)."""
        from par4_vision.occluders import projected_parts, site_weights

        parts = prediction.parts
        if parts is None or prediction.axis_ends is None or len(uv) == 0:
            return np.ones(len(uv), dtype=bool)
        ends, half, usable = projected_parts(self.model.camera.K, prediction.axis_ends, prediction.radius,
                                             parts[0], parts[1], self._config.part_radius_default)
        feet = np.ascontiguousarray(np.stack((uv, uv), axis=1), dtype=np.float64)
        w = site_weights(feet, np.zeros(1), np.full(len(uv), leg, dtype=np.int64), ends, half, usable,
                         self.part_clearance, 1e-6)
        return w[:, 0] > 0.5

    def save_images(self, path: str | Path) -> Path:
        """Write the still images tracked (made with ``keep_images``) as .npz: images (M, H, W) grey,
        q_read (M, 4) [rad], the readings each was tracked with (``add`` again to re-track)."""
        if self._images is None:
            raise ValueError("the recorder was made without keep_images")
        p = Path(path)
        with open(p, "wb") as f:
            np.savez_compressed(f, images=np.array(self._images).reshape(-1, self.model.camera.height,
                                                                          self.model.camera.width),
                                q_read=np.array(self._qs).reshape(-1, 4))
        return p

    def observations(self, meta: Mapping[str, Any]) -> Observations:
        """The configurations added so far (X_true only when every one has it)."""
        has_X = bool(self._Xs) and all(x is not None for x in self._Xs)
        return Observations(
            q_read=np.array(self._qs).reshape(-1, 4),
            points=np.concatenate(self._pts) if self._pts else np.zeros((0, 2)),
            config=np.array(self._cfg, dtype=int), leg=np.array(self._legs, dtype=int),
            edge=np.array(self._edges, dtype=int), X_true=np.array(self._Xs) if has_X else None, meta=dict(meta),
        )


def collect_in_process(world: Par4Params, model: Par4Params, q_model: np.ndarray, noise: float = 0.0,
                       seed: int = 0, tracker: Mapping[str, Any] | None = None,
                       progress: Callable[[int, int, str], None] | None = None,
                       images: str | Path | None = None, part_clearance: float = 0.0) -> Observations:
    """Render and track each configuration (module docstring): -> Observations with the true poses.
    images: also write the still images there (:meth:`ObservationRecorder.save_images`);
    part_clearance [px]: sites this near another part are left out (0: every kept site; see
    :data:`PART_CLEARANCE`)."""
    from par4_description.geometry import fgm
    from par4_sim.render import Renderer, RenderOptions
    from par4_sim.simulation import SimConfig, Simulation

    recorder = ObservationRecorder(model, tracker, keep_images=images is not None, part_clearance=part_clearance)
    X = world.start_pose
    M = len(q_model)
    for k, qm in enumerate(np.asarray(q_model, dtype=float)):
        q_read = model.encoders_from_joints(qm)  # the readings the model commands
        X = fgm(world.robot, world.joints_from_encoders(q_read), X)
        sim = Simulation(world, X, SimConfig())
        image = Renderer(world, RenderOptions(noise_sigma=noise, seed=seed + k)).render(sim.q, sim.X).image
        n_valid = recorder.add(image, sim.measured_q(), sim.X)
        if progress:
            progress(k + 1, M, f"{n_valid} of 8 edges")
    if images is not None:
        recorder.save_images(images)
    return recorder.observations({"source": "in-process render + tracker", "noise_sigma": noise, "seed": seed})
