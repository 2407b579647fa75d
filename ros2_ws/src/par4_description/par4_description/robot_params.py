"""Robot geometry records: the symmetric Par4 (model.md "Frames and nominal geometry") and each leg's
own geometry where it differs (model.md "A world unlike the model"). Loaded by :mod:`.params`."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ._arrays import readonly as _readonly

LEG_KEYS = (
    "motor_point",
    "motor_axis_angle_deg",
    "arm_length",
    "forearm_length",
    "parallelogram_width",
    "nacelle_point",
)
"""Keys of one entry of the optional ``robot.legs`` list (each may be absent: the symmetric value)."""


@dataclass(frozen=True)
class LegParams:
    """One leg's own geometry where it differs from the symmetric robot (None: the symmetric value).

    motor_point: P_i in F_b [m]; motor_axis_angle: alpha_i [rad], the arm turns in the vertical
    plane of (cos alpha_i, sin alpha_i, 0) about z_pi = (-sin alpha_i, cos alpha_i, 0); arm_length
    l_i, forearm_length L_i, parallelogram_width H_i [m]; nacelle_point: b_i in F_b [m], the offset
    of B_i from C1 (legs 1, 2) or C4 (legs 3, 4) (model.md "A world unlike the model").
    """

    motor_point: tuple[float, float, float] | None = None
    motor_axis_angle: float | None = None
    arm_length: float | None = None
    forearm_length: float | None = None
    parallelogram_width: float | None = None
    nacelle_point: tuple[float, float, float] | None = None

    @property
    def is_empty(self) -> bool:
        """True when the leg overrides nothing."""
        return all(getattr(self, f) is None for f in self.__dataclass_fields__)


@dataclass(frozen=True)
class RobotParams:
    """Par4 geometry (model.md "Frames and nominal geometry"; seed Figs. 2-4).

    Lengths in metres, ``motor_angle_offset`` (alpha_1) in radians. The scalar fields describe the
    symmetric robot; ``legs`` (empty, or 4 :class:`LegParams`) overrides them leg by leg. Every
    formula of the library reads the per-leg arrays (``P``, ``alpha``, ``radial``, ``z_p``,
    ``arm_lengths``, ``forearm_lengths``, ``parallelogram_widths``, ``b``), which hold the
    symmetric values where a leg overrides nothing.
    """

    motor_radius: float  # Rb
    motor_angle_offset: float  # alpha_1 [rad]
    arm_length: float  # l
    forearm_length: float  # L
    parallelogram_width: float  # H
    leg_radius: float  # R
    nacelle_rod: float  # h
    nacelle_half_width: float  # w
    nacelle_half_depth: float  # e
    kappa: float  # beta = kappa theta
    legs: tuple[LegParams, ...] = ()  # () or 4 per-leg overrides

    def __post_init__(self) -> None:
        if len(self.legs) not in (0, 4):
            raise ValueError(f"RobotParams.legs: expected 0 or 4 LegParams, got {len(self.legs)}")

    @property
    def symmetric(self) -> bool:
        """True when no leg overrides the symmetric geometry."""
        return all(leg.is_empty for leg in self.legs)

    def _per_leg(self, name: str, symmetric: np.ndarray) -> np.ndarray:
        """The symmetric per-leg array with each leg's ``name`` override put in (read-only)."""
        out = np.array(symmetric, dtype=float)
        for i, leg in enumerate(self.legs):
            v = getattr(leg, name)
            if v is not None:
                out[i] = v
        return _readonly(out)

    @cached_property
    def alpha(self) -> np.ndarray:
        """ndarray(4): motor axis angles alpha_i [rad]; symmetric: alpha_1 + (i-1) pi/2."""
        return self._per_leg("motor_axis_angle", self.motor_angle_offset + np.arange(4) * (np.pi / 2.0))

    @cached_property
    def arm_lengths(self) -> np.ndarray:
        """ndarray(4): arm lengths l_i [m]."""
        return self._per_leg("arm_length", np.full(4, self.arm_length))

    @cached_property
    def forearm_lengths(self) -> np.ndarray:
        """ndarray(4): forearm (leg) lengths L_i [m]."""
        return self._per_leg("forearm_length", np.full(4, self.forearm_length))

    @cached_property
    def parallelogram_widths(self) -> np.ndarray:
        """ndarray(4): parallelogram widths H_i [m]."""
        return self._per_leg("parallelogram_width", np.full(4, self.parallelogram_width))

    @cached_property
    def eps(self) -> np.ndarray:
        """ndarray(4): eps_i = 1 for legs 1, 2 (on the C1 part), 0 for legs 3, 4 (seed eq. 10)."""
        return _readonly(np.array([1.0, 1.0, 0.0, 0.0]))

    @cached_property
    def radial(self) -> np.ndarray:
        """ndarray(4, 3): unit motor directions (cos alpha_i, sin alpha_i, 0) in F_b."""
        a = self.alpha
        return _readonly(np.stack((np.cos(a), np.sin(a), np.zeros(4)), axis=-1))

    @cached_property
    def P(self) -> np.ndarray:
        """ndarray(4, 3): motor points P_i in F_b [m]; symmetric: Rb (cos alpha_i, sin alpha_i, 0)
        with the symmetric alpha_i (a leg's own axis angle does not move its motor point)."""
        a = self.motor_angle_offset + np.arange(4) * (np.pi / 2.0)
        sym = self.motor_radius * np.stack((np.cos(a), np.sin(a), np.zeros(4)), axis=-1)
        return self._per_leg("motor_point", sym)

    @cached_property
    def z_p(self) -> np.ndarray:
        """ndarray(4, 3): motor axes z_pi = (-sin alpha_i, cos alpha_i, 0) in F_b."""
        a = self.alpha
        return _readonly(np.stack((-np.sin(a), np.cos(a), np.zeros(4)), axis=-1))

    @cached_property
    def eps_h(self) -> np.ndarray:
        """ndarray(4): eps_i h [m] (seed eq. 10)."""
        return _readonly(self.eps * self.nacelle_rod)

    @cached_property
    def b(self) -> np.ndarray:
        """ndarray(4, 3): offsets b_i of the fictive ball-joint centres B_i in F_b; symmetric:
        b_1 = (w, e, 0), b_2 = (-w, e, 0), b_3 = (-w, -e, 0), b_4 = (w, -e, 0)."""
        w, e = self.nacelle_half_width, self.nacelle_half_depth
        return self._per_leg("nacelle_point", np.array([[w, e, 0.0], [-w, e, 0.0], [-w, -e, 0.0], [w, -e, 0.0]]))
