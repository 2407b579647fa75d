"""The nodes' process environment: defined in :mod:`par4_description.ros_env` (see processes.py)."""

from par4_description.ros_env import FASTDDS_PROFILE, free_domain_id, ros_env

__all__ = ["FASTDDS_PROFILE", "free_domain_id", "ros_env"]
