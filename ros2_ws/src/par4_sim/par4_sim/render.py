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
polygons) is numpy; the rasterisation is one compiled kernel (``raster_kernels``, numba).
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
the occluder (:func:`par4_sim.image_options.draw_occluder`), then the sensor: blur, illumination and
seeded noise (:class:`par4_sim.sensor.Sensor`). ``render(..., out=buffer)`` draws into a caller's
uint8 array (the simulator node passes a view of its Image message's buffer). The ground truth of
what each edge shows is :mod:`par4_sim.edge_visibility`; the outline geometry in numpy,
:mod:`par4_sim.outlines`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from par4_description.geometry import FGMNotConvergedError, fgm, igm
from par4_description.params import Par4Params

from .edge_visibility import edge_visibility
from .image_options import ImageOptions, background_extra, draw_occluder
from .lens import LensMap, lens_map
from .outlines import cylinder_edge_normals, polygon_sides
from .raster_kernels import lens_outlines, rasterise, rasterise_distorted
from .scene import Appearance, RobotSolids, plate_outlines, robot_solids
from .sensor import RenderOptions, Sensor
from .sim_kernels import cylinder_outlines, solid_axes

__all__ = ["ImageOptions", "RenderOptions", "RenderResult", "Renderer", "cylinder_edge_normals", "render"]

_INACTIVE = np.array([1e-12, 0.0, -1e9])  # a side every pixel is far inside of (a != 0, see raster_kernels)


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
        options = options if options is not None else RenderOptions()
        options.validate()
        self.appearance = appearance if appearance is not None else Appearance()
        cam = params.camera
        self.width, self.height = int(cam.width), int(cam.height)
        self._sensor = Sensor(options, self.width, self.height)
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
        self._sensor.reset()
        self._cache: dict | None = None

    @property
    def options(self) -> RenderOptions:
        """The sensor's options (:class:`par4_sim.sensor.RenderOptions`), read at every frame."""
        return self._sensor.options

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
                draw_occluder(self.image, img)
            self._cache = {"key": key, "img": img, "legs": legs, "prims": prims, "order": order, "vis": None}
        cache = self._cache
        img = cache["img"]
        lighting = self.image.lighting(t) if self.image.drift else None
        img_u8 = self._sensor.finish(img, t, lighting, out)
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
            cache["vis"] = edge_visibility(self.params.camera, self._lens is not None, self.image, cache["prims"], rank,
                                           cache["legs"])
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
            L[m, :nv] = polygon_sides(px)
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
