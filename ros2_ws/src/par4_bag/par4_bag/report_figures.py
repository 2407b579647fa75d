"""The report's figures (PNG, matplotlib Agg): one function per figure file of :data:`FIGURES`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from par4_bag.report_load import STATE_SERVOING, RunData, model_edges_at, pose_at
from par4_bag.report_stats import decay_window, fit_decay, frame_gaps, latencies, pose_errors

__all__ = ["FIGURES", "EDGE_LABELS", "line_in_image", "draw_edges", "write_figures"]

FIGURES = (
    "edge_error_sq.png",
    "error_norm.png",
    "joint_velocities.png",
    "pose_error.png",
    "latency.png",
    "frame_drops.png",
    "images.png",
)
EDGE_LABELS = [f"e{leg}{edge}" for leg in range(1, 5) for edge in (1, 2)]


def _no_data(ax: Any, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, fontsize=11, color="0.4")
    ax.set_xticks([])
    ax.set_yticks([])


def line_in_image(p: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray] | None:
    """End points of the line p . (u, v, 1) = 0 clipped to the image rectangle, or None."""
    a, b, c = (float(v) for v in p[:3])
    pts = []
    if abs(b) > 1e-12:
        for u in (0.0, float(width)):
            v = -(a * u + c) / b
            if 0.0 <= v <= height:
                pts.append((u, v))
    if abs(a) > 1e-12:
        for v in (0.0, float(height)):
            u = -(b * v + c) / a
            if 0.0 <= u <= width:
                pts.append((u, v))
    if len(pts) < 2:
        return None
    arr = np.asarray(pts)
    d = ((arr[:, None, :] - arr[None, :, :]) ** 2).sum(-1)
    i, j = np.unravel_index(np.argmax(d), d.shape)
    return arr[[i, j], 0], arr[[i, j], 1]


def _segment(p: np.ndarray, ends: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The piece of line p between the feet of the two axis-end pixels ``ends`` (2, 2) on it."""
    n = p[:2] / np.linalg.norm(p[:2])
    c = p[2] / np.linalg.norm(p[:2])
    feet = ends - ((ends @ n) + c)[:, None] * n
    return feet[:, 0], feet[:, 1]


def draw_edges(ax: Any, edges: np.ndarray | None, w: int, h: int, ends: np.ndarray | None = None,
                **style: Any) -> int:
    """Draw the valid edges: between the feet of the leg's axis ends when ``ends`` (4, 2, 2) is
    known (the model at the true or goal pose), else across the whole image."""
    n = 0
    if edges is None:
        return n
    for k, row in enumerate(edges):
        if row[3] < 0.5 or not np.all(np.isfinite(row[:3])) or not np.any(row[:2]):
            continue
        if ends is not None and np.all(np.isfinite(ends[k // 2])):
            seg = _segment(row[:3], ends[k // 2])
        else:
            seg = line_in_image(row[:3], w, h)
        if seg is not None:
            ax.plot(seg[0], seg[1], **style)
            n += 1
    return n


def write_figures(run: RunData, out_dir: Path) -> dict[str, str]:
    """Write every figure of :data:`FIGURES` into ``out_dir``; return name -> path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths: dict[str, str] = {}

    def save(fig: Any, name: str) -> None:
        fig.tight_layout()
        path = out_dir / name
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths[name] = str(path)

    st = run.status
    t_st = (st.stamp - run.t0) / 1e9 if len(st) else np.zeros(0)

    # e_ij^T e_ij per edge
    fig, ax = plt.subplots(figsize=(8, 4.5))
    if len(st):
        sq = st.values["edge_error_sq"]
        for k in range(min(8, sq.shape[1])):
            y = np.where(sq[:, k] > 0, sq[:, k], np.nan)
            ax.semilogy(t_st, y, label=EDGE_LABELS[k], lw=1.2)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(r"$e_{ij}^T e_{ij}$")
        ax.set_title("Per-edge error (servo/status edge_error_sq)")
        ax.legend(ncol=4, fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
    else:
        _no_data(ax, "no servo/status in the bag")
    save(fig, "edge_error_sq.png")

    # ||e|| and the fitted decay
    fig, ax = plt.subplots(figsize=(8, 4.5))
    if len(st):
        e = st.values["error_norm"]
        ax.semilogy(t_st, np.where(e > 0, e, np.nan), label=r"$\|e\|$", lw=1.5)
        window = decay_window(t_st, e, st.values["state"] == STATE_SERVOING)
        fit = fit_decay(t_st[window], e[window])
        if fit is not None:
            ts, es = t_st[window], e[window]
            a = np.mean(np.log(es) + fit[0] * ts)
            ax.semilogy(ts, np.exp(a - fit[0] * ts), "--", lw=2,
                        label=f"fit over {ts[0]:.2f}-{ts[-1]:.2f} s: rate {fit[0]:.3g} 1/s")
        gain = float(np.median(st.values["gain"]))
        ax.set_title(f"Error norm (gain lambda median {gain:.3g} 1/s)")
        ax.set_xlabel("time [s]")
        ax.set_ylabel(r"$\|e\|$")
        ax.legend()
        ax.grid(True, which="both", alpha=0.3)
    else:
        _no_data(ax, "no servo/status in the bag")
    save(fig, "error_norm.png")

    # joint velocities
    fig, ax = plt.subplots(figsize=(8, 4.5))
    drawn = False
    if len(st):
        qd = st.values["joint_velocities"]
        for k in range(4):
            ax.plot(t_st, qd[:, k], lw=1.3, label=f"q{k + 1} commanded")
        drawn = True
    js = run.joints
    if len(js) and np.isfinite(js.values["velocity"]).any():
        tj = (js.stamp - run.t0) / 1e9
        for k in range(4):
            ax.plot(tj, js.values["velocity"][:, k], ":", lw=1.0, label=f"q{k + 1} measured")
        drawn = True
    if drawn:
        ax.set_xlabel("time [s]")
        ax.set_ylabel("joint velocity [rad/s]")
        ax.set_title("Joint velocities")
        ax.legend(ncol=2, fontsize=8)
        ax.grid(True, alpha=0.3)
    else:
        _no_data(ax, "no servo/status or joint velocities in the bag")
    save(fig, "joint_velocities.png")

    # pose error
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    pe = pose_errors(run)
    if pe is not None:
        dp, dth, label = pe
        tp = (run.pose.stamp - run.t0) / 1e9
        for k, name in enumerate("xyz"):
            ax1.plot(tp, dp[:, k], lw=1.2, label=name)
        ax1.plot(tp, np.linalg.norm(dp, axis=1), "k", lw=1.5, label="|p - p*|")
        ax1.set_ylabel("position error [mm]")
        ax1.set_title(f"True pose error (ground_truth/pose) against {label}")
        ax1.legend(ncol=4, fontsize=8)
        ax1.grid(True, alpha=0.3)
        ax2.plot(tp, dth, lw=1.3)
        ax2.set_ylabel("theta error [deg]")
        ax2.set_xlabel("time [s]")
        ax2.grid(True, alpha=0.3)
    else:
        _no_data(ax1, "no ground_truth/pose in the bag")
        _no_data(ax2, "")
    save(fig, "pose_error.png")

    # latency
    fig, ax = plt.subplots(figsize=(8, 4.5))
    lat = latencies(run)
    if lat:
        for key, values in lat.items():
            label = f"image -> {key} (median {np.median(values):.3g} ms)"
            ax.plot(np.arange(values.size), values, ".", ms=2, label=label)
        ax.set_xlabel("cycle")
        ax.set_ylabel("latency [ms] (publish times in the bag)")
        ax.set_title("Latency from image receive")
        ax.legend(fontsize=8)
        ax.grid(True, alpha=0.3)
    else:
        _no_data(ax, "needs camera/image_raw and leg_edges / servo/status / servo/commands")
    save(fig, "latency.png")

    # frame drops
    fig, ax = plt.subplots(figsize=(8, 4.5))
    dt, period, missing = frame_gaps(run.image_stamp)
    if dt.size:
        ti = (np.sort(run.image_stamp)[1:] - run.t0) / 1e9
        ax.plot(ti, dt * 1e3, ".", ms=3)
        ax.axhline(period * 1e3, color="0.5", ls="--", label=f"period {period * 1e3:.3g} ms")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("image stamp gap [ms]")
        ax.set_title(f"Frame drops: {missing} missing frames in {run.image_stamp.size} images")
        ax.legend()
        ax.grid(True, alpha=0.3)
    else:
        _no_data(ax, "fewer than 2 images in the bag")
    save(fig, "frame_drops.png")

    # images with edges
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    size = next((img.shape[1::-1] for _s, img in run.images.values()), None)
    for ax, role in zip(axes, ("initial", "desired", "final"), strict=True):
        entry = run.images.get(role)
        if entry is None and size is None:
            _no_data(ax, f"no {role} image")
            continue
        if entry is not None:
            stamp, img = entry
            ax.imshow(img, cmap="gray" if img.ndim == 2 else None, vmin=0, vmax=255)
            h, w = img.shape[:2]
            if stamp >= 0:
                pose = pose_at(run, stamp)
                at = model_edges_at(run.params, pose) if pose is not None else None
                nd = draw_edges(ax, run.edges_by_stamp.get(stamp), w, h, None if at is None else at[1],
                                 color="lime", lw=1.3, alpha=0.9)
                title = f"{role} (t = {(stamp - run.t0) / 1e9:.2f} s, {nd} edges detected)"
            else:
                title = f"{role} (rendered at the goal pose)"
        else:
            w, h = size
            ax.imshow(np.full((h, w), 40, dtype=np.uint8), cmap="gray", vmin=0, vmax=255)
            title = "desired (no image of the goal)"
        ng = draw_edges(ax, run.goal_edges, w, h, run.goal_ends, color="red", lw=1.0, ls="--", alpha=0.9)
        if run.goal_edges is None:
            title += "; no desired edges"
        elif ng == 0:
            title += "; no valid desired edge"
        ax.set_xlim(0, w)
        ax.set_ylim(h, 0)
        ax.set_title(title, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle("green: detected edges (leg_edges); red dashed: desired edges s* "
                 f"({run.goal_edges_source or 'none'})", fontsize=9)
    save(fig, "images.png")
    return paths
