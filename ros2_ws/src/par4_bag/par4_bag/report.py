"""``par4 report BAG``: figures (PNG, matplotlib Agg) and a summary table (Markdown, JSON) of a run.

What is read (topic names of :mod:`par4_description.names`, found under any namespace):
``servo/status`` (ServoStatus: edge_error_sq, error_norm, joint_velocities, gain, state),
``leg_edges`` and ``servo/desired_edges`` (LegEdges), ``servo/commands`` (Float64MultiArray),
``joint_states``, ``camera/image_raw`` and ``ground_truth/pose`` / ``servo/goal_pose`` (PoseStamped).

Figures (every one is always written; a panel says so when its data is not in the bag):

- ``edge_error_sq.png``: e_ij^T e_ij of each edge against time (log scale);
- ``error_norm.png``: ||e|| on a log scale, with the fitted exponential decay
  ``||e(t)|| ~ ||e(t_0)|| exp(-rate (t - t_0))`` over the SERVOING cycles; with V = -lambda N+ e the
  expected rate is lambda (seed eq. 44-45: e_dot = -lambda e);
- ``joint_velocities.png``: the commanded qdot (status) and the measured one (joint_states);
- ``pose_error.png``: position [mm] and theta [deg] error of the true pose against the goal;
- ``latency.png``: image receive -> edges / status / command receive, from the bag's log times;
- ``frame_drops.png``: gaps between consecutive image stamps (k missing frames = gap / period - 1);
- ``images.png``: the initial, desired and final camera images with detected (green) and desired
  (red, dashed) edges.

The three parts: :mod:`par4_bag.report_load` (the bag into arrays), :mod:`par4_bag.report_stats`
(the numbers and the Markdown table), :mod:`par4_bag.report_figures` (the figures).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from par4_bag.reader import Bag
from par4_bag.report_figures import FIGURES, write_figures
from par4_bag.report_load import ReportError, load_run
from par4_bag.report_stats import markdown, summarize

__all__ = ["FIGURES", "ReportError", "ReportResult", "make_report"]


@dataclass
class ReportResult:
    out_dir: Path
    figures: dict[str, str]
    summary: dict[str, Any]
    markdown_path: Path
    json_path: Path


def make_report(bag: Bag, out_dir: str | Path, goal: Sequence[float] | None = None,
                params_file: str | None = None) -> ReportResult:
    """Decode the run, write the figures, ``summary.md`` and ``summary.json`` into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    run = load_run(bag, goal, params_file)
    figures = write_figures(run, out)
    summary = summarize(run, bag)
    summary["figures"] = {k: Path(v).name for k, v in figures.items()}
    md = out / "summary.md"
    md.write_text("# Par4 run report\n\n" + markdown(summary)
                  + "\n" + "\n".join(f"![{Path(p).stem}]({Path(p).name})" for p in figures.values()) + "\n",
                  encoding="utf-8")
    js = out / "summary.json"
    js.write_text(json.dumps(summary, indent=2, default=float), encoding="utf-8")
    return ReportResult(out, figures, summary, md, js)
