"""What a `par4 demo` run gives: its result, the report, the lines it ends with, its exit code."""

from __future__ import annotations

import math
import signal
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from par4_bringup.node_logs import loop_skipped
from par4_bringup.outcome_watch import REACHED
from par4_runtime.processes import find_executable

__all__ = ["DemoResult", "STATE_NAMES", "format_result", "main_exit_code", "pose_error", "write_report"]

STATE_NAMES = {0: "idle", 1: "servoing", 2: "converged", 3: "holding", 4: "fault", 5: "settled", 6: "stalled"}


@dataclass
class DemoResult:
    run_dir: str
    outcome: str  # converged | settled (goal reached) | stalled | held | timeout | interrupted | failed
    reason: str
    sim_time: float  # status time from the first to the last status [s]
    wall_time: float
    final_error_norm: float | None
    final_state: str
    convergence_time: float | None  # status time at which `converged` was first reported [s]
    settled_time: float | None  # status time at which the servo first reported settled [s]
    position_error_mm: float | None  # |C4 - C4*| at the end (ground truth)
    theta_error_deg: float | None
    statuses: int
    dead_processes: list[str]  # 'name (exit code)' of the processes that did not stop cleanly
    # frames the loop lost by its nodes' own counts (sim skipped + images lost before the vision +
    # edges lost before the servo), None if a count is missing; and the counts (par4_bringup.node_logs)
    frames_lost_in_loop: int | None = None
    node_counts: dict = field(default_factory=dict)
    goal_reached: bool = False  # outcome converged or settled (the servo's word)


def pose_error(pose: np.ndarray | None, goal: np.ndarray) -> tuple[float | None, float | None]:
    """|C4 - C4*| [mm] and |theta - theta*| [deg] of the ground truth ``pose`` (None: none received)."""
    if pose is None:
        return None, None
    return float(np.linalg.norm(pose[:3] - goal[:3]) * 1e3), float(abs(math.degrees(pose[3] - goal[3])))


def dead_processes(codes: dict[str, int | None]) -> list[str]:
    """'name (exit code)' of the processes that did not stop cleanly (-2 SIGINT and 130 are a stop)."""
    return [f"{n} (exit {c})" for n, c in codes.items() if c not in (0, None, -signal.SIGINT, 130)]


def write_report(bag: Path, report_dir: Path, goal_deg: list[float], env: dict[str, str], say) -> None:
    """``par4 report`` on the run's bag (its figures and summary in ``report_dir``); a failure is said."""
    cmd = [find_executable("par4"), "report", str(bag), "--output", str(report_dir),
           "--goal", *[f"{v:.9g}" for v in goal_deg]]  # fmt: skip
    say("writing the report...")
    done = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if done.returncode != 0:
        say(f"report failed: {(done.stderr or done.stdout).strip().splitlines()[-1:]}")


def format_result(r: DemoResult) -> str:
    def f(v: float | None, fmt: str) -> str:
        return "n/a" if v is None else format(v, fmt)

    return "\n".join([
        f"outcome: {r.outcome} ({r.reason})" if r.reason else f"outcome: {r.outcome}",
        f"goal reached: {'yes' if r.goal_reached else 'no'}   final ||e||: {f(r.final_error_norm, '.3e')}   "
        f"state: {r.final_state}   statuses: {r.statuses}",
        (f"converged at {f(r.convergence_time, '.3f')} s" if r.settled_time is None
         else f"settled (the servo) at {r.settled_time:.3f} s")
        + f"   run time: {r.sim_time:.3f} s (status stamps), {r.wall_time:.1f} s wall",
        f"final pose error (ground truth): {f(r.position_error_mm, '.4f')} mm, {f(r.theta_error_deg, '.5f')} deg",
        f"frames lost in the loop (the nodes' counts): {f(r.frames_lost_in_loop, 'd')}"
        + (f"  (sim skipped {n['sim'].get('frames_skipped', 0):.0f}, lost before the vision "
           f"{n['vision'].get('images_lost', 0):.0f}, before the servo {n['servo'].get('edges_lost', 0):.0f})"
           if (n := r.node_counts) and r.frames_lost_in_loop is not None else "")
        + (f"; skipped, a node behind (too old, or a newer one waiting): {loop_skipped(r.node_counts)}"
           if loop_skipped(r.node_counts) else ""),
        f"run folder: {r.run_dir}  (bag/, report/, logs/, run.json)",
    ])  # fmt: skip


def main_exit_code(result: DemoResult) -> int:
    """0: the goal reached (converged or settled); 1: not reached (stalled, held, timeout, failed,
    interrupted). `par4 demo` gives 2 for bad arguments."""
    return 0 if result.outcome in REACHED else 1
