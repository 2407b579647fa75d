"""The small launcher of `par4 demo` and the tests (par4_runtime.processes)."""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

from par4_runtime.processes import NodeProcess, ros_args, wait_for

_PRINT_NICE_THEN_WAIT = (
    "import os, signal, sys, time\n"
    "print(os.nice(0), flush=True)\n"
    "signal.signal(signal.SIGINT, lambda *_: sys.exit(0))\n"
    "time.sleep(30)\n"
)


def _run(niceness: int, tmp_path) -> tuple[str, int | None]:
    p = NodeProcess(f"n{niceness}", [sys.executable, "-c", _PRINT_NICE_THEN_WAIT], os.environ, tmp_path,
                    niceness=niceness).start()
    try:
        wait_for(lambda: bool(p.log_text().strip()) or not p.alive(), timeout=10.0)
    finally:
        code = p.stop(timeout=5.0)
    return p.log_text().strip(), code


def test_niceness_lowers_the_priority_of_the_started_process_only(tmp_path):
    base = os.nice(0)
    text, code = _run(7, tmp_path)
    assert text == str(min(base + 7, 19))
    assert code == 0  # stopped by SIGINT, exited cleanly
    assert os.nice(0) == base  # the parent is untouched
    text, _ = _run(0, tmp_path)
    assert text == str(base)


def test_stop_escalates_to_sigkill_for_a_process_that_ignores_sigint_and_sigterm(tmp_path):
    code = "import signal, time\nfor s in (signal.SIGINT, signal.SIGTERM): signal.signal(s, signal.SIG_IGN)\n" \
           "print('up', flush=True)\ntime.sleep(30)\n"
    p = NodeProcess("stubborn", [sys.executable, "-c", code], os.environ, tmp_path).start()
    assert wait_for(lambda: "up" in p.log_text(), timeout=10.0)
    assert p.stop(timeout=0.5) == -signal.SIGKILL


def test_ros_args_quote_strings_and_lists_for_yaml():
    args = ros_args({"mode": "lockstep", "rate": 250.0, "pose": [0.0, 0.1], "flag": True, "s": "it's"})
    assert args[0] == "--ros-args"
    assert "mode:='lockstep'" in args and "rate:=250.0" in args and "pose:=[0.0,0.1]" in args
    assert "flag:=true" in args and "s:='it''s'" in args


def test_demo_asks_sched_fifo_for_the_loop_nodes_in_realtime_only():
    import numpy as np

    from par4_bringup.demo import LOOP_RT_PRIORITY, SERVO_RT_ABOVE_LOOP, DemoConfig, node_parameters
    from par4_description.params import load_params
    from par4_runtime.ros_main import REALTIME_PRIORITY

    params, pose = load_params(), np.array([0.0, 0.0, -0.9, 0.0])
    rt = node_parameters(DemoConfig(mode="realtime"), params, pose, pose, Path("bag"))
    # the servo above the sim and the vision: its watchdog timer preempts them
    assert {n: p.get(REALTIME_PRIORITY) for n, p in rt.items()} == {
        "sim": LOOP_RT_PRIORITY, "vision": LOOP_RT_PRIORITY, "servo": LOOP_RT_PRIORITY + SERVO_RT_ABOVE_LOOP,
        "recorder": None}
    top = node_parameters(DemoConfig(mode="realtime", rt_priority=95), params, pose, pose, Path("bag"))
    assert top["servo"][REALTIME_PRIORITY] == 99 and top["vision"][REALTIME_PRIORITY] == 95
    off = node_parameters(DemoConfig(mode="realtime", rt_priority=0), params, pose, pose, Path("bag"))
    lock = node_parameters(DemoConfig(mode="lockstep"), params, pose, pose, Path("bag"))
    assert not any(REALTIME_PRIORITY in p for cfg in (off, lock) for p in cfg.values())


def test_the_demo_records_one_camera_image_in_n():
    import numpy as np
    import pytest

    from par4_bringup.demo import DemoConfig, node_parameters
    from par4_bringup.demo_args import check_demo_config
    from par4_description.params import load_params

    params, pose = load_params(), np.array([0.0, 0.0, -0.9, 0.0])

    def recorder(**kw):
        return node_parameters(DemoConfig(**kw), params, pose, pose, Path("bag"))["recorder"]

    assert recorder(mode="realtime")["image_every"] == 1 and recorder(mode="lockstep")["image_every"] == 1
    assert recorder(mode="realtime", record_image_every=4)["image_every"] == 4
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="--record-image-every"):
            check_demo_config(DemoConfig(record_image_every=bad), params, pose, pose)


def test_a_demo_config_of_whole_numbers_gives_the_sim_doubles():
    """rclpy refuses an INTEGER for a DOUBLE parameter: the sim would exit 2 on camera_rate=100."""
    import numpy as np

    from par4_bringup.demo import DemoConfig, node_parameters
    from par4_description.params import load_params

    pose = np.array([0.0, 0.0, -0.9, 0.0])
    sim = node_parameters(DemoConfig(camera_rate=100, noise=8), load_params(), pose, pose, Path("bag"))["sim"]
    assert type(sim["camera_rate"]) is float and type(sim["noise_sigma"]) is float


def test_the_realtime_demo_starts_the_camera_once_the_loop_is_up_or_a_node_died():
    from par4_bringup.demo_nodes import wait_for_loop

    class Group:
        def __init__(self, dead):
            self._dead = dead

        def dead(self):
            return self._dead

    calls = []

    def ready_on_third():
        calls.append(1)
        return len(calls) >= 3

    assert wait_for_loop(ready_on_third, Group([]), timeout=5.0, period=0.01) and len(calls) == 3
    assert not wait_for_loop(lambda: False, Group(["vision"]), timeout=5.0, period=0.01)  # a dead node: no wait
    assert not wait_for_loop(lambda: False, Group([]), timeout=0.05, period=0.01)  # the timeout: started anyway
