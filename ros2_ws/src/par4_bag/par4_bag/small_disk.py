"""A small file system of a given size, for full-disk tests and the fault campaign (no rclpy).

A real ``ENOSPC``: a tmpfs mounted for the time of the ``with`` block (needs root or
CAP_SYS_ADMIN; :class:`SmallDiskError` otherwise, so that a test can skip).
"""

from __future__ import annotations

import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["SmallDiskError", "small_disk"]


class SmallDiskError(RuntimeError):
    """No small file system can be mounted here."""


@contextmanager
def small_disk(where: str | Path, size_kb: int) -> Iterator[Path]:
    """Mount a tmpfs of ``size_kb`` kB at ``where`` (created) for the block; unmounted after."""
    where = Path(where)
    where.mkdir(parents=True, exist_ok=True)
    try:
        p = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={int(size_kb)}k", "tmpfs", str(where)],
                           capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise SmallDiskError(f"cannot mount a tmpfs at {where}: {exc}") from None
    if p.returncode != 0:
        raise SmallDiskError(f"cannot mount a tmpfs at {where}: {p.stderr.strip() or p.returncode}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], capture_output=True, timeout=30)
