"""The shared run-time parameter guard: NOT_SET and locked parameters refused with a reason."""

from __future__ import annotations

from rclpy.parameter import Parameter

from par4_runtime.param_guard import LOCK_PARAMETER, unset_or_locked


def test_not_set_is_refused_and_locked_names_too():
    assert unset_or_locked([Parameter("gain", value=2.0)]) is None
    why = unset_or_locked([Parameter("goal_pose", Parameter.Type.NOT_SET)])
    assert why is not None and why.startswith("goal_pose: cannot be unset")
    why = unset_or_locked([Parameter("gain", value=2.0), Parameter("watchdog_timeout", value=0.1)],
                          locked=("watchdog_timeout",))
    assert why is not None and "watchdog_timeout: locked" in why and LOCK_PARAMETER in why
    assert unset_or_locked([Parameter("gain", value=2.0)], locked=("watchdog_timeout",)) is None
