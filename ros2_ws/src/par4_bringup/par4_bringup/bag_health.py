"""Is the bag of a demo run complete? What the recorder dropped or failed on, from the run folder.

`par4 demo` calls :func:`bag_problems` after the processes have stopped and prints each problem
on one prominent line (exit code 3 when the loop itself succeeded): a bag that misses messages or
could not be finished is never reported as a clean run.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

__all__ = ["bag_problems", "BAG_INCOMPLETE_EXIT"]

BAG_INCOMPLETE_EXIT = 3  # `par4 demo`: the loop reached its goal but the bag is incomplete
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
    for m in _FAILED.finditer(log):
        problems.append(f"the recorder stopped writing: {m.group(1).strip()}")
    for m in _ERROR.finditer(log):
        problems.append(f"recorder error: {m.group(1).strip()}")
    closed = _CLOSED.findall(log)
    if closed and int(closed[-1][1]) > 0:
        problems.append(f"the recorder dropped {closed[-1][1]} messages (publisher sequence gaps or its queue "
                        "full): see logs/recorder.log")
    if not (run_dir / "bag" / "metadata.yaml").exists():
        problems.append(f"the bag was not finished (no metadata.yaml): `par4 bag recover {run_dir / 'bag'}`")
    if code not in (0, None) and not problems:
        problems.append(f"the recorder exited with code {code}")
    return problems
