"""Harder images: the renderer's scene and optics options as one frozen record (numpy, OpenCV; no ROS).

Each option is off by default, and with every option off the renderer draws exactly the image it
draws without this record. The field names are the simulator node's parameter names.

- **shading**, **light_angle**: Lambertian shading across every cylinder. Across a cylinder the
  surface normal goes from the silhouette (perpendicular to the line of sight) to the line of sight
  in the middle; with the light at ``light_angle`` from the line of sight, towards each cylinder's
  edge 2, the grey level is scaled by (1 - s) + s max(0, n . l): darker towards the silhouettes (an
  edge profile that is no longer a step), one edge darker than the other when the light is oblique.
- **background_texture**, **background_texture_scale**: a fixed random texture over the background,
  Gaussian-filtered white noise of standard deviation ``background_texture`` grey levels and feature
  size ``background_texture_scale`` px, drawn from ``texture_seed``.
- **background_gradient**, **background_gradient_angle**: a linear change of the background of
  ``background_gradient`` grey levels across the image, along ``background_gradient_angle`` (0 deg:
  left to right, 90 deg: top to bottom), added to the mild default gradient.
- **motion_blur_exposure**, **motion_blur_samples**: the image is the mean over an exposure of that
  length centred on the frame time, at the robot's joint velocities (``render(..., qdot=...)``),
  of ``motion_blur_samples`` renders at q + qdot s (poses by the forward model).
- **lighting_drift_gain**, **lighting_drift_offset**, **lighting_drift_period**: a slow change of
  the lighting, gain (1 + a sin(2 pi t / T)) and offset b sin(2 pi t / T), on top of
  ``RenderOptions`` gain, offset and flicker.
- **occluder**, **occluder_center**, **occluder_size**, **occluder_angle**, **occluder_grey**: an
  object fixed in front of the camera ("disc": diameter ``occluder_size[0]``; "rect": width and
  height ``occluder_size``, turned by ``occluder_angle``), anti-aliased, drawn over the robot in
  image pixels. The edges it covers lose that part of their visible segment (``RenderResult.visible``).

Gaussian blur (optics) is ``RenderOptions.blur_sigma`` (sim parameter ``blur_sigma``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

import cv2
import numpy as np

__all__ = ["ImageOptions", "OCCLUDERS", "check_image_option", "background_extra", "occluder_distance", "draw_occluder"]

OCCLUDERS = ("none", "disc", "rect")


def _num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _pair(ok: Callable[[float], bool]) -> Callable[[Any], bool]:
    def check(v: Any) -> bool:
        return isinstance(v, (list, tuple)) and len(v) == 2 and all(_num(x) and ok(x) for x in v)

    return check


# field: (check, what a valid value is)
_CHECKS: dict[str, tuple[Callable[[Any], bool], str]] = {
    "shading": (lambda v: _num(v) and 0.0 <= v <= 1.0, "a number in [0, 1]"),
    "light_angle": (lambda v: _num(v) and -90.0 <= v <= 90.0, "an angle in [-90, 90] deg"),
    "background_texture": (lambda v: _num(v) and 0.0 <= v <= 100.0, "a number in [0, 100] grey levels"),
    "background_texture_scale": (lambda v: _num(v) and 0.5 <= v <= 200.0, "a number in [0.5, 200] px"),
    "background_gradient": (lambda v: _num(v) and abs(v) <= 255.0, "a number in [-255, 255] grey levels"),
    "background_gradient_angle": (_num, "a finite angle [deg]"),
    "motion_blur_exposure": (lambda v: _num(v) and 0.0 <= v <= 1.0, "a number in [0, 1] s"),
    "motion_blur_samples": (
        lambda v: isinstance(v, int) and not isinstance(v, bool) and 2 <= v <= 64,
        "an integer in [2, 64]",
    ),
    "lighting_drift_gain": (lambda v: _num(v) and 0.0 <= v < 1.0, "a number in [0, 1)"),
    "lighting_drift_offset": (lambda v: _num(v) and abs(v) <= 255.0, "a number in [-255, 255] grey levels"),
    "lighting_drift_period": (lambda v: _num(v) and v > 0.0, "a finite number > 0 s"),
    "occluder": (lambda v: v in OCCLUDERS, "one of " + ", ".join(OCCLUDERS)),
    "occluder_center": (_pair(lambda x: abs(x) <= 1e5), "two finite numbers [u, v] px"),
    "occluder_size": (_pair(lambda x: 0.5 <= x <= 1e5), "two numbers [width, height] >= 0.5 px"),
    "occluder_angle": (_num, "a finite angle [deg]"),
    "occluder_grey": (lambda v: _num(v) and 0.0 <= v <= 255.0, "a number in [0, 255]"),
    "texture_seed": (lambda v: v is None or (isinstance(v, int) and not isinstance(v, bool) and v >= 0),
                     "an integer >= 0 or None"),  # fmt: skip
}


def check_image_option(name: str, value: Any) -> str | None:
    """None if ``value`` is valid for option ``name``, else why (``must be ...``)."""
    check, what = _CHECKS[name]
    return None if check(value) else f"must be {what}"


@dataclass(frozen=True)
class ImageOptions:
    """Harder-image options (see the module docstring); units: grey levels 0-255, px, deg, s.

    Raises ValueError naming the field on an invalid value.
    """

    shading: float = 0.0
    light_angle: float = 0.0
    background_texture: float = 0.0
    background_texture_scale: float = 6.0
    background_gradient: float = 0.0
    background_gradient_angle: float = 0.0
    motion_blur_exposure: float = 0.0
    motion_blur_samples: int = 8
    lighting_drift_gain: float = 0.0
    lighting_drift_offset: float = 0.0
    lighting_drift_period: float = 60.0
    occluder: str = "none"
    occluder_center: tuple[float, float] = (320.0, 240.0)
    occluder_size: tuple[float, float] = (40.0, 40.0)
    occluder_angle: float = 0.0
    occluder_grey: float = 30.0
    texture_seed: int | None = 0

    def __post_init__(self) -> None:
        for f in fields(self):
            why = check_image_option(f.name, getattr(self, f.name))
            if why is not None:
                raise ValueError(f"ImageOptions.{f.name}: {why} (got {getattr(self, f.name)!r})")
        for name in ("occluder_center", "occluder_size"):  # stored as tuples of floats (hashable)
            object.__setattr__(self, name, tuple(float(x) for x in getattr(self, name)))

    @property
    def drift(self) -> bool:
        return self.lighting_drift_gain != 0.0 or self.lighting_drift_offset != 0.0

    def lighting(self, t: float) -> tuple[float, float]:
        """(gain factor, offset [grey levels]) of the lighting drift at time t [s]."""
        if not self.drift:
            return 1.0, 0.0
        s = math.sin(2.0 * math.pi * t / self.lighting_drift_period)
        return 1.0 + self.lighting_drift_gain * s, self.lighting_drift_offset * s


def background_extra(image: ImageOptions, width: int, height: int) -> np.ndarray | None:
    """(H, W) float64 grey levels the options add to the background, or None when they add nothing."""
    extra = None
    if image.background_gradient != 0.0:
        a = math.radians(image.background_gradient_angle)
        ca, sa = math.cos(a), math.sin(a)
        v, u = np.mgrid[0:height, 0:width].astype(float)
        span = abs(ca) * (width - 1) + abs(sa) * (height - 1)
        extra = image.background_gradient * ((u - 0.5 * (width - 1)) * ca + (v - 0.5 * (height - 1)) * sa) / span
    if image.background_texture > 0.0:
        rng = np.random.default_rng(image.texture_seed)
        white = rng.standard_normal((height, width))
        s = image.background_texture_scale
        tex = cv2.GaussianBlur(white, (0, 0), s, borderType=cv2.BORDER_REFLECT)
        tex *= image.background_texture / max(float(tex.std()), 1e-12)
        extra = tex if extra is None else extra + tex
    return extra


def occluder_distance(image: ImageOptions, uv: np.ndarray) -> np.ndarray:
    """Signed distance [px] of image points (..., 2) to the occluder's outline (negative inside).

    A rectangle's is the largest of the distances to its four sides, the measure the renderer's
    anti-aliasing uses for polygons.
    """
    c = np.asarray(image.occluder_center)
    d = np.asarray(uv, dtype=float) - c
    if image.occluder == "disc":
        return np.hypot(d[..., 0], d[..., 1]) - 0.5 * image.occluder_size[0]
    a = math.radians(image.occluder_angle)
    x = d[..., 0] * math.cos(a) + d[..., 1] * math.sin(a)
    y = -d[..., 0] * math.sin(a) + d[..., 1] * math.cos(a)
    return np.maximum(np.abs(x) - 0.5 * image.occluder_size[0], np.abs(y) - 0.5 * image.occluder_size[1])


def draw_occluder(image: ImageOptions, img: np.ndarray) -> None:
    """The occluder of ``image`` over the uint8 image ``img`` (in place), anti-aliased: coverage
    ``clip(0.5 - d, 0, 1)`` with d :func:`occluder_distance`."""
    height, width = img.shape
    r = 0.5 * math.hypot(*image.occluder_size) + 2.0
    cu, cv = image.occluder_center
    u0, u1 = max(int(math.floor(cu - r)), 0), min(int(math.ceil(cu + r)), width - 1)
    v0, v1 = max(int(math.floor(cv - r)), 0), min(int(math.ceil(cv + r)), height - 1)
    if u0 > u1 or v0 > v1:
        return
    vv, uu = np.mgrid[v0 : v1 + 1, u0 : u1 + 1]
    cov = np.clip(0.5 - occluder_distance(image, np.stack((uu, vv), axis=-1)), 0.0, 1.0).astype(np.float32)
    under = img[v0 : v1 + 1, u0 : u1 + 1].astype(np.float32)
    img[v0 : v1 + 1, u0 : u1 + 1] = (under + cov * (np.float32(image.occluder_grey) - under) + 0.5).astype(np.uint8)
