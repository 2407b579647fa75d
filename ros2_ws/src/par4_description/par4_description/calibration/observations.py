"""Calibration data: edge points and encoder readings of M configurations, their file, the check that
they can calibrate, and ideal observations made from a world model (no image)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..geometry import fgm
from ..params import Par4Params
from .parameters import CalibrationError


@dataclass
class Observations:
    """Edge points in M configurations.

    q_read (M, 4): encoder readings [rad]; points (N, 2): raw image points [px] (in the distorted
    image, as the lens put them); config, leg, edge (N,): configuration 0..M-1, leg 0..3, edge 0..1
    of each point; X_true (M, 4) or None: the true poses (simulation only); meta: how they were made.
    """

    q_read: np.ndarray
    points: np.ndarray
    config: np.ndarray
    leg: np.ndarray
    edge: np.ndarray
    X_true: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    @property
    def num_configs(self) -> int:
        return int(len(self.q_read))

    def subset(self, configs: np.ndarray | list[int]) -> Observations:
        """The observations of the listed configurations, renumbered 0..len-1."""
        configs = np.asarray(configs, dtype=int)
        remap = np.full(self.num_configs, -1)
        remap[configs] = np.arange(len(configs))
        keep = remap[self.config] >= 0
        return Observations(
            q_read=self.q_read[configs].copy(), points=self.points[keep].copy(), config=remap[self.config[keep]],
            leg=self.leg[keep].copy(), edge=self.edge[keep].copy(),
            X_true=None if self.X_true is None else self.X_true[configs].copy(), meta=dict(self.meta),
        )

    def save(self, path: str | Path) -> Path:
        """Write as a .npz file (arrays, and ``meta`` as JSON); the path is written as given."""
        p = Path(path)
        arrays = {"q_read": self.q_read, "points": self.points, "config": self.config, "leg": self.leg,
                  "edge": self.edge, "meta": np.array(json.dumps(self.meta))}
        if self.X_true is not None:
            arrays["X_true"] = self.X_true
        with open(p, "wb") as f:
            np.savez_compressed(f, format=np.array("par4-calibration-observations-1"), **arrays)
        return p

    @classmethod
    def load(cls, path: str | Path) -> Observations:
        """Read a file of :meth:`save`; CalibrationError naming the file on any problem."""
        p = Path(path)
        try:
            with np.load(p, allow_pickle=False) as z:
                if "format" not in z.files or str(z["format"]) != "par4-calibration-observations-1":
                    raise CalibrationError(f"{p}: not a par4 calibration observation file")
                obs = cls(q_read=np.asarray(z["q_read"], dtype=float), points=np.asarray(z["points"], dtype=float),
                          config=np.asarray(z["config"], dtype=int), leg=np.asarray(z["leg"], dtype=int),
                          edge=np.asarray(z["edge"], dtype=int),
                          X_true=np.asarray(z["X_true"], dtype=float) if "X_true" in z.files else None,
                          meta=json.loads(str(z["meta"])))
        except CalibrationError:
            raise
        except FileNotFoundError:
            raise CalibrationError(f"{p}: no such file") from None
        except Exception as exc:  # zip, pickle, key or JSON errors: a corrupt file
            why = f"{type(exc).__name__}: {exc}"
            raise CalibrationError(f"{p}: unreadable or corrupt observation file ({why})") from None
        obs.validate(str(p))
        return obs

    def validate(self, where: str = "observations") -> None:
        """Shapes, ranges and finiteness; CalibrationError naming what is wrong."""
        M = self.num_configs
        if M == 0 or len(self.points) == 0:
            raise CalibrationError(f"{where}: empty (no configuration or no edge point)")
        if self.q_read.shape != (M, 4) or self.points.shape[1:] != (2,):
            raise CalibrationError(f"{where}: bad array shapes q_read {self.q_read.shape}, points {self.points.shape}")
        n = len(self.points)
        if not (len(self.config) == len(self.leg) == len(self.edge) == n):
            raise CalibrationError(f"{where}: point labels and points differ in length")
        if not (np.isfinite(self.q_read).all() and np.isfinite(self.points).all()):
            raise CalibrationError(f"{where}: non-finite joint readings or edge points")
        if (self.config.min() < 0 or self.config.max() >= M or self.leg.min() < 0 or self.leg.max() > 3
                or self.edge.min() < 0 or self.edge.max() > 1):
            raise CalibrationError(f"{where}: point labels out of range")


def check_data(obs: Observations, min_configs: int = 8, min_points: int = 3) -> None:
    """Refuse data that cannot calibrate, naming why: fewer than ``min_configs`` configurations, all
    at (nearly) one pose, or a leg seen (with at least ``min_points`` points on both edges) in fewer
    than ``min_configs`` configurations."""
    obs.validate()
    M = obs.num_configs
    if M < min_configs:
        raise CalibrationError(f"too few configurations: {M} (at least {min_configs} needed)")
    spread = np.degrees(obs.q_read.max(axis=0) - obs.q_read.min(axis=0))
    if float(spread.max()) < 0.5:
        raise CalibrationError(
            f"degenerate configurations: all {M} are at one pose (joint spread {spread.max():.3g} deg < 0.5 deg)")
    counts = np.zeros((M, 4, 2), dtype=int)
    np.add.at(counts, (obs.config, obs.leg, obs.edge), 1)
    seen = (counts >= min_points).all(axis=2).sum(axis=0)  # configurations where each leg has both edges
    for i in range(4):
        if seen[i] == 0:
            raise CalibrationError(f"leg {i + 1} is never seen (no configuration with both of its edges)")
        if seen[i] < min_configs:
            raise CalibrationError(
                f"leg {i + 1} is seen in only {int(seen[i])} configurations (at least {min_configs} needed)")



def ideal_observations(world: Par4Params, model: Par4Params, q_model: np.ndarray, points_per_edge: int = 10,
                       noise_px: float = 0.0, seed: int = 0) -> Observations:
    """Edge points exactly on the world's silhouettes (no image): the robot commanded to the joint
    angles ``q_model`` (M, 4) as the model reads them (encoders q_read = q_model - dq_model), its
    true joints q_read + dq_world, its pose by the world's FGM; ``points_per_edge`` points spread
    over the segment between the axis ends' images on each edge line, distorted by the world's lens,
    plus Gaussian noise ``noise_px``. Legs not in the image are left out."""
    from ..camera import CameraModel
    from ..distortion import distort
    from ..lines import model_edges

    rng = np.random.default_rng(seed)
    cam = CameraModel(world.camera)
    K = world.camera.K
    qs, pts, cfg, legs, edges, Xs = [], [], [], [], [], []
    X = world.start_pose
    for k, qm in enumerate(np.asarray(q_model, dtype=float)):
        q_read = model.encoders_from_joints(qm)
        q_true = world.joints_from_encoders(q_read)
        X = fgm(world.robot, q_true, X)
        e = model_edges(world, q_true, X, cam)
        qs.append(q_read)
        Xs.append(X)
        t = np.linspace(0.05, 0.95, points_per_edge)
        for i in range(4):
            if not e.visible[i]:
                continue
            a, b = e.A_c[i] / e.A_c[i, 2], e.B_c[i] / e.B_c[i, 2]
            for j in range(2):
                n = e.n_c[i, j]
                seg = a[None, :2] + t[:, None] * (b - a)[None, :2]  # axis points (normalised)
                nn = n[:2] / np.dot(n[:2], n[:2])
                foot = seg - ((seg @ n[:2]) + n[2])[:, None] * nn  # on the edge line
                xd = distort(foot, world.camera.D)
                uv = xd @ K[:2, :2].T + K[:2, 2]
                if noise_px > 0:
                    uv = uv + rng.normal(0.0, noise_px, uv.shape)
                inside = cam.in_image(uv)
                pts.append(uv[inside])
                m = int(inside.sum())
                cfg += [k] * m
                legs += [i] * m
                edges += [j] * m
    return Observations(q_read=np.array(qs), points=np.concatenate(pts) if pts else np.zeros((0, 2)),
                        config=np.array(cfg, dtype=int), leg=np.array(legs, dtype=int),
                        edge=np.array(edges, dtype=int), X_true=np.array(Xs),
                        meta={"source": "ideal", "noise_px": noise_px})
