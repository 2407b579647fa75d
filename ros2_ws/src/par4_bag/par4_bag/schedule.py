"""Replay timing and topic selection, without ROS: when each recorded message is due.

A message logged at ``t`` (bag time, ns) is due at wall time

    due(t) = wall_0 + (t - bag_0) / rate + paused

where ``bag_0`` is the bag start plus the start offset, ``wall_0`` the monotonic time the replay
(or the current loop) began and ``paused`` the total time spent paused since. Jitter is the
publish time minus the due time.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np


class SelectionError(ValueError):
    """A topic selection names a topic the bag does not have, or a bad regex/remap."""


def select_topics(
    available: Iterable[str],
    topics: Iterable[str] | None = None,
    include: str | None = None,
    exclude: str | None = None,
) -> list[str]:
    """The topics to replay: an explicit list (each must exist), then include/exclude regexes (re.search)."""
    names = sorted(available)
    chosen = names
    if topics:
        wanted = [t if t.startswith("/") else "/" + t for t in topics]
        unknown = [t for t in wanted if t not in names]
        if unknown:
            raise SelectionError(f"topics not in the bag: {', '.join(unknown)} (the bag has: {', '.join(names)})")
        chosen = [t for t in names if t in wanted]
    try:
        if include:
            rx = re.compile(include)
            chosen = [t for t in chosen if rx.search(t)]
        if exclude:
            rx = re.compile(exclude)
            chosen = [t for t in chosen if not rx.search(t)]
    except re.error as exc:
        raise SelectionError(f"bad topic regex: {exc}") from None
    return chosen


def parse_remaps(items: Iterable[str]) -> dict[str, str]:
    """``['/a:=/b', 'c:=d']`` -> {'/a': '/b', '/c': '/d'}; SelectionError on a malformed item."""
    out: dict[str, str] = {}
    for item in items:
        src, sep, dst = item.partition(":=")
        if not sep or not src.strip() or not dst.strip():
            raise SelectionError(f"remap {item!r} is not FROM:=TO")
        src, dst = src.strip(), dst.strip()
        out[src if src.startswith("/") else "/" + src] = dst if dst.startswith("/") else "/" + dst
    return out


@dataclass
class ReplayClock:
    """Pause-aware mapping from bag time to monotonic wall time (see the module docstring)."""

    bag_0: int
    rate: float = 1.0
    now: Callable[[], float] = time.monotonic
    wall_0: float = 0.0
    paused_total: float = 0.0
    paused_since: float | None = None

    def __post_init__(self) -> None:
        if not self.rate > 0:
            raise ValueError(f"rate must be > 0, not {self.rate}")
        self.wall_0 = self.now()

    def restart(self, bag_0: int | None = None) -> None:
        """A new loop: the next message at ``bag_0`` is due now."""
        if bag_0 is not None:
            self.bag_0 = bag_0
        self.wall_0 = self.now()
        self.paused_total = 0.0
        if self.paused_since is not None:
            self.paused_since = self.wall_0

    def due(self, t_ns: int) -> float:
        return self.wall_0 + (t_ns - self.bag_0) / 1e9 / self.rate + self.paused_total

    def bag_time(self, wall: float | None = None) -> int:
        """The bag time [ns] that corresponds to ``wall`` (default now), frozen while paused."""
        wall = self.now() if wall is None else wall
        if self.paused_since is not None:
            wall = self.paused_since
        return self.bag_0 + int((wall - self.wall_0 - self.paused_total) * self.rate * 1e9)

    @property
    def paused(self) -> bool:
        return self.paused_since is not None

    def toggle_pause(self) -> bool:
        """Pause or resume; return True when now paused."""
        if self.paused_since is None:
            self.paused_since = self.now()
            return True
        self.paused_total += self.now() - self.paused_since
        self.paused_since = None
        return False


@dataclass
class JitterStats:
    """Publish time minus due time [s], over every published message."""

    samples: list[float] = field(default_factory=list)

    def add(self, late_s: float) -> None:
        self.samples.append(late_s)

    def summary(self) -> dict[str, float]:
        if not self.samples:
            return {"count": 0}
        a = np.abs(np.asarray(self.samples))
        return {
            "count": int(a.size),
            "mean_ms": float(a.mean() * 1e3),
            "p50_ms": float(np.percentile(a, 50) * 1e3),
            "p99_ms": float(np.percentile(a, 99) * 1e3),
            "max_ms": float(a.max() * 1e3),
        }


def qos_settings(offered: str) -> Mapping[str, object]:
    """Reliability and durability to offer on replay, from a recorded ``offered_qos_profiles``.

    Same rule as rosbag2: the recorded publishers' policies when they all agree, else reliable
    and volatile. Integers (bag versions < 9) and names (>= 9) are both read.
    """
    import yaml

    names = {"reliability": {1: "reliable", 2: "best_effort"}, "durability": {1: "transient_local", 2: "volatile"}}
    out = {"reliability": "reliable", "durability": "volatile"}
    try:
        profiles = yaml.safe_load(offered) if offered else []
    except yaml.YAMLError:
        return out
    if not isinstance(profiles, list) or not profiles:
        return out
    for key in ("reliability", "durability"):
        values = set()
        for p in profiles:
            v = p.get(key) if isinstance(p, dict) else None
            values.add(names[key].get(v, v) if isinstance(v, int) else str(v).lower())
        if len(values) == 1 and (v := values.pop()) in names[key].values():
            out[key] = v
    return out
