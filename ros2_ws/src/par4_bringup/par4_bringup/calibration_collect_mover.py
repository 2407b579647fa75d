"""Joint-space mover of the calibration collection (no rclpy): the bounded velocity command that
takes the robot to a configuration of encoder readings, and when it has arrived and held still.

Each call to :meth:`JointMover.step` takes the latest encoder readings ``q`` (4,) [rad] and their
time ``t`` [s] and returns qdot (4,) [rad/s]: the proportional command ``gain (q* - q)``, scaled
as a whole (its direction kept, so the robot moves on the straight line of joint space) so that
no joint goes faster than ``max_velocity`` nor faster than it can stop in the distance left at
``max_acceleration`` (``sqrt(2 a |q* - q|)``), and changed from the previous command by at most
``max_acceleration dt`` per joint. Within ``tolerance`` of the target on every joint the command
is zero; the mover is *still* once the readings have stayed within ``tolerance`` of the target
and within ``still_tolerance`` of each other for ``settle_time`` of reading time. Any reading
outside the tolerance restarts the hold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["MoverSettings", "MoverStep", "JointMover"]


@dataclass(frozen=True)
class MoverSettings:
    """max_velocity [rad/s] per joint (the bound no command exceeds); max_acceleration [rad/s^2];
    gain [1/s]; tolerance [rad]: arrived when every joint is this close; still_tolerance [rad]:
    largest spread of a joint's readings over the hold; settle_time [s]: how long the hold lasts."""

    max_velocity: float = 0.5
    max_acceleration: float = 2.0
    gain: float = 4.0
    tolerance: float = 1e-4
    still_tolerance: float = 2e-5
    settle_time: float = 0.5

    def __post_init__(self) -> None:
        for name in ("max_velocity", "max_acceleration", "gain", "tolerance", "still_tolerance"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"mover {name} must be a positive finite number, got {v}")
        if not (math.isfinite(self.settle_time) and self.settle_time >= 0.0):
            raise ValueError(f"mover settle_time must be >= 0 s, got {self.settle_time}")


@dataclass(frozen=True)
class MoverStep:
    """qdot (4,) [rad/s]; arrived: every joint within the tolerance; still: held for settle_time;
    error (4,): q* - q [rad]."""

    qdot: np.ndarray
    arrived: bool
    still: bool
    error: np.ndarray


class JointMover:
    """Drives to one target of encoder readings at a time (module docstring)."""

    def __init__(self, settings: MoverSettings | None = None) -> None:
        self.settings = settings or MoverSettings()
        self.target: np.ndarray | None = None
        self._last_qdot = np.zeros(4)
        self._last_t: float | None = None
        self._hold_since: float | None = None
        self._hold_lo = self._hold_hi = np.zeros(4)

    def set_target(self, q_target: np.ndarray) -> None:
        """A new target (4,) [rad]; the hold starts again."""
        q = np.asarray(q_target, dtype=float)
        if q.shape != (4,) or not np.isfinite(q).all():
            raise ValueError(f"target must be 4 finite joint readings [rad], got {q_target!r}")
        self.target = q.copy()
        self._hold_since = None

    def stop(self) -> None:
        """Forget the previous command (after zero velocity was sent, e.g. on stale readings): the
        next command ramps from zero and the hold starts again."""
        self._last_qdot = np.zeros(4)
        self._last_t = None
        self._hold_since = None

    def step(self, q: np.ndarray, t: float) -> MoverStep:
        """The command for readings q (4,) [rad] at time t [s]; ValueError on a non-finite reading
        or with no target (the caller then sends zero velocity)."""
        s = self.settings
        q = np.asarray(q, dtype=float)
        if self.target is None:
            raise ValueError("no target")
        if q.shape != (4,) or not np.isfinite(q).all():
            raise ValueError(f"joint readings must be 4 finite values, got {q!r}")
        dt = 0.0 if self._last_t is None else max(0.0, t - self._last_t)
        self._last_t = t
        e = self.target - q
        far = float(np.max(np.abs(e)))
        arrived = far <= s.tolerance
        if arrived:
            qdot = np.zeros(4)
            if self._hold_since is None:
                self._hold_since, self._hold_lo, self._hold_hi = t, q.copy(), q.copy()
            else:
                self._hold_lo, self._hold_hi = np.minimum(self._hold_lo, q), np.maximum(self._hold_hi, q)
                if np.max(self._hold_hi - self._hold_lo) > s.still_tolerance:
                    self._hold_since, self._hold_lo, self._hold_hi = t, q.copy(), q.copy()
        else:
            self._hold_since = None
            v = s.gain * e
            cap = min(s.max_velocity, math.sqrt(2.0 * s.max_acceleration * far))
            peak = float(np.max(np.abs(v)))
            if peak > cap:
                v *= cap / peak
            qdot = v
        dv = s.max_acceleration * dt
        qdot = self._last_qdot + np.clip(qdot - self._last_qdot, -dv, dv)
        qdot = np.clip(qdot, -s.max_velocity, s.max_velocity)
        self._last_qdot = qdot
        still = (arrived and self._hold_since is not None and t - self._hold_since >= s.settle_time
                 and not np.any(qdot))
        return MoverStep(qdot=qdot, arrived=arrived, still=bool(still), error=e)
