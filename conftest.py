"""Test isolation for every test run: a unique ROS domain, discovery on this host only.

Set before any test imports rclpy, and inherited by every node process a test starts.
"""

import os

from par4_runtime.ros_env import free_domain_id, ros_env

_domain = int(os.environ.get("PAR4_TEST_DOMAIN_ID", 0)) or free_domain_id()
os.environ.update(ros_env(domain_id=_domain))


def pytest_report_header(config):
    return f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} (discovery: LOCALHOST)"
