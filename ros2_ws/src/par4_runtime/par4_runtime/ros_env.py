"""The process environment every Par4 node runs in (domain, discovery, Fast DDS profile)."""

from __future__ import annotations

import os
import random
from importlib.resources import files
from pathlib import Path

FASTDDS_PROFILE = Path(str(files("par4_runtime") / "config" / "fastdds.xml"))


def ros_env(domain_id: int | None = None, base: dict[str, str] | None = None) -> dict[str, str]:
    """Return an environment for a Par4 process.

    ``domain_id`` None keeps ``ROS_DOMAIN_ID`` from ``base`` (default ``os.environ``). Discovery is
    limited to this host and the Fast DDS profile with a large shared-memory segment is set, unless
    the caller already chose a profile.
    """
    env = dict(os.environ if base is None else base)
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    profile = env.get("FASTDDS_DEFAULT_PROFILES_FILE") or env.get("FASTRTPS_DEFAULT_PROFILES_FILE")
    profile = profile or str(FASTDDS_PROFILE)
    env["FASTDDS_DEFAULT_PROFILES_FILE"] = profile
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = profile
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def free_domain_id(rng: random.Random | None = None) -> int:
    """Pick a domain id in [10, 99] for an isolated run (tests, demo)."""
    return (rng or random.Random()).randint(10, 99)
