"""The report's numbers: decay fit, latencies, frame gaps, pose errors, the summary table (no plotting)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from par4_bag.reader import Bag
from par4_bag.recorder_params import IMAGE_EVERY_KEY
from par4_bag.report_load import STATE_SERVOING, RunData, Series

__all__ = ["decay_window", "fit_decay", "frame_gaps", "late_frames", "latencies", "pose_errors", "summarize",
           "markdown"]


def decay_window(t: np.ndarray, e: np.ndarray, servoing: np.ndarray) -> np.ndarray:
    """The cycles of the exponential phase: SERVOING, from the start until ||e|| first falls to
    max(1 % of its first value, 5 x the final noise floor (median of the last 10 %))."""
    idx = np.flatnonzero(servoing & np.isfinite(e) & (e > 0))
    if idx.size < 3:
        return idx
    floor = float(np.median(e[idx[-max(1, idx.size // 10):]]))
    stop = max(0.01 * float(e[idx[0]]), 5.0 * floor)
    below = np.flatnonzero(e[idx] <= stop)
    return idx[: below[0] + 1] if below.size else idx


def fit_decay(t: np.ndarray, e: np.ndarray) -> tuple[float, float] | None:
    """Least-squares fit of log e = a - rate t; returns (rate [1/s], log-residual RMS) or None."""
    ok = np.isfinite(e) & (e > 0)
    if ok.sum() < 3:
        return None
    tt, le = t[ok], np.log(e[ok])
    A = np.column_stack([np.ones_like(tt), -tt])
    coef, *_ = np.linalg.lstsq(A, le, rcond=None)
    resid = le - A @ coef
    return float(coef[1]), float(np.sqrt(np.mean(resid**2)))


def frame_gaps(stamps: np.ndarray) -> tuple[np.ndarray, float, int]:
    """(dt [s] between sorted stamps, nominal period [s] = median dt, missing frames).

    Missing: the frames a periodic stream of that period would have between the first and the last
    stamp, minus the stamps there are. A frame that comes late and the next one early is not a
    missing frame (see :func:`late_frames`).
    """
    if stamps.size < 2:
        return np.zeros(0), 0.0, 0
    st = np.sort(stamps)
    dt = np.diff(st) / 1e9
    period = float(np.median(dt))
    if period <= 0:
        return dt, period, 0
    expected = int(round((st[-1] - st[0]) / 1e9 / period)) + 1
    return dt, period, max(expected - int(st.size), 0)


def late_frames(dt: np.ndarray, period: float) -> int:
    """Stamp gaps longer than 1.5 periods (a frame late, or missing)."""
    return int(np.sum(dt > 1.5 * period)) if period > 0 else 0


def _stats_ms(x: np.ndarray) -> dict[str, float]:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {}
    return {"median_ms": float(np.median(x)), "p99_ms": float(np.percentile(x, 99)), "max_ms": float(x.max()),
            "count": int(x.size)}


def latencies(run: RunData) -> dict[str, np.ndarray]:
    """Publish-to-publish latencies [ms] from an image to its edges, status and command: the
    publishers' DDS source times the bag holds (a recorder's receive times are late by its own
    backlog when it falls behind the loop, as on a 2-core machine at 100 Hz: seconds); for a
    command, the edges published last before it."""
    out: dict[str, np.ndarray] = {}
    if run.image_stamp.size == 0:
        return out
    image_tx = dict(zip(run.image_stamp.tolist(), run.image_pub.tolist(), strict=True))
    for key in ("edges", "status"):
        s: Series = getattr(run, key)
        pairs = [(tx - image_tx[st]) / 1e6 for tx, st in zip(s.pub.tolist(), s.stamp.tolist(), strict=True)
                 if st in image_tx]
        if pairs:
            out[key] = np.asarray(pairs)
    if len(run.commands) and len(run.edges):
        order = np.argsort(run.edges.pub)
        e_pub, e_stamp = run.edges.pub[order], run.edges.stamp[order]
        idx = np.searchsorted(e_pub, run.commands.pub, side="right") - 1
        vals = [(c - image_tx[int(e_stamp[i])]) / 1e6 for c, i in zip(run.commands.pub.tolist(), idx.tolist(),
                                                                       strict=True)
                if i >= 0 and int(e_stamp[i]) in image_tx]
        if vals:
            out["commands"] = np.asarray(vals)
    return out


def pose_errors(run: RunData) -> tuple[np.ndarray, np.ndarray, str] | None:
    """(position error [mm] (N, 3), theta error [deg] (N,), reference label) of the true pose."""
    if len(run.pose) == 0:
        return None
    xyzt = run.pose.values["xyzt"]
    if run.goal is not None:
        ref, label = run.goal, f"goal ({run.goal_source})"
    else:
        ref, label = xyzt[-1], "final pose (goal unknown)"
    dp = (xyzt[:, :3] - ref[:3]) * 1e3
    dth = np.degrees(np.angle(np.exp(1j * (xyzt[:, 3] - ref[3]))))
    return dp, dth, label


def summarize(run: RunData, bag: Bag) -> dict[str, Any]:
    """The numbers of the summary table (JSON-ready)."""
    out: dict[str, Any] = {
        "bag": str(bag.path),
        "duration_s": bag.duration_ns / 1e9,
        "topics": {t.name: {"type": t.type_name, "count": t.count} for t in bag.topics.values()},
        "goal": None if run.goal is None else [*map(float, run.goal[:3]), math.degrees(float(run.goal[3]))],
        "goal_source": run.goal_source,
        "notes": list(run.notes) + list(bag.problems),
    }
    st = run.status
    if len(st):
        t = (st.stamp - run.t0) / 1e9
        e = st.values["error_norm"]
        window = decay_window(t, e, st.values["state"] == STATE_SERVOING)
        fit = fit_decay(t[window], e[window])
        below = np.nonzero(e <= 0.01 * e[0])[0] if e[0] > 0 else np.zeros(0, dtype=int)
        states, counts = np.unique(st.values["state"], return_counts=True)
        out["servo"] = {
            "cycles": len(st),
            "initial_error_norm": float(e[0]),
            "final_error_norm": float(e[-1]),
            "decay_rate_fit_per_s": None if fit is None else fit[0],
            "decay_fit_log_rms": None if fit is None else fit[1],
            "decay_fit_window_s": [float(t[window[0]]), float(t[window[-1]])] if window.size else None,
            "gain_median_per_s": float(np.median(st.values["gain"])),
            "time_to_1pct_s": float(t[below[0]] - t[0]) if below.size else None,
            "max_abs_joint_velocity_rad_s": float(np.max(np.abs(st.values["joint_velocities"]))),
            "final_edge_error_sq": [float(v) for v in st.values["edge_error_sq"][-1]],
            "states": {int(k): int(v) for k, v in zip(states, counts, strict=True)},
        }
    pe = pose_errors(run)
    if pe is not None:
        dp, dth, label = pe
        out["pose_error"] = {
            "reference": label,
            "initial_position_mm": float(np.linalg.norm(dp[0])),
            "final_position_mm": float(np.linalg.norm(dp[-1])),
            "final_xyz_mm": [float(v) for v in dp[-1]],
            "initial_theta_deg": float(dth[0]),
            "final_theta_deg": float(dth[-1]),
        }
    out["latency"] = {k: _stats_ms(v) for k, v in latencies(run).items()}
    dt, period, missing = frame_gaps(run.image_stamp)
    edges_stamps = set(run.edges.stamp.tolist())
    status_stamps = set(run.status.stamp.tolist())
    out["frames"] = {
        "images": int(run.image_stamp.size),
        "period_s": period,
        "missing_frames": missing,
        "late_frames": late_frames(dt, period),
        "images_without_edges": int(sum(1 for s in run.image_stamp.tolist() if s not in edges_stamps))
        if len(run.edges) else None,
        "edges_without_status": int(sum(1 for s in run.edges.stamp.tolist() if s not in status_stamps))
        if len(run.status) else None,
    }
    every = bag.custom_data.get(IMAGE_EVERY_KEY, "")
    if every.isdigit() and int(every) > 1:  # the period above is then N camera periods
        out["frames"]["image_every"] = int(every)
    return out


def _fmt(v: Any, digits: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return str(v)


def markdown(summary: dict[str, Any]) -> str:
    """The summary as a Markdown table (quantity | value)."""
    rows: list[tuple[str, Any]] = [("bag", summary["bag"]), ("duration [s]", summary["duration_s"])]
    s = summary.get("servo")
    if s:
        rows += [
            ("servo cycles", s["cycles"]),
            ("‖e‖ initial", s["initial_error_norm"]),
            ("‖e‖ final", s["final_error_norm"]),
            ("fitted decay rate [1/s]", s["decay_rate_fit_per_s"]),
            ("gain lambda (median) [1/s]", s["gain_median_per_s"]),
            ("time to ‖e‖ <= 1 % of initial [s]", s["time_to_1pct_s"]),
            ("max abs qdot [rad/s]", s["max_abs_joint_velocity_rad_s"]),
        ]
    p = summary.get("pose_error")
    if p:
        rows += [
            ("pose error reference", p["reference"]),
            ("position error initial / final [mm]", f"{p['initial_position_mm']:.3g} / {p['final_position_mm']:.3g}"),
            ("theta error initial / final [deg]", f"{p['initial_theta_deg']:.3g} / {p['final_theta_deg']:.3g}"),
        ]
    for key, st in summary.get("latency", {}).items():
        if st:
            rows.append((f"latency image -> {key} median / p99 / max [ms]",
                         f"{st['median_ms']:.3g} / {st['p99_ms']:.3g} / {st['max_ms']:.3g}"))
    f = summary["frames"]
    if f.get("image_every"):
        rows.append(("images recorded", f"one in {f['image_every']} (the recorder's image_every)"))
    rows += [("images", f["images"]), ("missing frames (count)", f["missing_frames"]),
             ("late frames (stamp gap > 1.5 periods)", f.get("late_frames")),
             ("images without edges", f["images_without_edges"]), ("edges without status", f["edges_without_status"])]
    def cell(x: Any) -> str:
        return _fmt(x).replace("|", "\\|")

    lines = ["| quantity | value |", "|---|---|"] + [f"| {cell(k)} | {cell(v)} |" for k, v in rows]
    if summary["notes"]:
        lines += ["", "Notes:"] + [f"- {n}" for n in summary["notes"]]
    return "\n".join(lines) + "\n"
