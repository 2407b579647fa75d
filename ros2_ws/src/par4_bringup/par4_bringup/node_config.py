"""The node parameters of a bring-up: one source for `par4 demo` and the launch file; no ROS.

``config/par4_nodes.yaml`` holds what every run shares and ``config/par4_nodes_<mode>.yaml`` what
the timing mode needs (docs/architecture.md, "Lockstep and realtime"); the launch file passes the
two files to the nodes, the demo reads them here and adds its command-line options on top as
explicit overrides (:func:`par4_bringup.demo.node_parameters`).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import yaml

from par4_runtime.processes import NodeProcess, find_executable, ros_args

__all__ = ["CONFIG_DIR", "MODES", "NODE_NAMES", "nodes_files", "load_node_parameters", "node_process"]

CONFIG_DIR = Path(__file__).resolve().parent / "config"
MODES = ("lockstep", "realtime")
# the demo's short names -> the node names the files (and the launch file) use
NODE_NAMES = {"sim": "sim_node", "vision": "vision_node", "servo": "servo_node", "recorder": "recorder_node"}


def nodes_files(mode: str) -> tuple[Path, Path]:
    """The two parameter files of a run in ``mode`` (lockstep | realtime), in the order they apply."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {', '.join(MODES)}, got '{mode}'")
    return CONFIG_DIR / "par4_nodes.yaml", CONFIG_DIR / f"par4_nodes_{mode}.yaml"


def load_node_parameters(mode: str) -> dict[str, dict[str, object]]:
    """{'sim' | 'vision' | 'servo' | 'recorder': {parameter: value}} of the files of ``mode``, the
    mode's file winning (as ROS applies a later parameter file)."""
    out: dict[str, dict[str, object]] = {short: {} for short in NODE_NAMES}
    for path in nodes_files(mode):
        data = yaml.safe_load(path.read_text()) or {}
        for short, node in NODE_NAMES.items():
            out[short].update((data.get(node) or {}).get("ros__parameters") or {})
    return out


def node_process(
    short: str,
    overrides: Mapping[str, object],
    log_dir: str | Path | None,
    env: Mapping[str, str] | None = None,
    mode: str = "realtime",
) -> NodeProcess:
    """A node of the loop ('sim' | 'vision' | 'servo' | 'recorder') as a process, not yet started, with
    the parameters of ``mode``'s files and ``overrides`` on top: a test or a benchmark then runs the
    node as `par4 demo` and the launch file do (a realtime vision that answers the newest image, a
    realtime servo the newest edges), not with the nodes' lockstep defaults."""
    params = {**load_node_parameters(mode)[short], **overrides}
    return NodeProcess(short, [find_executable(NODE_NAMES[short]), *ros_args(params)], env, log_dir)
