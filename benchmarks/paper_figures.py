"""The seed's Sec. V figures (Figs. 7-12) from closed-loop runs on rendered images (issue 7).

    .venv/bin/python benchmarks/paper_figures.py [--from-e2e benchmarks/results/e2e.json] [--runs DIR DIR]

Each scenario (``rotation``: pure 20 deg rotation about z_e; ``general``: C4 = (100, -100, -850) mm,
theta = 20 deg; start C4 = (0, 0, -900) mm, theta = 0) is one lockstep run without image noise of
:func:`par4_bringup.demo.run_demo`: sim renders, the vision node extracts the leg edges, the servo
applies the control law (seed eq. 48). Without ``--from-e2e``/``--runs`` the two runs are made here;
with them the lockstep noise-0 runs of the e2e benchmark (or the given run folders) are used.

Figures (docs/figures/), from the bag through par4_bag.report's decoding:
- fig07 / fig10: e_ij^T e_ij of each edge against time (servo/status edge_error_sq, seed eq. 45);
- fig08 / fig11: initial (left, recorded, detected edges) and desired (right, rendered by
  par4_sim.render.Renderer at the goal, desired edges of par4_description.lines.model_edges) images;
- fig09 / fig12: the four commanded joint velocities against time (servo/status joint_velocities).
docs/figures/figures.json: the runs used, their outcome, pose errors and the seed's checks.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from par4_bag.reader import open_bag
from par4_bag.report_figures import EDGE_LABELS, draw_edges
from par4_bag.report_load import load_run, model_edges_at, pose_at

ROOT = Path(__file__).resolve().parents[1]
FIG_DIR = ROOT / "docs" / "figures"
NUMBERS = {"rotation": ("07", "08", "09"), "general": ("10", "11", "12")}
TITLES = {"rotation": "pure rotation (20 deg about z_e)",
          "general": "general motion (C4 = (100, -100, -850) mm, 20 deg)"}
DPI = 100


def make_runs(out: Path) -> dict[str, str]:
    from par4_bringup.demo import DemoConfig, run_demo

    dirs = {}
    for scenario in NUMBERS:
        r = run_demo(DemoConfig(scenario=scenario, mode="lockstep", noise=0.0, output=str(out), quiet=True,
                                timeout=90.0))
        print(f"  {scenario}: {r.outcome}, {r.position_error_mm} mm, {r.theta_error_deg} deg", flush=True)
        dirs[scenario] = r.run_dir
    return dirs


def runs_from_e2e(path: Path) -> dict[str, str]:
    doc = json.loads(path.read_text())
    dirs = {r["scenario"]: r["result"]["run_dir"] for r in doc["runs"]
            if r["mode"] == "lockstep" and r["noise"] == 0.0}
    missing = [s for s in NUMBERS if s not in dirs or not (Path(dirs[s]) / "bag").exists()]
    if missing:
        raise SystemExit(f"paper_figures: {path} has no kept lockstep noise-0 run with a bag for {missing}")
    return dirs


def _time(run: Any) -> np.ndarray:
    return (run.status.stamp - run.status.stamp[0]) / 1e9


def fig_edge_errors(run: Any, scenario: str, path: Path) -> None:
    import matplotlib.pyplot as plt

    t, sq = _time(run), run.status.values["edge_error_sq"]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8))
    colors = plt.cm.tab10(np.arange(8) % 10)
    for k in range(8):
        label = f"$e_{{{EDGE_LABELS[k][1]},{EDGE_LABELS[k][2]}}}$"
        a1.plot(t, sq[:, k], color=colors[k], lw=1.3, ls="-" if k % 2 == 0 else "--", label=label)
        a2.semilogy(t, np.where(sq[:, k] > 0, sq[:, k], np.nan), color=colors[k], lw=1.0,
                    ls="-" if k % 2 == 0 else "--")
    a1.set_title("linear scale (as in the seed)", fontsize=10)
    a2.set_title("log scale", fontsize=10)
    for a in (a1, a2):
        a.set_xlabel("time [s]")
        a.grid(True, which="both", alpha=0.3)
    a1.set_ylabel(r"$e_{ij}^T e_{ij}$ (unit-less)")
    a1.legend(ncol=2, fontsize=8)
    fig.suptitle(f"Per-edge error, {TITLES[scenario]}: images -> vision node -> servo (lockstep, no noise)",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def fig_joint_velocities(run: Any, scenario: str, path: Path) -> None:
    import matplotlib.pyplot as plt

    t, qd = _time(run), run.status.values["joint_velocities"]
    fig, ax = plt.subplots(figsize=(8, 3.8))
    for k in range(4):
        ax.plot(t, qd[:, k], lw=1.4, label=rf"$\dot q_{k + 1}$ (leg {k + 1})")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("joint velocity [rad/s]")
    ax.set_title(f"Commanded joint velocities, {TITLES[scenario]}", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def fig_images(run: Any, scenario: str, path: Path) -> dict[str, int]:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.9))
    drawn = {}
    for ax, role in zip(axes, ("initial", "desired"), strict=True):
        entry = run.images.get(role)
        if entry is None:
            ax.text(0.5, 0.5, f"no {role} image", ha="center", transform=ax.transAxes)
            continue
        stamp, img = entry
        h, w = img.shape[:2]
        ax.imshow(img, cmap="gray" if img.ndim == 2 else None, vmin=0, vmax=255)
        if role == "initial":
            pose = pose_at(run, stamp)
            at = model_edges_at(run.params, pose) if pose is not None else None
            drawn["detected"] = draw_edges(ax, run.edges_by_stamp.get(stamp), w, h, None if at is None else at[1],
                                            color="lime", lw=1.4)
            title = f"initial (recorded): {drawn['detected']} detected edges (green)"
        else:
            drawn["desired"] = draw_edges(ax, run.goal_edges, w, h, run.goal_ends, color="red", lw=1.4, ls="--")
            title = f"desired (rendered at the goal): {drawn['desired']} desired edges (red)"
        ax.set_xlim(0, w)
        ax.set_ylim(h, 0)
        ax.set_title(title, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"Initial (left) and desired (right) images, {TITLES[scenario]}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return drawn


def seed_checks(run: Any) -> dict[str, Any]:
    """The seed's statements: legs 3, 4 stay at 0 in the pure rotation; everything decays to 0."""
    sq, qd = run.status.values["edge_error_sq"], run.status.values["joint_velocities"]
    return {
        "max_edge_error_sq": [float(v) for v in sq.max(axis=0)],
        "initial_edge_error_sq": [float(v) for v in sq[0]],
        "final_edge_error_sq": [float(v) for v in sq[-1]],
        "max_abs_joint_velocity_rad_s": [float(v) for v in np.abs(qd).max(axis=0)],
        "final_abs_joint_velocity_rad_s": [float(v) for v in np.abs(qd[-1])],
        "cycles": int(len(run.status)),
        "duration_s": float(_time(run)[-1]),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--from-e2e", type=Path, help="use the lockstep noise-0 runs recorded by benchmarks/e2e.py")
    ap.add_argument("--runs", nargs=2, metavar=("ROTATION_DIR", "GENERAL_DIR"), help="run folders to use")
    ap.add_argument("--output", type=Path, default=FIG_DIR)
    a = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    if a.runs:
        dirs = dict(zip(NUMBERS, a.runs, strict=True))
    elif a.from_e2e:
        dirs = runs_from_e2e(a.from_e2e)
    else:
        dirs = make_runs(ROOT / "runs" / "bench" / f"paper-{time.strftime('%Y%m%d-%H%M%S')}")
    a.output.mkdir(parents=True, exist_ok=True)
    doc: dict[str, Any] = {"date": time.strftime("%Y-%m-%d %H:%M:%S %z"), "source": "lockstep, camera 250 Hz, "
                           "image noise 0, rendered images through the vision node", "scenarios": {}}
    for scenario, run_dir in dirs.items():
        n7, n8, n9 = NUMBERS[scenario]
        info = json.loads((Path(run_dir) / "run.json").read_text())
        run = load_run(open_bag(Path(run_dir) / "bag"), goal=info["goal_pose"])
        if not len(run.status):
            raise SystemExit(f"paper_figures: {run_dir} has no servo/status")
        files = {k: f"fig{n}_{scenario}_{k}.png" for n, k in ((n7, "edge_errors"), (n8, "images"),
                                                              (n9, "joint_velocities"))}
        fig_edge_errors(run, scenario, a.output / files["edge_errors"])
        drawn = fig_images(run, scenario, a.output / files["images"])
        fig_joint_velocities(run, scenario, a.output / files["joint_velocities"])
        res = info.get("result", {})
        doc["scenarios"][scenario] = {
            "run_dir": str(Path(run_dir).resolve().relative_to(ROOT)) if Path(run_dir).resolve().is_relative_to(ROOT)
            else run_dir,
            "start_pose": info["start_pose"], "goal_pose": info["goal_pose"],
            "outcome": res.get("outcome"), "reason": res.get("reason"),
            "position_error_mm": res.get("position_error_mm"), "theta_error_deg": res.get("theta_error_deg"),
            "final_error_norm": res.get("final_error_norm"), "convergence_time_s": res.get("convergence_time"),
            "edges_drawn": drawn, "figures": files, "checks": seed_checks(run),
        }
        print(f"{scenario}: {', '.join(files.values())} ({res.get('outcome')}, "
              f"{res.get('position_error_mm')} mm, {res.get('theta_error_deg')} deg)")
    (a.output / "figures.json").write_text(json.dumps(doc, indent=1))
    print(f"wrote {a.output / 'figures.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
