"""The camera sensor's stage of a rendered frame: blur, illumination and noise (numpy, OpenCV; no ROS).

The renderer composites the scene into a uint8 image; :class:`Sensor` then applies, in this order,
an optional Gaussian blur (optics), gain and offset (illumination, optionally flickering with t,
times the lighting drift of the image options), Gaussian noise (sensor) and the rounding to uint8.

Noise is Gaussian with the configured sigma but not drawn per frame: a pool of 2 H W + 4096 standard
normal samples is drawn once from the seed, and each frame takes the H x W window of it at an offset
drawn from the same seeded generator, so a renderer with a given seed produces the same sequence of
images. With the default illumination the pool is scaled by sigma once (per sigma value) and added
to the composite in one OpenCV pass that rounds and saturates to uint8. Blur is a separable
Gaussian (OpenCV, kernel radius 4 sigma) from the uint8 composite to float32, before the noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["RenderOptions", "Sensor"]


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


class Sensor:
    """Blur, illumination and noise of ``options`` on (height, width) uint8 composites.

    ``options`` is read at every frame (a caller may change its fields between frames); the noise
    sequence restarts from ``options.seed`` at :meth:`reset`.
    """

    def __init__(self, options: RenderOptions, width: int, height: int) -> None:
        self.options = options
        self.width, self.height = width, height
        self.reset()

    def reset(self) -> None:
        """Restart the noise sequence from ``options.seed``."""
        self._rng = np.random.default_rng(self.options.seed)
        self._pool: np.ndarray | None = None
        self._scaled_pool: np.ndarray | None = None
        self._noise_scale: float | None = None
        self._blur_kernel: tuple[float, np.ndarray] | None = None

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

    def finish(self, img: np.ndarray, t: float, lighting: tuple[float, float] | None = None,
               out: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
        """Blur, illumination and noise on the uint8 composite ``img`` at time t [s], into ``out`` if
        given; ``lighting``: (gain factor, offset) of the lighting drift, None: none. With nothing to do ``img``
        itself is returned."""
        o = self.options
        gain = o.gain * (1.0 + o.flicker_amplitude * math.sin(2.0 * math.pi * t / o.flicker_period))
        offset = o.offset
        if lighting is not None:
            gain, offset = gain * lighting[0], offset + lighting[1]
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
            f = cv2.scaleAdd(self._noise_window(self._noise_pool()), o.noise_sigma / gain, f)  # output grey levels
        if o.noise_sigma > 0.0 or offset < 0.0:
            np.maximum(f, -offset / gain, out=f)  # no negative grey level (convertScaleAbs takes |.|)
        if out is None:
            return cv2.convertScaleAbs(f, alpha=gain, beta=offset)  # rounds and saturates to uint8
        cv2.convertScaleAbs(f, dst=out, alpha=gain, beta=offset)
        return out
