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
    state (n,) ServoState values; outcome: "converged" (the servo declared it), "timeout",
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
) -> LoopResult:
    """Run the loop from pose X0 (q0 = igm(X0) unless given) for at most ``duration`` seconds.

    ``truth`` is the FGM used for the simulated robot (default: ``par4_description.geometry.fgm``
    looked up at call time; tests pass the original when they replace it to prove the controller
    never calls it). A leg whose ends leave the image has its two edges marked invalid.
    """
    fgm = truth if truth is not None else geometry.fgm
    robot = params.robot
    X = np.asarray(X0, dtype=float).copy()
    q = igm(robot, X) if q0 is None else np.asarray(q0, dtype=float).copy()
    n = int(math.ceil(duration / dt - 1e-9)) + 1
    rec = {k: [] for k in ("t", "X", "q", "qdot", "twist", "esq", "en", "enc", "cond", "state")}
    outcome = "timeout"
    reasons: list[str] = []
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
