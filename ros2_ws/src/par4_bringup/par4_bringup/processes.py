"""Node processes for the bring-up: defined in :mod:`par4_description.processes`, the lowest
package, so that every package's tests can start nodes without depending on par4_bringup."""

from par4_description.processes import NodeProcess, ProcessGroup, find_executable, ros_args, wait_for

__all__ = ["NodeProcess", "ProcessGroup", "find_executable", "ros_args", "wait_for"]
