"""The recorder's promise after SIGKILL, with both cores loaded: at most its flush period (0.2 s)
of messages lost, and `par4 bag recover` rebuilds the rest."""

from __future__ import annotations

import importlib.util
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from par4_bag.reader import open_bag
from par4_runtime.processes import wait_for
from par4_runtime.ros_env import ros_env

pytestmark = pytest.mark.ros


def _helpers():
    spec = importlib.util.spec_from_file_location("_recorder_ros", Path(__file__).with_name("test_recorder_ros.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_h = _helpers()
FLUSH_PERIOD = 0.2  # the recorder's default


def test_sigkill_with_both_cores_loaded_loses_at_most_the_flush_period(tmp_path):
    profile = tmp_path / "udp.xml"  # UDP only: a killed process leaves its shared-memory files behind
    profile.write_text(_h.UDP_ONLY)
    env = ros_env(base={**ros_env(), "FASTDDS_DEFAULT_PROFILES_FILE": str(profile),
                        "FASTRTPS_DEFAULT_PROFILES_FILE": str(profile)})
    bag = tmp_path / "bag"
    rec = _h.recorder(tmp_path, bag, env=env, include_regex="^/(camera/image_raw|servo/status|joint_states)$")
    pub = _h.publisher(tmp_path, "--frames", "2000", "--rate", "250", "--wait-for", "image,status", env=env)
    load = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]  # both cores
    try:
        assert wait_for(lambda: "subscribed to /servo/status" in rec.log_text(), 30), rec.log_text()
        assert wait_for(lambda: (bag / "bag_0.mcap").exists() and (bag / "bag_0.mcap").stat().st_size > 50_000, 30)
        time.sleep(1.5)
        rec.send(signal.SIGKILL)
        killed_at = time.time_ns()
        assert wait_for(lambda: not rec.alive(), 10)
    finally:
        for p in load:
            p.kill()
            p.wait()
        pub.stop()
        rec.stop()
    p = subprocess.run([sys.executable, "-m", "par4_bringup.cli", "bag", "recover", str(bag)], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    b = open_bag(bag)
    assert b.complete
    last = max(m.log_time for m in b.messages())
    loss = (killed_at - last) * 1e-9
    print(f"last recovered message {loss * 1e3:.0f} ms before the SIGKILL ({b.message_count} messages kept)")
    assert loss <= FLUSH_PERIOD, f"lost {loss:.3f} s > flush period {FLUSH_PERIOD} s"
