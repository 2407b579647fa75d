"""The calibration's solver (two robust least-squares stages over the gauge-free coordinates), the
residual statistics of a model against data, and the calibrated parameter file."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..params import Par4Params, params_to_dict
from .gauge import to_gauge
from .observations import Observations, check_data
from .parameters import ANGLES, IDX, K1, NAMES, NP, SCALE, CalibrationError, params_from_vector
from .problem import Identifiability, Problem


@dataclass
class Solution:
    """The outcome of :func:`solve`."""

    v: np.ndarray  # full vector
    v0: np.ndarray  # the start model
    params: Par4Params
    ident: Identifiability
    std: dict[str, float]  # name -> standard deviation [m, rad, or k1 units] of the estimated ones
    rms_before: float  # [px], every point under the start model
    rms_after: float  # [px], the points used, under the solution
    residual_before: np.ndarray  # (N,) every point
    residual_after: np.ndarray  # (N,) every point (dropped edges included)
    iterations: int
    seconds: float
    cost: float
    status: str
    fixed: list[str]  # held parameters: unobservable ones and those not estimated
    num_points: int  # used
    num_configs: int
    rejected: list = field(default_factory=list)  # [configuration, leg, edge] (1-based) of the edges dropped
    used: np.ndarray | None = None  # (N,) bool: the points used in the final fit

    def report(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {
            "configurations": self.num_configs, "points": self.num_points,
            "rms_before_px": self.rms_before, "rms_after_px": self.rms_after,
            "iterations": self.iterations, "seconds": self.seconds, "status": self.status,
            "rejected_edges_config_leg_edge": self.rejected,
            "estimated": [NAMES[k] for k in self.ident.free],
            "held": self.fixed,
            "unobservable": self.ident.unobservable,
            "singular_values": [float(s) for s in self.ident.singular_values],
            "condition_number": self.ident.condition,
            "std": {k: _file_units(k, v) for k, v in self.std.items()},
        }


def _file_units(name: str, value: float) -> float:
    k = IDX[name]
    if k in ANGLES:
        return math.degrees(value)
    return value if k == K1 else value * 1e3  # mm


def _rms(r: np.ndarray) -> float:
    return float(np.sqrt(np.mean(r * r))) if len(r) else math.nan


def _fit(prob: Problem, v_start: np.ndarray, free: list[int], Nb: np.ndarray, loss: str, f_scale: float,
         max_iterations: int, log: Callable[[str], None] | None, stage: str) -> tuple[np.ndarray, int, Any]:
    """One least_squares run over the gauge-free coordinates xi: v[free] = v_start[free] + S (Nb xi)."""
    from scipy.optimize import least_squares

    Sf = SCALE[free]
    n_res = len(prob.obs.points)

    def full(xi: np.ndarray) -> np.ndarray:
        v = v_start.copy()
        v[free] += Sf * (Nb @ xi)
        return v

    state = {"it": 0}

    def fun(xi: np.ndarray) -> np.ndarray:
        try:
            return prob.residual(full(xi))
        except CalibrationError:
            return np.full(n_res, 1e3)  # a trial step too far: large residual, the trust region shrinks

    def jac(xi: np.ndarray) -> np.ndarray:
        v = full(xi)
        J = prob.jacobian(v, free)
        state["it"] += 1
        if log:
            r = prob.residual(v, update=False)
            log(f"  {stage} iteration {state['it']}: cost {0.5 * float(r @ r):.6g} px^2, RMS {_rms(r):.4f} px")
        return (J * Sf) @ Nb

    res = least_squares(fun, np.zeros(Nb.shape[1]), jac=jac, method="trf", loss=loss, f_scale=f_scale,
                        x_scale=1.0, max_nfev=max_iterations, xtol=1e-12, ftol=1e-12, gtol=1e-12)
    return full(res.x), state["it"], res


def edge_rms(obs: Observations, r: np.ndarray) -> dict[tuple[int, int, int], float]:
    """RMS residual [px] of each observed edge: (configuration, leg, edge) -> RMS."""
    key = (obs.config * 4 + obs.leg) * 2 + obs.edge
    ss = np.bincount(key, weights=r * r)
    n = np.bincount(key)
    return {(int(k) // 8, (int(k) // 2) % 4, int(k) % 2): float(math.sqrt(ss[k] / n[k])) for k in np.flatnonzero(n)}


def solve(obs: Observations, model: Par4Params, estimate_k1: bool = False, fixed: tuple[str, ...] = (),
          loss: str = "huber", f_scale: float = 1.0, log: Callable[[str], None] | None = None,
          min_configs: int = 8, max_iterations: int = 100, reject_px: float = 1.0) -> Solution:
    """Estimate the observable parameters by ``scipy.optimize.least_squares`` (trust-region
    reflective) from ``model`` (module docstring), in two stages: (1) Cauchy loss with a 1 px scale
    over all points, which lets an edge the tracker took on the wrong bar (leg i2 beside i1: it
    happens when the model's prediction is a leg width off) sit at its 20-30 px instead of pulling
    the solution; (2) edges whose RMS residual after (1) exceeds ``reject_px`` are dropped (reported)
    and the rest are fitted again with ``loss`` (default Huber) and ``f_scale`` [px].

    Raises CalibrationError (data unusable: :func:`check_data`, or a model that cannot close)."""
    t0 = time.perf_counter()
    check_data(obs, min_configs=min_configs)
    prob = Problem(obs, model, estimate_k1=estimate_k1, fixed=fixed)
    v0 = prob.v0.copy()
    r0 = prob.residual(v0)
    if log:
        log(f"{obs.num_configs} configurations, {len(r0)} edge points; residual before: {_rms(r0):.3f} px RMS")
    ident = prob.identify(v0, log)
    if log:
        log(f"  {len(ident.free)} parameters free, {ident.basis.shape[1]} gauge-free combinations estimated; "
            f"condition number {ident.condition:.3g}")
    free, Nb = ident.free, ident.basis
    v1, it1, res = _fit(prob, v0, free, Nb, "cauchy", 1.0, max_iterations, log, "stage 1 (Cauchy)")
    r1 = prob.residual(v1)
    per_edge = edge_rms(obs, r1)
    rejected = sorted(k for k, v in per_edge.items() if v > reject_px)
    used = obs
    it2 = 0
    v = v1
    keep = np.ones(len(r0), dtype=bool)
    if rejected:
        bad = {(c * 4 + i) * 2 + j for c, i, j in rejected}
        keep = ~np.isin((obs.config * 4 + obs.leg) * 2 + obs.edge, list(bad))
        if log:
            log(f"  {len(rejected)} edges over {reject_px:g} px RMS dropped (configuration, leg, edge): "
                + ", ".join(f"({c + 1}, {i + 1}, {j + 1})" for c, i, j in rejected))
        used = Observations(obs.q_read, obs.points[keep], obs.config[keep], obs.leg[keep], obs.edge[keep],
                            obs.X_true, obs.meta)
        try:
            check_data(used, min_configs=min_configs)
        except CalibrationError as exc:
            raise CalibrationError(f"after dropping {len(rejected)} edges off by more than {reject_px:g} px: {exc}") \
                from None
    prob2 = Problem(used, model, estimate_k1=estimate_k1, fixed=fixed)
    prob2._X = prob._X.copy()
    if loss != "cauchy" or rejected:
        v, it2, res = _fit(prob2, v1, free, Nb, loss, f_scale, max_iterations, log, f"stage 2 ({loss})")
    # The linear gauge constraints hold P_i and b_i; the convention is stated on P_i1 and b_i1, which also
    # move with alpha_i: one exact change of frame (no image, no reading changes) puts the result in it.
    v = to_gauge(v, v0)
    r_used = prob2.residual(v)
    r_all = prob.residual(v)
    # Identifiability and standard deviations at the solution, from the points used
    Sf = SCALE[free]
    J = (prob2.jacobian(v, free) * Sf) @ Nb
    _, s, Vt = np.linalg.svd(J, full_matrices=False)
    dof = max(1, len(r_used) - J.shape[1])
    sigma2 = float(r_used @ r_used) / dof
    cov_xi = (Vt.T / (s * s)) @ Vt * sigma2
    T = Nb * Sf[:, None]  # d v[free] / d xi
    cov = T @ cov_xi @ T.T
    std = {NAMES[k]: float(math.sqrt(max(0.0, cov[j, j]))) for j, k in enumerate(free)}
    ident = Identifiability(free=free, basis=Nb, singular_values=s, unobservable=ident.unobservable,
                            condition=float(s[0] / s[-1]))
    params = params_from_vector(model, v)
    fixed_names = [NAMES[k] for k in range(NP) if k not in free]
    out = Solution(v=v, v0=v0, params=params, ident=ident, std=std, rms_before=_rms(r0), rms_after=_rms(r_used),
                   residual_before=r0, residual_after=r_all, iterations=it1 + it2,
                   seconds=time.perf_counter() - t0, cost=float(res.cost), status=str(res.message),
                   fixed=fixed_names, num_points=int(keep.sum()), num_configs=obs.num_configs,
                   rejected=[[c + 1, i + 1, j + 1] for c, i, j in rejected], used=keep)
    if log:
        log(f"residual after: {out.rms_after:.4f} px RMS over the points used ({out.iterations} iterations, "
            f"{out.seconds:.1f} s)")
    return out


def outlier_edges(obs: Observations, params: Par4Params, reject_px: float = 1.0) -> np.ndarray:
    """(N,) bool: points of the edges whose RMS residual under ``params`` exceeds ``reject_px`` (the
    rule of :func:`solve`: under a calibrated model these are edges tracked on the wrong bar)."""
    prob = Problem(obs, params)
    r = prob.residual(prob.v0)
    bad = [(c * 4 + i) * 2 + j for (c, i, j), v in edge_rms(obs, r).items() if v > reject_px]
    return np.isin((obs.config * 4 + obs.leg) * 2 + obs.edge, bad)


def residual_stats(obs: Observations, params: Par4Params, exclude: np.ndarray | None = None) -> dict[str, Any]:
    """Residuals of the observations under ``params``: RMS over points [px], and per edge the RMS
    over its segment of the distance between the line fitted to its points and the predicted line
    (the line error, what the tracker's own accuracy is measured in). ``exclude`` (N,) bool: points
    left out (e.g. :func:`outlier_edges` of the calibrated model, for before and after alike)."""
    if exclude is not None and exclude.any():
        keep = ~exclude
        obs = Observations(obs.q_read, obs.points[keep], obs.config[keep], obs.leg[keep], obs.edge[keep],
                           obs.X_true, obs.meta)
    prob = Problem(obs, params)
    v = prob.v0
    r = prob.residual(v)
    n, _ = prob.normals(v[None])
    x = prob.points_undistorted(v[K1])
    o = obs
    line_err = []
    per_config = np.zeros(obs.num_configs)
    cnt = np.zeros(obs.num_configs)
    np.add.at(per_config, o.config, r * r)
    np.add.at(cnt, o.config, 1)
    key = o.config * 8 + o.leg * 2 + o.edge
    for kk in np.unique(key):
        sel = key == kk
        if sel.sum() < 2:
            continue
        # distance along the edge's points, fitted by a straight line in the point's position
        d = r[sel]
        pts = x[sel, :2] * np.array([prob.fx, prob.fy])
        centre = pts.mean(axis=0)
        _, _, vt = np.linalg.svd(pts - centre, full_matrices=False)
        t = (pts - centre) @ vt[0]
        A = np.stack((np.ones_like(t), t), axis=1)
        coef, *_ = np.linalg.lstsq(A, d, rcond=None)
        t0, t1 = t.min(), t.max()
        d0, d1 = coef[0] + coef[1] * t0, coef[0] + coef[1] * t1
        line_err.append(math.sqrt((d0 * d0 + d0 * d1 + d1 * d1) / 3.0))
    le = np.array(line_err)
    return {"point_rms_px": _rms(r), "line_rms_px": float(np.sqrt(np.mean(le * le))) if len(le) else math.nan,
            "line_max_px": float(le.max()) if len(le) else math.nan,
            "per_config_rms_px": np.sqrt(per_config / np.maximum(cnt, 1)).tolist(), "residuals": r}



def calibration_header(sol: Solution, data_file: str, model_file: str) -> str:
    """The comment block that opens a calibrated parameter file: how it was made."""
    held = ", ".join(sol.fixed) or "none"
    unobs = ", ".join(u["fixed"] for u in sol.ident.unobservable) or "none"
    return "\n".join([
        "# Par4 model calibrated from leg edges by `par4 calibrate solve` (par4_description.calibration).",
        f"# Data: {data_file} ({sol.num_configs} configurations, {sol.num_points} edge points);",
        f"# start model: {model_file}.",
        "# Least squares on the image distance [px] of the detected edge points to the predicted silhouette",
        f"# lines (scipy least_squares, trf; Cauchy, then edges over 1 px dropped ({len(sol.rejected)}), then Huber):",
        f"# RMS {sol.rms_before:.4f} px before, {sol.rms_after:.4f} px after,",
        f"# {sol.iterations} iterations, {sol.seconds:.1f} s; condition number {sol.ident.condition:.3g}.",
        "# Gauge: F_b and C4 placed so that the centroid and mean azimuth of the observed legs' motor points and",
        "# the centroid of their nacelle points are those of the start model.",
        f"# Held at the start model's values: {held}",
        f"#   of which not observable from the edges (reported, not estimated): {unobs}.",
        f"# Made {time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}.",
        "",
    ])


def write_calibrated(path: str | Path, sol: Solution, header: str) -> Path:
    """Write the calibrated parameters as a parameter file under ``header`` (load_params reads it)."""
    import yaml

    p = Path(path)
    body = yaml.safe_dump(params_to_dict(sol.params), sort_keys=False, default_flow_style=None, width=120)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(header + body, encoding="utf-8")
    tmp.replace(p)
    return p
