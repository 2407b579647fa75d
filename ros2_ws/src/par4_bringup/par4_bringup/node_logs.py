"""The counts the loop's nodes print when they stop, read back from their log files.

sim: ``published F frames and J joint states in T s (... N frames skipped)``; vision: ``answered N
images (K with no valid edge), X ms per image, L images lost before the vision (...), S skipped as
older than max_image_age, R skipped for a newer image``; servo: ``answered N edges messages, L lost
before the servo (...), R skipped for newer edges``. Lost = holes in the publisher's sequence
numbers (:mod:`par4_runtime.sequence`); skipped = frames the sim gave up after a stall, images the
vision found too old to answer, or images and edges a newer one replaced in a node's queue
(realtime, a node behind: ``queue_policy newest``). view
(the live view, :mod:`par4_bringup.view_node`): ``view: image R received, S sent, K skipped, U
unwatched, L lost; ...`` (skipped by its image policy, lost before it).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

__all__ = ["loop_lost", "loop_skipped", "node_log_counts"]

_PATTERNS = {
    "sim": (r"published (\d+) frames and (\d+) joint states in ([\d.]+) s", ("frames", "joint_states", "seconds")),
    "sim_skip": (r"joint states in [\d.]+ s.*?, (\d+) frames skipped", ("frames_skipped",)),  # the exit line
    "vision": (r"answered (\d+) images \((\d+) with no valid edge\), ([\d.]+) ms per image",
               ("images", "all_invalid", "ms_per_image")),
    "vision_lost": (r"ms per image, (\d+) images lost before the vision", ("images_lost",)),  # the exit line
    "vision_skip": (r"(\d+) skipped as older than max_image_age", ("images_skipped",)),
    "vision_newer": (r"(\d+) skipped for a newer image", ("images_superseded",)),
    "servo": (r"answered (\d+) edges messages, (\d+) lost before the servo", ("edges", "edges_lost")),
    "servo_skip": (r"(\d+) skipped for newer edges", ("edges_skipped",)),
    "view": (r"view: image (\d+) received, (\d+) sent, (\d+) skipped, (\d+) unwatched, (\d+) lost",
             ("images_received", "images_sent", "images_skipped", "images_unwatched", "images_lost")),
}


def node_log_counts(logs: Path) -> dict[str, dict[str, float]]:
    """{node: {count: value}} from ``logs/<node>.log`` (a node or count missing: left out)."""
    out: dict[str, dict[str, float]] = {}
    for key, (pattern, names) in _PATTERNS.items():
        node = key.split("_")[0]
        try:
            m = re.search(pattern, (Path(logs) / f"{node}.log").read_text(errors="replace"))
        except OSError:
            m = None
        if m:
            out.setdefault(node, {}).update({k: float(v) for k, v in zip(names, m.groups(), strict=True)})
    return out


def loop_lost(counts: dict[str, Any]) -> int | None:
    """Frames lost inside the loop: skipped by the sim, lost before the vision, or (as edges) before
    the servo; None when a node's count is missing (it did not stop cleanly)."""
    try:
        return int(counts["sim"]["frames_skipped"] + counts["vision"]["images_lost"] + counts["servo"]["edges_lost"])
    except KeyError:
        return None


def loop_skipped(counts: dict[str, Any]) -> int:
    """Frames the vision or the servo skipped, counted (realtime, a node behind: too old, or a newer
    one waiting); 0 if not counted."""
    vision, servo = counts.get("vision", {}), counts.get("servo", {})
    return int(vision.get("images_skipped", 0) + vision.get("images_superseded", 0) + servo.get("edges_skipped", 0))
