"""Synthetic camera images of the Par4 with sub-pixel-exact leg silhouettes (numpy, numba, OpenCV; no ROS).

What is drawn: the eight forearm legs (both legs of each parallelogram), the four arms, the elbow
crossbars, the nacelle (two plates and the rod) and, optionally, a moving distractor, over a
background with a mild gradient, in painter's order (far first, the camera looks up, +z_c up).

Exactness. A cylinder seen by a pinhole camera is bounded by its two contour generators
``A + R n^j + s u`` (the tangent planes through the camera centre, model.md "Edges of a leg"): in
the image they are exactly the edge lines ``p_n^j`` of model.md, between the projected end
points. Each solid is a convex polygon in the image (a cylinder: its two edge lines and the two
chords through the projected ends of the contour generators), and the coverage of a pixel is
``clip(0.5 - d, 0, 1)`` with d the largest signed distance [px] of the pixel centre to the
polygon's sides (positive outside). The 0.5 level of the anti-aliased profile is therefore exactly
on each line. Pixel (row r, column c) has its centre at (u, v) = (c, r), the convention of the
camera model (cx = 320 for a 640 px wide image).

Cylinders are shaded across their width (flat within ``Appearance.rim`` px of each edge, brighter
in the middle); plates and the distractor are flat. Only pixels near each solid are computed:
every image row of a solid is split analytically into boundary pixels (anti-aliased, exact
coverage) and interior pixels (coverage 1, shaded per pixel). The geometry (solids as convex pixel
polygons) is numpy; the rasterisation is one compiled kernel (``raster_kernels``, numba; issue 3).
Compositing is done on the uint8 image (each written pixel rounded once).

Lens distortion. When the camera has ``plumb_bob`` distortion (``camera.distortion``), each pixel
takes the undistorted scene at the pixel centre's undistorted position (:mod:`par4_sim.lens`): the
silhouettes, straight lines in undistorted coordinates, curve in the image, and the coverage is
``clip(0.5 - d, 0, 1)`` with d the distance to the sides scaled to image pixels by the lens
Jacobian, so the 0.5 level lies on each model line mapped through the lens (to first order in
d: read back and re-undistorted, within 0.004 px, benchmarks/render_sim.py). Every pixel in a row
span around the distorted outline is computed (``raster_kernels.rasterise_distorted``); the
background stays in image coordinates. The ground truth (``edges_pixel``, ``segments``) stays in
undistorted pixel coordinates: the model's lines.

Harder images (:class:`par4_sim.image_options.ImageOptions`, all off by default): Lambertian shading
across the cylinders (in the kernels), a textured or graded background, motion blur (the mean of
renders over the exposure at the joint velocities), an occluder drawn over the robot, and a slow
lighting drift (with the illumination below).

Image pixel pipeline: solids over the background (averaged over the exposure with motion blur),
the occluder, then optional Gaussian blur (optics), gain and
offset (illumination, optionally flickering with t), Gaussian noise (sensor), rounding to uint8.
Noise is Gaussian with the configured sigma but not drawn per frame: a pool of 2 H W + 4096 standard
normal samples is drawn once from the seed, and each frame takes the H x W window of it at an offset
drawn from the same seeded generator, so a renderer with a given seed produces the same sequence of
images. With the default illumination the pool is scaled by sigma once (per sigma value) and added
to the composite in one OpenCV pass that rounds and saturates to uint8. Blur is a separable
Gaussian (OpenCV, kernel radius 4 sigma) from the uint8 composite to float32, before the noise.
``render(..., out=buffer)`` draws into a caller's uint8 array (the simulator node passes a view of
its Image message's buffer).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from par4_description.geometry import FGMNotConvergedError, fgm, igm
from par4_description.params import Par4Params

from .image_options import ImageOptions, background_extra, occluder_distance
from .lens import LensMap, distort_pixels, lens_map
from .raster_kernels import lens_outlines, rasterise, rasterise_distorted
from .scene import Appearance, RobotSolids, plate_outlines, robot_solids
from .sim_kernels import cylinder_outlines, solid_axes

__all__ = ["ImageOptions", "RenderOptions", "RenderResult", "Renderer", "cylinder_edge_normals", "render"]

_INACTIVE = np.array([1e-12, 0.0, -1e9])  # a side every pixel is far inside of (a != 0, see raster_kernels)


@dataclass
class RenderOptions:
    """Image degradations. Grey levels are on the 0-255 scale.

    noise_sigma: Gaussian sensor noise [grey levels]; blur_sigma: Gaussian blur [px] (0: none);
    gain, offset: illumination, I' = gain I + offset; flicker_amplitude, flicker_period [s]: the
    gain varies as gain (1 + a sin(2 pi t / period)); distractor: a light bar moving over the
    image with t; seed: noise seed (None: not reproducible).
    """

    noise_sigma: float = 0.0
    blur_sigma: float = 0.0
    gain: float = 1.0
    offset: float = 0.0
    distractor: bool = False
    seed: int | None = 0
    flicker_amplitude: float = 0.0
    flicker_period: float = 2.0

    def validate(self) -> None:
        """Raise ValueError naming the first invalid field."""
        checks = {
            "noise_sigma": self.noise_sigma >= 0.0,
            "blur_sigma": self.blur_sigma >= 0.0,
            "gain": self.gain > 0.0,
            "offset": math.isfinite(self.offset),
            "flicker_amplitude": 0.0 <= self.flicker_amplitude < 1.0,
            "flicker_period": self.flicker_period > 0.0,
        }
        for name, ok in checks.items():
            value = getattr(self, name)
            if not (ok and math.isfinite(value)):
                raise ValueError(f"RenderOptions.{name}: invalid value {value!r}")


class RenderResult:
    """One rendered frame and the ground truth of the observed legs i1 (model.md conventions).

    image: (H, W) uint8; edges_pixel: (4, 2, 3) unit p_n^j; edges_camera: (4, 2, 3) unit c_n^j;
    segments: (4, 2, 2, 2) per leg and edge the two end points (u, v) [px] of the longest visible
    piece of the edge segment (NaN when nothing is visible); visible: (4, 2) bool, the edge is
    inside the image and not occluded over at least half of its projected length;
    visible_fraction: (4, 2) that fraction (the occluder of the image options hides too); t: the time
    the frame was drawn for [s]. With lens distortion, ``edges_pixel`` and ``segments`` are in
    undistorted pixel coordinates (``par4_sim.lens.distort_pixels`` maps points into the image).
    ``segments``, ``visible`` and ``visible_fraction`` are computed on first use.
    """

    def __init__(self, image: np.ndarray, edges_pixel: np.ndarray, edges_camera: np.ndarray, t: float,
                 visibility: Callable[[], tuple[np.ndarray, np.ndarray]]) -> None:  # fmt: skip
        self.image = image
        self.edges_pixel = edges_pixel
        self.edges_camera = edges_camera
        self.t = t
        self._visibility = visibility
        self._vis: tuple[np.ndarray, np.ndarray] | None = None

    def _get(self) -> tuple[np.ndarray, np.ndarray]:
        if self._vis is None:
            segments, fraction = self._visibility()
            self._vis = (segments.copy(), fraction.copy())
        return self._vis

    @property
    def segments(self) -> np.ndarray:
        return self._get()[0]

    @property
    def visible_fraction(self) -> np.ndarray:
        return self._get()[1]

    @property
    def visible(self) -> np.ndarray:
        return self._get()[1] >= 0.5

    def __repr__(self) -> str:
        return f"RenderResult(image={self.image.shape} uint8, t={self.t:g})"


def cylinder_edge_normals(A_c: np.ndarray, u_c: np.ndarray, radius: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Edge normals of N cylinders (model.md "Edges of a leg", seed eq. 3 corrected).

    A_c (N, 3) axis points, u_c (N, 3) unit directions, radius (N,) -> (n (N, 2, 3), valid (N,)).
    ``n[:, 0]`` is n^1 (n^1 . n_hat > 0), ``n[:, 1]`` is n^2; A . n^j = -R. ``valid`` is False
    where the axis passes within R of the camera centre (no edges; n is then NaN-free garbage).
    """
    n_vec = _cross(A_c, u_c)
    n = np.linalg.norm(n_vec, axis=1)
    valid = n > radius * (1.0 + 1e-9)
    n_safe = np.where(valid, n, 1.0)
    n_hat = n_vec / n_safe[:, None]
    w = _cross(u_c, n_hat)
    s = np.where(valid, radius / n_safe, 0.0)
    c = np.sqrt(np.maximum(1.0 - s * s, 0.0))
    cn, sw = c[:, None] * n_hat, s[:, None] * w
    out = np.empty((len(cn), 2, 3))
    np.subtract(cn, sw, out=out[:, 0])
    np.subtract(-cn, sw, out=out[:, 1])
    return out, valid


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product (N, 3) x (N, 3) (np.cross has a large per-call overhead)."""
    out = np.empty((len(a), 3))
    np.subtract(a[:, 1] * b[:, 2], a[:, 2] * b[:, 1], out=out[:, 0])
    np.subtract(a[:, 2] * b[:, 0], a[:, 0] * b[:, 2], out=out[:, 1])
    np.subtract(a[:, 0] * b[:, 1], a[:, 1] * b[:, 0], out=out[:, 2])
    return out


def _polygon_sides(verts: np.ndarray) -> np.ndarray:
    """Sides (V, 3) of a convex polygon given by its vertices (V, 2) in pixels, interior negative.

    Side k runs from vertex k to vertex k + 1 ((a, b) unit). Plain Python: V is small.
    """
    pts = verts.tolist()
    n = len(pts)
    cu, cv = sum(p[0] for p in pts) / n, sum(p[1] for p in pts) / n
    out = []
    for k in range(n):
        (u0, v0), (u1, v1) = pts[k], pts[(k + 1) % n]
        a, b = v0 - v1, u1 - u0
        norm = math.hypot(a, b) or 1e-300
        a, b = a / norm, b / norm
        c = -(a * u0 + b * v0)
        if a * cu + b * cv + c > 0.0:
            a, b, c = -a, -b, -c
        out.append((a, b, c))
    return np.array(out)


class Renderer:
    """Renders the Par4 seen by the fixed camera of ``params`` (see the module docstring).

    ``render(q, X, t, qdot=...)``: q (4,) [rad], X (4,) pose of C4 (x, y, z [m], theta [rad]), t [s]
    moves the distractor, the flicker and the lighting drift, qdot (4,) [rad/s] the joint velocities
    (motion blur). ``image``: the harder-image options (:class:`ImageOptions`; ``set_image`` changes
    them). Raises ValueError on a wrong shape or a non-finite input.
    """

    def __init__(self, params: Par4Params, options: RenderOptions | None = None, appearance: Appearance | None = None,
                 image: ImageOptions | None = None):  # fmt: skip
        self.params = params
        self.image = image if image is not None else ImageOptions()
        self.options = options if options is not None else RenderOptions()
        self.options.validate()
        self.appearance = appearance if appearance is not None else Appearance()
        cam = params.camera
        self.width, self.height = int(cam.width), int(cam.height)
        self._K = np.asarray(cam.K, dtype=float)
        self._K_inv = np.asarray(cam.K_inv, dtype=float)
        self._cRb = np.asarray(cam.cRb, dtype=float)
        self._ctb = np.asarray(cam.ctb, dtype=float)
        self._outlines = plate_outlines(params.robot, self.appearance.plate_margin)
        r = params.robot
        self._solid_k = tuple(np.ascontiguousarray(a, dtype=float) for a in (
            r.P, r.arm_lengths, r.radial, (0.5 * r.parallelogram_widths)[:, None] * r.z_p, r.b, r.eps_h))
        self._lens: LensMap | None = lens_map(cam) if cam.has_distortion else None
        self._background_u8 = self._make_background()
        self.background = self._background_u8.astype(np.float32)  # (H, W) grey levels, for tests
        self.leg_edge_intensity = float(self.appearance.leg_edge)
        a = self.appearance
        # The 17 cylinders, in this order: legs i1 (4), legs i2 (4), arms (4), crossbars (4), rod (1).
        self._cyl_radius = np.array(
            [params.robot.leg_radius] * 8 + [a.arm_radius] * 4 + [a.crossbar_radius] * 4 + [a.rod_radius]
        )
        self._cyl_edge = np.array([a.leg_edge] * 8 + [a.arm_edge] * 4 + [a.crossbar_edge] * 4 + [a.rod_edge])
        self._cyl_amp = np.array([a.leg_amp] * 8 + [a.arm_amp] * 4 + [a.crossbar_amp] * 4 + [a.rod_amp])
        self.reset()

    # -- setup --------------------------------------------------------------------------------
    def reset(self, seed: int | None | str = "keep") -> None:
        """Restart the noise sequence (from ``options.seed``, or from ``seed`` if given)."""
        if seed != "keep":
            self.options.seed = seed  # type: ignore[assignment]
        self._rng = np.random.default_rng(self.options.seed)
        self._pool: np.ndarray | None = None
        self._scaled_pool: np.ndarray | None = None
        self._noise_scale: float | None = None
        self._blur_kernel: tuple[float, np.ndarray] | None = None
        self._cache: tuple | None = None

    @property
    def lens(self) -> LensMap | None:
        """The camera's per-pixel lens map (None for a pinhole camera)."""
        return self._lens

    def set_image(self, image: ImageOptions) -> None:
        """Change the harder-image options (the background is redrawn; the noise sequence goes on)."""
        self.image = image
        self._background_u8 = self._make_background()
        self.background = self._background_u8.astype(np.float32)
        self._cache = None

    def _make_background(self) -> np.ndarray:
        """(H, W) uint8: mean grey ``background`` with a gradient down (and half of it across), plus
        the texture and gradient of the image options."""
        a = self.appearance
        v = np.linspace(-0.5, 0.5, self.height)[:, None]
        u = np.linspace(-0.5, 0.5, self.width)[None, :]
        bg = a.background + a.background_gradient * v - 0.5 * a.background_gradient * u
        extra = background_extra(self.image, self.width, self.height)
        if extra is not None:
            bg = bg + extra
        return np.clip(np.rint(bg), 0, 255).astype(np.uint8)

    def _noise_pool(self) -> np.ndarray:
        """The pool of standard normal samples (float32), drawn from the seed on first use."""
        if self._pool is None:
            self._pool = self._rng.standard_normal(2 * self.width * self.height + 4096, dtype=np.float32)
        return self._pool

    def _noise_window(self, pool: np.ndarray) -> np.ndarray:
        """(H, W) window of ``pool`` at an offset drawn from the seeded generator (one draw a frame)."""
        n = self.width * self.height
        off = int(self._rng.integers(0, len(pool) - n))
        return pool[off : off + n].reshape(self.height, self.width)

    def _noise(self) -> np.ndarray:
        return self._noise_window(self._noise_pool())

    # -- geometry -----------------------------------------------------------------------------
    def _to_camera(self, p: np.ndarray) -> np.ndarray:
        return p @ self._cRb.T + self._ctb

    def _project(self, p_c: np.ndarray) -> np.ndarray:
        z = p_c[..., 2:3]
        h = p_c @ self._K.T
        return h[..., :2] / np.where(z > 1e-9, z, np.nan)

    def _solids(self, q: np.ndarray, X: np.ndarray) -> RobotSolids:
        """:func:`par4_sim.scene.robot_solids` at (q, X), its segments compiled
        (:func:`par4_sim.sim_kernels.solid_axes`, the same numbers)."""
        r = self.params.robot
        th = X[3]
        legs, arms, crossbars, rod, c1 = solid_axes(np.cos(q), np.sin(q), np.sin(th), np.cos(th), X, *self._solid_k,
                                                    float(r.nacelle_rod), float(self.appearance.rod_drop))
        c4 = X[:3]
        return RobotSolids(legs=legs, arms=arms, crossbars=crossbars, rod=rod,
                           plates=(self._outlines[0] + c4, self._outlines[1] + c1), tool_angle=float(r.kappa * X[3]))

    def _cylinders(self, ends_b: np.ndarray, radius: np.ndarray):
        """N cylinders (N, 2, 3) in F_b -> (lines (N, 4, 3), corners (N, 4, 2), n_c (N, 2, 3), ok (N,), z (N,))
        (compiled: :func:`par4_sim.sim_kernels.cylinder_outlines`; edges by :func:`cylinder_edge_normals`'s rule)."""
        return cylinder_outlines(np.ascontiguousarray(ends_b, dtype=np.float64), radius, self._cRb, self._ctb, self._K,
                                 self._K_inv)

    def _distractor(self, t: float) -> np.ndarray:
        """Corners (4, 2) [px] of the moving bar at time t [s]."""
        W, H = self.width, self.height
        c = np.array(
            [
                W * (0.5 + 0.38 * math.sin(2 * math.pi * t / 5.0)),
                H * (0.5 + 0.36 * math.sin(2 * math.pi * t / 3.7 + 1.0)),
            ]
        )
        a = 2 * math.pi * t / 7.0
        along = np.array([math.cos(a), math.sin(a)]) * (0.12 * W)
        across = np.array([-math.sin(a), math.cos(a)]) * 7.0
        return np.array([c - along - across, c + along - across, c + along + across, c - along + across])

    # -- rendering ----------------------------------------------------------------------------
    def render(self, q: np.ndarray, X: np.ndarray, t: float = 0.0, out: np.ndarray | None = None,
               qdot: np.ndarray | None = None) -> RenderResult:  # fmt: skip
        """Draw the frame; ``out``: an (H, W) uint8 C-contiguous array to draw into (then the result's
        image); ``qdot`` (4,) [rad/s]: joint velocities, used by motion blur (None: the robot is still)."""
        if out is not None and (out.shape != (self.height, self.width) or out.dtype != np.uint8
                                or not out.flags.c_contiguous or not out.flags.writeable):  # fmt: skip
            raise ValueError(f"render: out must be a writable C-contiguous ({self.height}, {self.width}) uint8 array")
        q = np.asarray(q, dtype=float)
        X = np.asarray(X, dtype=float)
        if q.shape != (4,) or X.shape != (4,):
            raise ValueError(f"render: expected q (4,) and X (4,), got {q.shape} and {X.shape}")
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(X)) and math.isfinite(t)):
            raise ValueError("render: q, X and t must be finite")
        blur = self.image.motion_blur_exposure > 0.0 and qdot is not None
        if blur:
            qdot = np.asarray(qdot, dtype=float)
            if qdot.shape != (4,) or not np.all(np.isfinite(qdot)):
                raise ValueError(f"render: expected a finite qdot (4,), got {qdot.shape}")
            blur = bool(np.any(qdot != 0.0))
        key = (q.tobytes(), X.tobytes(), float(t) if self.options.distractor else None,
               qdot.tobytes() if blur else None)  # fmt: skip
        if self._cache is None or self._cache["key"] != key:
            solids = self._solids(q, X)
            prims, legs = self._primitives(solids, t)
            order = np.argsort(-prims["depth"], kind="stable")  # far first
            img = self._exposure(q, X, qdot, t) if blur else self._rasterise(prims, order)
            if self.image.occluder != "none":
                self._draw_occluder(img)
            self._cache = {"key": key, "img": img, "legs": legs, "prims": prims, "order": order, "vis": None}
        cache = self._cache
        img = cache["img"]
        img_u8 = self._finish(img, t, out)
        if img_u8 is img:  # the cached composite stays private
            img_u8 = img.copy() if out is None else out
            if out is not None:
                np.copyto(out, img)
        return RenderResult(img_u8, cache["legs"]["p_n"].copy(), cache["legs"]["n_c"].copy(), float(t),
                            lambda: self._cached_visibility(cache))  # fmt: skip

    def _cached_visibility(self, cache: dict) -> tuple[np.ndarray, np.ndarray]:
        if cache["vis"] is None:
            order = cache["order"]
            rank = np.empty_like(order)
            rank[order] = np.arange(len(order))
            cache["vis"] = self._visibility(cache["prims"], rank, cache["legs"])
        return cache["vis"]

    def _primitives(self, s: RobotSolids, t: float):
        """All solids as convex pixel polygons: -> (prims dict, observed-leg data)."""
        a = self.appearance
        n_cyl = self._cyl_radius.shape[0]
        ends = np.concatenate((s.legs[:, 0], s.legs[:, 1], s.arms, s.crossbars, s.rod[None]))  # (17, 2, 3)
        lines, corners, n_c, ok, z = self._cylinders(ends, self._cyl_radius)
        polys = []  # flat convex polygons: (vertices (V, 2) px, grey, depth)
        plates_c = self._to_camera(np.concatenate(s.plates))
        if np.all(plates_c[:, 2] > 1e-6):
            px = self._project(plates_c)
            n0 = len(s.plates[0])
            for sl, grey in ((slice(0, n0), a.plate_c4), (slice(n0, None), a.plate_c1)):
                polys.append((px[sl], grey, float(plates_c[sl, 2].mean())))
        if self.options.distractor:
            polys.append((self._distractor(t), a.distractor, 0.0))  # nearest of all
        n = n_cyl + len(polys)
        kmax = max([4] + [len(px) for px, _, _ in polys])  # sides per polygon (padded with inactive sides)
        L = np.empty((n, kmax, 3))
        L[:] = _INACTIVE
        L[:n_cyl, :4] = lines
        verts = np.empty((n, kmax, 2))
        verts[:n_cyl, :4] = corners
        verts[:n_cyl, 4:] = corners[:, 3:4]
        edge = np.empty(n)
        amp = np.zeros(n)
        depth = np.empty(n)
        edge[:n_cyl], amp[:n_cyl], depth[:n_cyl] = self._cyl_edge, self._cyl_amp, z
        valid = np.ones(n, dtype=bool)
        valid[:n_cyl] = ok
        for k, (px, grey, zz) in enumerate(polys):
            m = n_cyl + k
            nv = len(px)
            L[m, :nv] = _polygon_sides(px)
            verts[m, :nv], verts[m, nv:] = px, px[-1]
            edge[m], depth[m] = grey, zz
        valid &= np.isfinite(L).all(axis=(1, 2)) & np.isfinite(verts).all(axis=(1, 2))
        flat = np.abs(L[..., 0]) < 1e-12  # horizontal sides: a = +-1e-12 (see raster_kernels)
        L[..., 0][flat] = 1e-12
        tag = np.zeros(n, dtype=np.int64)
        tag[:8] = np.arange(1, 9)
        cyl = np.zeros(n, dtype=bool)
        cyl[:n_cyl] = True
        keep = np.flatnonzero(valid)
        prims = {
            "lines": L[keep],
            "verts": verts[keep],
            "edge": edge[keep],
            "amp": amp[keep],
            "depth": depth[keep],
            "tag": tag[keep],
            "cylinder": cyl[keep],
        }
        p_n = n_c[:4] @ self._K_inv
        p_n /= np.sqrt(np.einsum("ijk,ijk->ij", p_n, p_n))[..., None]
        legs = {"n_c": n_c[:4].copy(), "p_n": p_n, "corners": corners[:4], "ok": ok[:4]}
        return prims, legs

    def _rasterise(self, prims, order: np.ndarray) -> np.ndarray:
        """Composite the primitives, drawn in ``order`` (far first), over the background: -> (H, W) uint8.

        One compiled kernel (``raster_kernels.rasterise``): per image row of each primitive, the columns
        with coverage > 0 and those with coverage 1 follow analytically from its sides; only the pixels
        in between (the anti-aliased band) get the per-side distance computation.
        """
        img = self._background_u8.copy()
        lam = np.where(prims["cylinder"], self.image.shading, 0.0)
        a = math.radians(self.image.light_angle)
        light_s, light_c = math.sin(a), math.cos(a)
        rim = float(self.appearance.rim)
        if self._lens is None:
            rasterise(img, prims["lines"], prims["verts"], prims["edge"], prims["amp"], order, rim, lam, light_s,
                      light_c)  # fmt: skip
            return img
        cam = self.params.camera
        outline = lens_outlines(prims["verts"], np.array(self._lens.box), np.array([cam.fx, cam.fy, cam.cx, cam.cy]),
                                np.asarray(cam.D, dtype=float), 3.0)  # fmt: skip
        rasterise_distorted(img, prims["lines"], outline, prims["edge"], prims["amp"], order, rim, lam, light_s,
                            light_c, self._lens.undistorted, self._lens.jac, self._lens.smax)  # fmt: skip
        return img

    def _exposure(self, q: np.ndarray, X: np.ndarray, qdot: np.ndarray, t: float) -> np.ndarray:
        """Motion blur: the mean of ``motion_blur_samples`` composites at q + qdot s, s evenly over the
        exposure centred on the frame (poses by the FGM from X; a sample whose FGM fails is left out)."""
        o = self.image
        n = o.motion_blur_samples
        acc = np.zeros((self.height, self.width), dtype=np.uint16)  # 64 x 255 fits
        used = 0
        for k in range(n):
            s = o.motion_blur_exposure * ((k + 0.5) / n - 0.5)
            q_k = q + qdot * s
            try:
                X_k = fgm(self.params.robot, q_k, X)
            except (FGMNotConvergedError, ValueError):
                continue
            prims, _ = self._primitives(robot_solids(self.params, q_k, X_k, self.appearance, self._outlines), t)
            acc += self._rasterise(prims, np.argsort(-prims["depth"], kind="stable"))
            used += 1
        if used == 0:  # every sample failed: the still image of the frame
            prims, _ = self._primitives(robot_solids(self.params, q, X, self.appearance, self._outlines), t)
            return self._rasterise(prims, np.argsort(-prims["depth"], kind="stable"))
        return ((acc + used // 2) // used).astype(np.uint8)

    def _draw_occluder(self, img: np.ndarray) -> None:
        """The occluder over ``img`` (in place), anti-aliased: coverage ``clip(0.5 - d, 0, 1)``."""
        o = self.image
        r = 0.5 * math.hypot(*o.occluder_size) + 2.0
        cu, cv = o.occluder_center
        u0, u1 = max(int(math.floor(cu - r)), 0), min(int(math.ceil(cu + r)), self.width - 1)
        v0, v1 = max(int(math.floor(cv - r)), 0), min(int(math.ceil(cv + r)), self.height - 1)
        if u0 > u1 or v0 > v1:
            return
        vv, uu = np.mgrid[v0 : v1 + 1, u0 : u1 + 1]
        cov = np.clip(0.5 - occluder_distance(o, np.stack((uu, vv), axis=-1)), 0.0, 1.0).astype(np.float32)
        under = img[v0 : v1 + 1, u0 : u1 + 1].astype(np.float32)
        img[v0 : v1 + 1, u0 : u1 + 1] = (under + cov * (np.float32(o.occluder_grey) - under) + 0.5).astype(np.uint8)

    def _occluded(self, p0: np.ndarray, p1: np.ndarray) -> list[tuple[float, float]]:
        """Parameter intervals of the segment p0 + s (p1 - p0) [undistorted px] behind the occluder
        (its image through the lens more than half covered), sampled every 0.5 px or less."""
        n = int(min(max(2.0 * np.hypot(*(p1 - p0)), 8.0), 8000.0))
        s = np.linspace(0.0, 1.0, n + 1)
        uv = p0 + s[:, None] * (p1 - p0)
        if self._lens is not None:
            uv = distort_pixels(self.params.camera, uv)
        d = occluder_distance(self.image, uv)
        inside = d < 0.0
        out = []
        k = 0
        while k <= n:
            if not inside[k]:
                k += 1
                continue
            j = k
            while j < n and inside[j + 1]:
                j += 1
            a = s[k] if k == 0 else s[k] - d[k] / (d[k] - d[k - 1]) * (s[k] - s[k - 1])
            b = s[j] if j == n else s[j] + d[j] / (d[j] - d[j + 1]) * (s[j + 1] - s[j])
            out.append((float(a), float(b)))
            k = j + 1
        return out

    def _image_intervals(self, p0: np.ndarray, p1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Parameter intervals [s0, s1] of segments p0 + s (p1 - p0) (S, 2) [undistorted px] whose image
        (through the lens) is inside the image: -> s0, s1 (S, 1). Sampled every 0.5 px or less, the
        ends refined by linear interpolation of the distance to the image border."""
        W, H = self.width, self.height
        s0, s1 = np.zeros((len(p0), 1)), np.full((len(p0), 1), -1.0)
        for k in range(len(p0)):
            n = int(min(max(2.0 * np.hypot(*(p1[k] - p0[k])), 8.0), 8000.0))
            s = np.linspace(0.0, 1.0, n + 1)
            uv = distort_pixels(self.params.camera, p0[k] + s[:, None] * (p1[k] - p0[k]))
            m = np.minimum(np.minimum(uv[:, 0], W - 1.0 - uv[:, 0]), np.minimum(uv[:, 1], H - 1.0 - uv[:, 1]))
            inside = np.flatnonzero(m >= 0.0)
            if len(inside) == 0:
                continue
            i, j = inside[0], inside[-1]
            s0[k] = s[i] if i == 0 else s[i] - m[i] / (m[i] - m[i - 1]) * (s[i] - s[i - 1])
            s1[k] = s[j] if j == n else s[j] + m[j] / (m[j] - m[j + 1]) * (s[j + 1] - s[j])
        return s0, s1

    def _visibility(self, prims, rank: np.ndarray, legs) -> tuple[np.ndarray, np.ndarray]:
        """Visible pieces of the 8 edges of the observed legs: -> segments (4, 2, 2, 2), fraction (4, 2).

        An edge is clipped to the image (pixel centres; through the lens when there is one) and loses
        every piece inside the outline of a solid drawn after its leg.
        """
        W, H = self.width, self.height
        segments = np.full((4, 2, 2, 2), np.nan)
        fraction = np.zeros((4, 2))
        c = legs["corners"]  # (4, 4, 2): a1, b1, b2, a2
        p0 = np.stack((c[:, 0], c[:, 3]), axis=1).reshape(8, 2)
        p1 = np.stack((c[:, 1], c[:, 2]), axis=1).reshape(8, 2)
        ok = np.repeat(legs["ok"], 2) & np.all(np.isfinite(p0) & np.isfinite(p1), axis=1)
        p0, p1 = np.where(ok[:, None], p0, 0.0), np.where(ok[:, None], p1, 1.0)
        image_sides = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, -(W - 1.0)], [0.0, -1.0, 0.0], [0.0, 1.0, -(H - 1.0)]])
        if self._lens is None:
            s0, s1 = _clip_segments(image_sides[None], p0, p1)  # (8, 1)
        else:
            s0, s1 = self._image_intervals(p0, p1)
        o0, o1 = _clip_segments(prims["lines"], p0, p1)  # (8, P)
        tag = prims["tag"]
        me = np.array([np.flatnonzero(tag == i + 1)[0] if legs["ok"][i] else 0 for i in range(4)]).repeat(2)
        hit = (o1 > o0) & (rank[None, :] > rank[me][:, None])
        for k in np.flatnonzero(ok & (s1[:, 0] > s0[:, 0])):
            pieces = [(float(s0[k, 0]), float(s1[k, 0]))]
            for m in np.flatnonzero(hit[k]):
                pieces = _subtract(pieces, float(o0[k, m]), float(o1[k, m]))
            if self.image.occluder != "none":
                for a, b in self._occluded(p0[k], p1[k]):
                    pieces = _subtract(pieces, a, b)
            if not pieces:
                continue
            i, j = divmod(int(k), 2)
            fraction[i, j] = sum(b - a for a, b in pieces)
            a0, a1 = max(pieces, key=lambda ab: ab[1] - ab[0])
            d = p1[k] - p0[k]
            segments[i, j] = (p0[k] + a0 * d, p0[k] + a1 * d)
        return segments, fraction

    def _finish(self, img: np.ndarray, t: float, out: np.ndarray | None = None) -> np.ndarray:
        """Blur, illumination and noise on the uint8 composite, into ``out`` if given (nothing to do by
        default: then ``img`` itself is returned)."""
        o = self.options
        gain = o.gain * (1.0 + o.flicker_amplitude * math.sin(2.0 * math.pi * t / o.flicker_period))
        offset = o.offset
        if self.image.drift:
            g_drift, o_drift = self.image.lighting(t)
            gain, offset = gain * g_drift, offset + o_drift
        if o.blur_sigma <= 0.0 and o.noise_sigma <= 0.0 and gain == 1.0 and offset == 0.0:
            return img
        if o.blur_sigma > 0.0:  # separable Gaussian, uint8 in, float32 out (no rounding before the noise)
            if self._blur_kernel is None or self._blur_kernel[0] != o.blur_sigma:
                size = 2 * math.ceil(4.0 * o.blur_sigma) + 1
                self._blur_kernel = (o.blur_sigma, cv2.getGaussianKernel(size, o.blur_sigma, cv2.CV_32F))
            k = self._blur_kernel[1]
            f = cv2.sepFilter2D(img, cv2.CV_32F, k, k, borderType=cv2.BORDER_REPLICATE)
        else:
            f = None
        if gain == 1.0 and offset == 0.0:  # one pass: the sum, rounded and saturated to uint8
            if o.noise_sigma <= 0.0:
                return cv2.convertScaleAbs(f) if out is None else cv2.convertScaleAbs(f, dst=out)  # f >= 0
            if self._noise_scale != o.noise_sigma:  # the pool, scaled once per sigma
                self._scaled_pool = self._noise_pool() * np.float32(o.noise_sigma)
                self._noise_scale = o.noise_sigma
            noise = self._noise_window(self._scaled_pool)
            src = img if f is None else f
            if out is None:
                return cv2.add(src, noise, dtype=cv2.CV_8U)
            return cv2.add(src, noise, dst=out, dtype=cv2.CV_8U)
        if f is None:
            f = img.astype(np.float32)
        if o.noise_sigma > 0.0:
            f = cv2.scaleAdd(self._noise(), o.noise_sigma / gain, f)  # noise in output grey levels
        if o.noise_sigma > 0.0 or offset < 0.0:
            np.maximum(f, -offset / gain, out=f)  # no negative grey level (convertScaleAbs takes |.|)
        if out is None:
            return cv2.convertScaleAbs(f, alpha=gain, beta=offset)  # rounds and saturates to uint8
        cv2.convertScaleAbs(f, dst=out, alpha=gain, beta=offset)
        return out


def render(params: Par4Params, X: np.ndarray | None = None, q: np.ndarray | None = None,
           image: ImageOptions | None = None, options: RenderOptions | None = None, t: float = 0.0,
           qdot: np.ndarray | None = None, appearance: Appearance | None = None) -> RenderResult:  # fmt: skip
    """One frame with fresh renderer state: the pose X (4,) (q by the IGM) or the joints q (4,) [rad]
    (X by the FGM from the start pose), or both; ``image``, ``options``: the harder-image and sensor
    options; t [s]; qdot (4,) [rad/s] for motion blur. For a sequence of frames (a noise sequence, or
    speed: the background and lens are set up once) keep a :class:`Renderer` instead.
    """
    if X is None and q is None:
        raise ValueError("render: give the pose X or the joints q")
    if X is None:
        X = fgm(params.robot, np.asarray(q, dtype=float), np.asarray(params.start_pose, dtype=float))
    if q is None:
        q = igm(params.robot, np.asarray(X, dtype=float))
    return Renderer(params, options, appearance, image).render(q, X, t, qdot=qdot)


def _clip_segments(polys: np.ndarray, p0: np.ndarray, p1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Parameter intervals [s0, s1] of segments p0 + s (p1 - p0), s in [0, 1], inside convex polygons.

    polys (F, K, 3) (interior negative), p0, p1 (S, 2) -> s0, s1 (S, F) (empty when s1 <= s0).
    """
    f0 = np.einsum("fkc,sc->sfk", polys[..., :2], p0) + polys[None, ..., 2]
    f1 = np.einsum("fkc,sc->sfk", polys[..., :2], p1) + polys[None, ..., 2]
    df = f1 - f0
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -f0 / df
    lo = np.where(df < 0.0, s, -np.inf).max(axis=2)
    hi = np.where(df > 0.0, s, np.inf).min(axis=2)
    outside = ((df == 0.0) & (f0 >= 0.0)).any(axis=2)
    lo = np.maximum(lo, 0.0)
    hi = np.where(outside, -1.0, np.minimum(hi, 1.0))
    return lo, hi


def _subtract(pieces: list[tuple[float, float]], a: float, b: float) -> list[tuple[float, float]]:
    """Intervals minus (a, b)."""
    out = []
    for p, q in pieces:
        if b <= p or a >= q:
            out.append((p, q))
            continue
        if a > p:
            out.append((p, a))
        if b < q:
            out.append((b, q))
    return out
