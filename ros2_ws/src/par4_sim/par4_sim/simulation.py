"""The simulated Par4: true joint state, limits, integration, FGM truth, command timing (no ROS).

:class:`Simulation` holds the true state (q, qdot, X) and advances it: the active joint-velocity
command (after an optional latency, dropped after a timeout; one beyond the velocity limit is
refused, not scaled: zero velocity, counted; a stamped one older than its bound is refused the same
way, and one accepted acts only until its stamp plus that bound, :meth:`Simulation.command_stamped`)
is kept within the velocity limit (lowered at run time), the change of velocity to the
acceleration limit (both by a common factor, so the direction of the joint motion is kept), q is
integrated (``q += qdot dt``), clamped to the joint limits (the
joint stops there), and the pose follows from the FGM warm-started at the previous pose. A q the
FGM cannot solve is refused: the robot stops at the last valid state (status FGM_FAILED).

:class:`Lockstep` keeps the frame bookkeeping of the lockstep protocol (docs/architecture.md):
frame k has stamp t_0 + k / camera_rate (integer nanoseconds) and waits for the servo status with
that stamp. Times here are seconds of simulation time unless named ``*_ns``.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from par4_description.geometry import FGMNotConvergedError, UnreachablePoseError, fgm, igm, motor_points
from par4_description.params import Par4Params

from .sim_kernels import arm_ends, closure_newton

__all__ = ["SimStatus", "STATUS_TEXT", "SimConfig", "Simulation", "Lockstep", "validate_command", "StepInfo"]


class SimStatus(IntEnum):
    """What the simulated robot is doing (why it may not follow the command)."""

    MOVING = 0  # following the command (possibly scaled to the limits)
    HOLD_NO_COMMAND = 1  # no command yet, or the last one is older than the timeout
    HOLD_BAD_COMMAND = 2  # the last command was refused (wrong length, NaN, inf)
    JOINT_LIMIT = 3  # a joint reached its limit and stopped there
    FGM_FAILED = 4  # the commanded q has no forward-geometric solution: stopped at the last valid state
    HOLD_STALE_COMMAND = 5  # the last command's stamp (its image) is older than the command age bound


STATUS_TEXT = {
    SimStatus.MOVING: "following the command",
    SimStatus.HOLD_NO_COMMAND: "holding: no recent command",
    SimStatus.HOLD_BAD_COMMAND: "holding: last command refused",
    SimStatus.JOINT_LIMIT: "a joint is at its limit",
    SimStatus.FGM_FAILED: "stopped: the FGM has no solution for the commanded joints",
    SimStatus.HOLD_STALE_COMMAND: "holding: the last command's stamp is older than max_command_age",
}


@dataclass
class SimConfig:
    """Limits and timing of the simulated robot.

    velocity_limit [rad/s] and acceleration_limit [rad/s^2]: largest |qdot_i| and |qddot_i|;
    command_timeout [s]: a command older than this is replaced by zero velocity (inf: never);
    command_latency [s]: a command acts this long after it was received; encoder_noise [rad]:
    standard deviation of the noise on the measured joint positions; seed: its generator (None:
    not reproducible); max_step [s]: longest integration step of :meth:`Simulation.advance_to`.
    """

    velocity_limit: float = 2.0
    acceleration_limit: float = 50.0
    command_timeout: float = 0.1
    command_latency: float = 0.0
    encoder_noise: float = 0.0
    seed: int | None = 0
    max_step: float = 0.002

    def validate(self) -> None:
        """Raise ValueError naming the first invalid field."""
        ok = {
            "velocity_limit": self.velocity_limit > 0.0 and math.isfinite(self.velocity_limit),
            "acceleration_limit": self.acceleration_limit > 0.0,  # inf allowed: no limit
            "command_timeout": self.command_timeout > 0.0,
            "command_latency": 0.0 <= self.command_latency < math.inf,
            "encoder_noise": 0.0 <= self.encoder_noise < math.inf,
            "max_step": 0.0 < self.max_step < math.inf,
        }
        for name, good in ok.items():
            if not good:
                raise ValueError(f"SimConfig.{name}: invalid value {getattr(self, name)!r}")


@dataclass
class StepInfo:
    """Outcome of one integration step: status, reason text, and the joints clamped at a limit."""

    status: SimStatus
    reason: str
    clamped: np.ndarray  # (4,) bool


def validate_command(values: Sequence[float] | np.ndarray, limit: float = math.inf) -> tuple[np.ndarray | None, str]:
    """A joint-velocity command as ndarray(4) [rad/s], or (None, reason) when it must be refused:
    not 4 finite numbers, or beyond the velocity ``limit`` [rad/s] (refused, not scaled: a command
    the robot cannot follow says the commander is wrong; 1e-9 relative allowed for rounding)."""
    try:
        v = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        return None, f"not numbers ({exc})"
    if v.shape != (4,):
        return None, f"expected 4 joint velocities, got {v.size}"
    if not np.all(np.isfinite(v)):
        bad = [f"q{i + 1}={v[i]}" for i in range(4) if not math.isfinite(v[i])]
        return None, "non-finite joint velocity: " + ", ".join(bad)
    over = [f"q{i + 1}={v[i]:g}" for i in range(4) if abs(v[i]) > limit * (1.0 + 1e-9)]
    if over:
        return None, f"beyond the velocity limit {limit:g} rad/s: " + ", ".join(over)
    return v, ""


class Simulation:
    """The true state of the simulated robot (see the module docstring).

    params: the simulated robot (the world); X0 (4,): initial pose (x, y, z [m], theta [rad]);
    config: limits and timing. ``q`` is the true joint state; :meth:`measured_q` what the encoders read.
    Raises ValueError if X0 is unreachable or its joints are outside the limits.
    """

    def __init__(self, params: Par4Params, X0: np.ndarray, config: SimConfig | None = None) -> None:
        self.params = params
        self.robot = params.robot
        self.config = config if config is not None else SimConfig()
        self.config.validate()
        X0 = np.asarray(X0, dtype=float)
        if X0.shape != (4,) or not np.all(np.isfinite(X0)):
            raise ValueError(f"initial pose: expected 4 finite values, got {X0.tolist()}")
        try:
            q0 = igm(self.robot, X0)
        except UnreachablePoseError as exc:
            raise ValueError(f"initial pose {X0.tolist()} is unreachable ({exc})") from None
        self.q_min, self.q_max = (float(v) for v in params.joint_limits)
        if np.any(q0 < self.q_min) or np.any(q0 > self.q_max):
            raise ValueError(
                f"initial pose {X0.tolist()}: joints {np.degrees(q0).round(3).tolist()} deg outside the limits "
                f"[{math.degrees(self.q_min):.3f}, {math.degrees(self.q_max):.3f}] deg"
            )
        self.t = 0.0
        self.q = q0
        self.qdot = np.zeros(4)
        self.X = X0.copy()
        self.status = SimStatus.HOLD_NO_COMMAND
        self.reason = STATUS_TEXT[self.status]
        # Commands as (t_effective, qdot, status, t_until): MOVING for a valid command, else the hold
        # reason; t_until: when its stamp gets too old (inf for a command without a stamp).
        self._queue: deque[tuple[float, np.ndarray, SimStatus, float]] = deque()
        self._active: tuple[float, np.ndarray, SimStatus, float] | None = None
        self._rng = np.random.default_rng(self.config.seed)
        r = self.robot
        self._P = motor_points(r)
        self._ca, self._sa = np.cos(r.alpha), np.sin(r.alpha)
        self._arm = np.asarray(r.arm_lengths, dtype=float)
        self._b = np.asarray(r.b, dtype=float)
        self._eps_h = np.asarray(r.eps, dtype=float) * r.nacelle_rod
        self._L, self._L2, self._inv_2L = r.forearm_lengths, r.forearm_lengths**2, 0.5 / r.forearm_lengths
        self.steps = 0
        self.refused = 0
        self.refused_stale = 0  # stamped commands refused as too old (or stamped ahead of the clock)
        self._fgm(q0)  # loads (or compiles) the kernel now, not at the first step

    # -- commands -----------------------------------------------------------------------------
    def command(self, values: Sequence[float] | np.ndarray | None, t: float | None = None,
                until: float = math.inf) -> tuple[bool, str]:
        """Receive a joint-velocity command at time t (default: now), to act at most until ``until``.
        -> (accepted, reason).

        A refused command (None, wrong length, NaN, inf, beyond velocity_limit) replaces the active
        command by zero velocity at once (the robot holds until a valid command arrives); ``refused``
        counts them.
        """
        t = self.t if t is None else float(t)
        v, reason = (None, "malformed") if values is None else validate_command(values, self.config.velocity_limit)
        if v is None:
            self.refused += 1
            self.hold(t, SimStatus.HOLD_BAD_COMMAND)
            return False, reason
        self._queue.append((t + self.config.command_latency, v, SimStatus.MOVING, float(until)))
        return True, ""

    def command_stamped(self, values: Sequence[float] | np.ndarray | None, t: float, stamp: float,
                        max_age: float) -> tuple[bool, str]:
        """A command received at time t whose data is of time ``stamp`` (the image it answers; same
        clock) -> (accepted, reason). It is refused (zero velocity at once, counted in
        ``refused_stale``) when ``stamp`` is more than ``max_age`` before t, or more than that after
        it (clocks that disagree); accepted, it acts at most until ``stamp + max_age``, so the robot
        never moves on data older than ``max_age``."""
        age = float(t) - float(stamp)
        if not abs(age) <= max_age:
            self.refused_stale += 1
            self.hold(t, SimStatus.HOLD_STALE_COMMAND)
            what = "old" if age > 0.0 else "ahead of the clock"
            return False, f"stamp {abs(age) * 1e3:.1f} ms {what} (max_command_age {max_age * 1e3:g} ms)"
        return self.command(values, t, until=float(stamp) + max_age)

    def hold(self, t: float | None = None, why: SimStatus = SimStatus.HOLD_NO_COMMAND) -> None:
        """Replace the active and pending commands by zero velocity from time t (default: now)."""
        self._queue.clear()
        self._active = (self.t if t is None else float(t), np.zeros(4), why, math.inf)

    def _expiry(self) -> float:
        """When the active valid command stops acting: command_timeout after it took effect, or
        earlier when its stamp gets too old."""
        assert self._active is not None
        return min(self._active[0] + self.config.command_timeout, self._active[3])

    def _command_at(self, t: float) -> tuple[np.ndarray, SimStatus]:
        """The command acting at time t and the hold status if it is not a fresh valid one."""
        while self._queue and self._queue[0][0] <= t + 1e-12:
            self._active = self._queue.popleft()
        if self._active is None:
            return np.zeros(4), SimStatus.HOLD_NO_COMMAND
        t_eff, v, status, until = self._active
        if status != SimStatus.MOVING:
            return v, status
        if t >= until - 1e-12 and until < t_eff + self.config.command_timeout:
            return np.zeros(4), SimStatus.HOLD_STALE_COMMAND
        if t - t_eff >= self.config.command_timeout:
            return np.zeros(4), SimStatus.HOLD_NO_COMMAND
        return v, SimStatus.MOVING

    # -- integration --------------------------------------------------------------------------
    def _integrate(self, q: np.ndarray, qdot: np.ndarray, t: float, dt: float):
        """One step of the joints only: -> (q, qdot, status, clamped) after dt, command at time t."""
        cfg = self.config
        target, status = self._command_at(t)
        peak = float(np.max(np.abs(target)))
        if peak > cfg.velocity_limit:
            target = target * (cfg.velocity_limit / peak)
        change = target - qdot
        peak = float(np.max(np.abs(change)))
        if peak > cfg.acceleration_limit * dt:
            change = change * (cfg.acceleration_limit * dt / peak)
        qdot = qdot + change
        q_new = q + qdot * dt
        clamped = (q_new < self.q_min) | (q_new > self.q_max)
        if np.any(clamped):
            q_new = np.clip(q_new, self.q_min, self.q_max)
            qdot = np.where(clamped, 0.0, qdot)
            if status == SimStatus.MOVING:
                status = SimStatus.JOINT_LIMIT
        return q_new, qdot, status, clamped

    def _commit(self, q_new, qdot, status, clamped, t_new: float, steps: int) -> StepInfo:
        """Solve the FGM at q_new (warm start at the current pose) and take the new state, or stop."""
        self.steps += steps
        try:
            X_new = self._fgm(q_new)
        except (FGMNotConvergedError, ValueError) as exc:
            self.qdot = np.zeros(4)
            self.t = t_new
            self.status = SimStatus.FGM_FAILED
            self.reason = (
                f"{STATUS_TEXT[SimStatus.FGM_FAILED]} q = {np.degrees(q_new).round(4).tolist()} deg ({exc}); "
                f"holding at q = {np.degrees(self.q).round(4).tolist()} deg"
            )
            return StepInfo(self.status, self.reason, clamped)
        reason = STATUS_TEXT[status]
        if status == SimStatus.JOINT_LIMIT:
            reason += ": " + ", ".join(f"q{i + 1}" for i in np.flatnonzero(clamped))
        self.q, self.qdot, self.X, self.t = q_new, qdot, X_new, t_new
        self.status, self.reason = status, reason
        return StepInfo(status, reason, clamped)

    def _fgm(self, q: np.ndarray) -> np.ndarray:
        """Forward geometric model at q, warm-started at the current pose.

        A few Newton steps on the closure residual of :func:`par4_description.geometry.fgm` (the
        same equations, without its per-iteration checks; compiled: :func:`par4_sim.sim_kernels.closure_newton`),
        accepted when they converge to 1e-12 m with a small pose change; otherwise the library's
        checked ``fgm`` decides (and raises with
        the reason when there is no solution in this assembly and working mode).
        """
        try:
            X, converged = closure_newton(self.X, self._arm_ends(q), self._b, self._eps_h, self._L, self._L2,
                                          self._inv_2L, 6)
        except np.linalg.LinAlgError:
            converged = False
        if converged and float(np.max(np.abs(X - self.X))) < 0.05 and abs(X[3]) < 0.5 * math.pi:
            return X
        return fgm(self.robot, q, self.X)

    def _arm_ends(self, q: np.ndarray) -> np.ndarray:
        """A_i = P_i + l_i x_pi(q_i) in F_b (seed eq. 5): (4,) -> (4, 3)."""
        return arm_ends(np.cos(q), np.sin(q), self._P, self._arm, self._ca, self._sa)  # compiled (sim_kernels)

    def step(self, dt: float) -> StepInfo:
        """Advance by dt [s] (> 0) with the command acting at the start of the step."""
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"step: dt must be > 0 and finite, got {dt!r}")
        q, qdot, status, clamped = self._integrate(self.q, self.qdot, self.t, dt)
        return self._commit(q, qdot, status, clamped, self.t + dt, 1)

    def advance_to(self, t: float) -> StepInfo | None:
        """Integrate the joints up to time t, then solve the FGM once; None if t <= now.

        The joints are integrated in steps of at most ``config.max_step``, split where a queued
        command starts acting or the active one times out (so each acts exactly from its time).
        If the FGM has no solution at the end, the robot stops at the state it had before.
        """
        t = float(t)
        if not t - self.t > 1e-12:
            return None
        q, qdot, tc = self.q, self.qdot, self.t
        status, clamped, n = SimStatus.MOVING, np.zeros(4, dtype=bool), 0
        while t - tc > 1e-12:
            self._command_at(tc)  # activate what is due
            end = min(t, tc + self.config.max_step)
            if self._queue:
                end = min(end, max(self._queue[0][0], tc + 1e-9))
            if self._active is not None and self._active[2] == SimStatus.MOVING:
                expiry = self._expiry()
                if expiry > tc + 1e-9:
                    end = min(end, expiry)
            q, qdot, status, c = self._integrate(q, qdot, tc, end - tc)
            clamped |= c
            tc, n = end, n + 1
        return self._commit(q, qdot, status, clamped, t, n)

    # -- measurements -------------------------------------------------------------------------
    def measured_q(self) -> np.ndarray:
        """Encoder reading: q - dq (the parameters' joint_offsets, ``Par4Params.encoders_from_joints``)
        plus Gaussian noise of ``config.encoder_noise`` [rad] (a new draw per call)."""
        q = self.params.encoders_from_joints(self.q)
        if self.config.encoder_noise > 0.0:
            return q + self._rng.normal(0.0, self.config.encoder_noise, 4)
        return q


class Lockstep:
    """Frame bookkeeping of the lockstep protocol.

    Frame k has stamp ``t0_ns + round(k * 1e9 / camera_rate)``; after publishing frame k the
    simulator waits for the servo status with exactly that stamp. ``substeps`` joint states are
    published per frame period (stamps :meth:`substep_stamp_ns`).
    """

    def __init__(self, camera_rate: float, t0_ns: int, joint_state_rate: float | None = None) -> None:
        if not camera_rate > 0.0:
            raise ValueError(f"camera_rate must be > 0, got {camera_rate!r}")
        self.rate = float(camera_rate)
        self.t0_ns = int(t0_ns)
        js = self.rate if joint_state_rate is None else float(joint_state_rate)
        self.substeps = max(1, round(js / self.rate))
        self.k = 0
        self.answered = False
        self.timeouts = 0
        self.late = 0

    @property
    def period(self) -> float:
        return 1.0 / self.rate

    def stamp_ns(self, k: int | None = None) -> int:
        k = self.k if k is None else k
        return self.t0_ns + round(k * 1e9 / self.rate)

    def substep_stamp_ns(self, m: int, k: int | None = None) -> int:
        """Stamp of joint state m (1..substeps) of the period after frame k (m = substeps: frame k + 1)."""
        k = self.k if k is None else k
        return self.t0_ns + round((k + m / self.substeps) * 1e9 / self.rate)

    def sim_time(self, k: int | None = None) -> float:
        """Simulation time of frame k [s] (from frame 0)."""
        return (self.k if k is None else k) / self.rate

    def accept(self, stamp_ns: int) -> bool:
        """True for the first status answering the current frame; stale or repeated ones are ignored."""
        if stamp_ns == self.stamp_ns() and not self.answered:
            self.answered = True
            return True
        if stamp_ns < self.stamp_ns():
            self.late += 1
        return False

    def next_frame(self) -> int:
        self.k += 1
        self.answered = False
        return self.k
