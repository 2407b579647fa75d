"""Closed loop with ideal features, no images, no ROS (the one simulation the tests and the benchmark use).

Each cycle k (period dt, like the lockstep protocol): the features are the model's edges at the
true (q_k, X_k) (``model_edges``), the controller answers with qdot_k, the joints integrate
q_{k+1} = q_k + qdot_k dt, and the truth X_{k+1} is the forward geometric model of q_{k+1}
(warm-started at X_k). The FGM belongs to this simulation only: the controller never sees X.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from par4_description import geometry
from par4_description.geometry import FGMNotConvergedError, UnreachablePoseError, igm, wrap_angle
from par4_description.lines import model_edges
from par4_description.params import Par4Params

from .control import Controller
from .status import ServoState

__all__ = ["LoopResult", "run_ideal_loop", "pose_error"]


@dataclass
class LoopResult:
    """Recorded trajectory, one row per control cycle (before integrating that cycle's command).

    t (n,) [s]; X (n, 4) true poses; q (n, 4); qdot (n, 4) commands; twist (n, 4); error_sq (n, 8)
    e_ij^T e_ij (feature space); error_norm (n,) ||e||; error_norm_camera (n,); cond (n,);
    state (n,) ServoState values; outcome: "converged" (the servo declared it), "timeout", "stalled",
    "held: <reason>" (the servo stopped: a halt is final with ideal features) or "failed: <why>"
    (the simulation could not continue); X_final, q_final after the last integration.
    """

    t: np.ndarray
    X: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    twist: np.ndarray
    error_sq: np.ndarray
    error_norm: np.ndarray
    error_norm_camera: np.ndarray
    cond: np.ndarray
    state: np.ndarray
    outcome: str
    X_final: np.ndarray
    q_final: np.ndarray
    reasons: list[str] = field(default_factory=list)


def pose_error(X: np.ndarray, X_goal: np.ndarray) -> tuple[float, float]:
    """(|C4 - C4*| [m], |theta - theta*| [rad])."""
    return float(np.linalg.norm(X[:3] - X_goal[:3])), float(abs(wrap_angle(X[3] - X_goal[3])))


def run_ideal_loop(
    params: Par4Params,
    controller: Controller,
    X0: np.ndarray,
    dt: float,
    duration: float,
    stop_on_converged: bool = True,
    truth: Callable[..., np.ndarray] | None = None,
    q0: np.ndarray | None = None,
    stall_window: float = 0.0,
) -> LoopResult:
    """Run the loop from pose X0 (q0 = igm(X0) unless given) for at most ``duration`` seconds.

    ``truth`` is the FGM used for the simulated robot (default: ``par4_description.geometry.fgm``
    looked up at call time; tests pass the original when they replace it to prove the controller
    never calls it). A leg whose ends leave the image has its two edges marked invalid.
    ``stall_window`` > 0 [s]: stop with outcome "stalled" when ||e_c|| decreased by less than 1 %
    over that window (a local minimum of ||e||: the loop would run to the timeout).
    """
    fgm = truth if truth is not None else geometry.fgm
    robot = params.robot
    X = np.asarray(X0, dtype=float).copy()
    q = igm(robot, X) if q0 is None else np.asarray(q0, dtype=float).copy()
    n = int(math.ceil(duration / dt - 1e-9)) + 1
    rec = {k: [] for k in ("t", "X", "q", "qdot", "twist", "esq", "en", "enc", "cond", "state")}
    outcome = "timeout"
    reasons: list[str] = []
    window = int(round(stall_window / dt)) if stall_window > 0.0 else 0
    for k in range(n):
        try:
            me = model_edges(params, q, X)
        except (ValueError, UnreachablePoseError) as exc:
            outcome = f"failed: edges ({exc})"
            break
        valid = np.repeat(me.visible[:, None], 2, axis=1)
        out = controller.step(me.n_c, me.n_p, valid, q)
        rec["t"].append(k * dt)
        rec["X"].append(X.copy())
        rec["q"].append(q.copy())
        rec["qdot"].append(out.qdot)
        rec["twist"].append(out.twist)
        rec["esq"].append(out.edge_error_sq)
        rec["en"].append(out.error_norm)
        rec["enc"].append(out.error_norm_camera)
        rec["cond"].append(out.cond)
        rec["state"].append(int(out.state))
        if out.reason and (not reasons or reasons[-1] != out.reason):
            reasons.append(out.reason)
        if out.state == ServoState.CONVERGED and stop_on_converged:
            outcome = "converged"
            break
        if out.state in (ServoState.HOLDING, ServoState.FAULT, ServoState.IDLE):
            outcome = f"held: {out.reason}"  # zero command: the same input again, forever
            break
        if window and k >= window and rec["enc"][k] > 0.99 * rec["enc"][k - window]:
            outcome = "stalled"
            break
        if k == n - 1:
            break
        q = q + out.qdot * dt
        try:
            X = fgm(robot, q, X)
        except (FGMNotConvergedError, ValueError) as exc:
            outcome = f"failed: FGM ({exc})"
            break
    if outcome == "timeout" and rec["state"] and rec["state"][-1] == int(ServoState.CONVERGED):
        outcome = "converged"

    def arr(key: str, width: int | None = None) -> np.ndarray:
        a = np.array(rec[key], dtype=float)
        return a.reshape(0, width) if (width and a.size == 0) else a

    return LoopResult(
        t=arr("t"), X=arr("X", 4), q=arr("q", 4), qdot=arr("qdot", 4), twist=arr("twist", 4),
        error_sq=arr("esq", 8), error_norm=arr("en"), error_norm_camera=arr("enc"), cond=arr("cond"),
        state=np.array(rec["state"], dtype=int), outcome=outcome, X_final=X, q_final=q, reasons=reasons,
    )


# --- Measurements on a trajectory (shared by the tests and benchmarks/servo.py) ---------------


@dataclass(frozen=True)
class Decay:
    """Exponential decay of ||e|| over its first 90 % (from ||e_0|| down to 0.1 ||e_0||).

    rate: least-squares slope of -ln ||e|| against t [1/s]; rate_min, rate_max: extremes of the
    per-cycle rate -ln(||e_k+1|| / ||e_k||) / dt over the same cycles; cycles: how many.
    """

    rate: float
    rate_min: float
    rate_max: float
    cycles: int

    def worst_relative_error(self, gain: float) -> float:
        """max |rate - gain| / gain over the fitted and per-cycle rates."""
        return max(abs(r - gain) / gain for r in (self.rate, self.rate_min, self.rate_max))


def decay(result: LoopResult, fraction: float = 0.9) -> Decay | None:
    """:class:`Decay` of ``result.error_norm``; None if ||e|| never fell below (1 - fraction) ||e_0||."""
    en, t = result.error_norm, result.t
    if en.size < 3 or not en[0] > 0.0:
        return None
    below = np.flatnonzero(en <= (1.0 - fraction) * en[0])
    if below.size == 0:
        return None
    k = int(below[0])
    if k < 2:
        return None
    logs = np.log(en[: k + 1])
    dt = float(t[1] - t[0])
    inst = -np.diff(logs) / dt
    slope = -float(np.polyfit(t[: k + 1], logs, 1)[0])
    return Decay(rate=slope, rate_min=float(inst.min()), rate_max=float(inst.max()), cycles=k)


@dataclass(frozen=True)
class LegCoupling:
    """How much legs 3, 4 move in a pure rotation about z_e at C4 (seed Sec. V, Figs. 7 and 9).

    error_ratio: peak e_ij^T e_ij of legs 3, 4 over that of legs 1, 2; qdot_ratio: peak |qdot_3|,
    |qdot_4| over peak |qdot_1|, |qdot_2|; c4_dz, c4_dxy: largest excursion of C4 along the optical
    axis (z) and across it [m] from its start.
    """

    error_ratio: float
    qdot_ratio: float
    c4_dz: float
    c4_dxy: float


def leg_coupling(result: LoopResult) -> LegCoupling:
    esq, qd, X = result.error_sq, np.abs(result.qdot), result.X
    return LegCoupling(
        error_ratio=float(esq[:, 4:].max() / esq[:, :4].max()),
        qdot_ratio=float(qd[:, 2:].max() / qd[:, :2].max()),
        c4_dz=float(np.abs(X[:, 2] - X[0, 2]).max()),
        c4_dxy=float(np.linalg.norm(X[:, :2] - X[0, :2], axis=1).max()),
    )


def random_pairs(params: Par4Params, n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """n (start, goal) pose pairs drawn uniformly in the workspace box (``geometry.random_poses``)."""
    rng = np.random.default_rng(seed)
    starts = geometry.random_poses(params, n, rng)
    goals = geometry.random_poses(params, n, rng)
    return list(zip(starts, goals, strict=True))
