"""Is the bag of a demo run complete? What the recorder dropped or failed on, from the run folder.

`par4 demo` calls :func:`bag_problems` after the processes have stopped and prints each problem
on one prominent line (exit code 3 when the loop itself succeeded): a bag that misses messages or
could not be finished is never reported as a clean run.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

__all__ = ["bag_problems", "BAG_INCOMPLETE_EXIT"]

BAG_INCOMPLETE_EXIT = 3  # `par4 demo`: the loop reached its goal but the bag is incomplete
FULL_DISK_BYTES = 1024 * 1024  # less free than this where the bag is: a full disk (a chunk is 4 MB)
_CLOSED = re.compile(r"bag closed: .*?\((\d+) messages, (\d+) drops seen")
_FAILED = re.compile(r"writing the bag failed, recording stops: (.*)")
_ERROR = re.compile(r"recorder_node: error: (.*)")


def bag_problems(run_dir: str | Path) -> list[str]:
    """One line per problem of the run's bag ([] when it is complete or the run recorded nothing)."""
    run_dir = Path(run_dir)
    try:
        info = json.loads((run_dir / "run.json").read_text())
    except (OSError, ValueError):
        info = {}
    if not info.get("config", {}).get("record", True):
        return []  # recording was off
    problems: list[str] = []
    code = info.get("exit_codes", {}).get("recorder")
    log_path = run_dir / "logs" / "recorder.log"
    log = log_path.read_text(errors="replace") if log_path.exists() else ""
    failed = [f"the recorder stopped writing: {m.group(1).strip()}" for m in _FAILED.finditer(log)]
    problems += failed  # it says what is on disk and how to rebuild the bag: the lines below would repeat it
    if not failed:
        problems += [f"recorder error: {m.group(1).strip()}" for m in _ERROR.finditer(log)]
    closed = _CLOSED.findall(log)
    if closed and int(closed[-1][1]) > 0:
        problems.append(f"the recorder dropped {closed[-1][1]} messages (publisher sequence gaps or its queue "
                        "full): see logs/recorder.log")
    bag = run_dir / "bag"
    if not (bag / "metadata.yaml").exists() and not failed:
        full = _full_disk(bag)
        problems.append(f"the bag was not finished (no metadata.yaml{full}): `par4 bag recover {bag}"
                        f"{' -o <a folder on another disk>' if full else ''}`")
    if code not in (0, None) and not problems:
        problems.append(f"the recorder exited with code {code}")
    return problems


def _full_disk(path: Path) -> str:
    """', its disk is full (N kB free)' when the bag's file system has almost no room left (its log may
    then have lost the recorder's own words), else ''."""
    try:
        free = shutil.disk_usage(path if path.exists() else path.parent).free
    except OSError:
        return ""
    return f"; its disk is full, {free // 1024} kB free" if free < FULL_DISK_BYTES else ""
