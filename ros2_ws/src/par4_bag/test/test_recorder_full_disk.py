"""A full disk (a real ENOSPC: a small tmpfs) under the recorder node and the bag writer: the
recorder says what it kept and stops, loses nothing of what it had written, `par4 bag recover`
rebuilds the bag elsewhere; a disk full from the start is a one-line refusal."""

from __future__ import annotations

import os
import subprocess
import sys
from collections import defaultdict

import pytest

from par4_bag.mcap_writer import BagWriteError, BagWriter
from par4_bag.reader import open_bag
from par4_bag.small_disk import SmallDiskError, small_disk
from par4_runtime.processes import NodeProcess, find_executable, ros_args, wait_for
from par4_runtime.ros_env import ros_env

ON_DISK = r"writing the bag failed, recording stops: \[Errno 28\] No space left on device \(the disk is full\); " \
          r"(\d+) messages up to"


@pytest.fixture
def disk(tmp_path):
    try:
        with small_disk(tmp_path / "disk", 400) as d:
            yield d
    except SmallDiskError as exc:
        if os.geteuid() == 0:  # root can mount a tmpfs: a failure here is a failure, not a skip
            raise
        pytest.skip(f"a full disk needs a small tmpfs, which only root can mount: {exc}")


def _fill(path):
    with open(path, "wb") as f, pytest.raises(OSError):
        while True:
            f.write(b"\0" * 65536)
            f.flush()


def test_a_disk_full_from_the_start_is_a_one_line_refusal(disk):
    _fill(disk / "filler")
    with pytest.raises(BagWriteError, match="No space left on device"):
        BagWriter(disk / "bag", custom_data={"a": "b" * 10000})


@pytest.mark.ros
def test_the_recorder_on_a_disk_that_fills_keeps_what_it_wrote(tmp_path, disk):
    import re

    env = ros_env()
    bag = disk / "bag"
    params = {"output_dir": str(bag), "include_regex": "^/(camera/image_raw|servo/status|joint_states)$",
              "stats_period": 0.0}
    rec = NodeProcess("recorder", [find_executable("recorder_node"), *ros_args(params)], env, tmp_path).start()
    pub = NodeProcess("publisher", [sys.executable, "-m", "par4_bag.synthetic", "--frames", "3000", "--rate", "250",
                                    "--wait-for", "image,status"], env, tmp_path).start()
    try:
        assert wait_for(lambda: not rec.alive(), 90), "the recorder kept running on a full disk"
    finally:
        pub.stop()
    code = rec.stop()
    log = rec.log_text()
    assert code == 1, log
    m = re.search(ON_DISK, log)
    assert m, log
    on_disk = int(m.group(1))
    assert on_disk > 0
    assert f"the bag {bag} is not finished" in log
    assert "Traceback" not in log
    # in place: no room for the rebuilt bag; one line, nothing left behind on the full disk
    p = subprocess.run([sys.executable, "-m", "par4_bringup.cli", "bag", "recover", str(bag)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "No space left on device" in p.stderr and "Traceback" not in p.stderr
    assert sorted(x.name for x in bag.iterdir()) == ["bag_0.mcap"]
    out = tmp_path / "recovered"
    p = subprocess.run([sys.executable, "-m", "par4_bringup.cli", "bag", "recover", str(bag), "-o", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    b = open_bag(out)
    assert b.complete and b.message_count >= on_disk
    seqs = defaultdict(list)  # every topic from its first message on, without a hole
    for msg in b.messages():
        seqs[msg.topic].append(msg.sequence)
    assert set(seqs) == {"/camera/image_raw", "/servo/status", "/joint_states"}
    for topic, s in seqs.items():
        s.sort()
        assert s == list(range(s[0], s[0] + len(s))), topic
