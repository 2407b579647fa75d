"""`par4 demo` says when its bag is incomplete (par4_bringup.bag_health), from the run folder."""

from __future__ import annotations

import json

from par4_bringup.bag_health import BAG_INCOMPLETE_EXIT, bag_problems
from par4_bringup.commands.demo import _with_bag_check


def _run(tmp_path, log: str, code: int | None = 0, metadata: bool = True, record: bool = True):
    (tmp_path / "logs").mkdir()
    (tmp_path / "bag").mkdir()
    (tmp_path / "logs" / "recorder.log").write_text(log)
    if metadata:
        (tmp_path / "bag" / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    (tmp_path / "run.json").write_text(json.dumps({"config": {"record": record}, "exit_codes": {"recorder": code}}))
    return tmp_path


CLOSED = ("[INFO] [1.0] [recorder]: bag closed: runs/x/bag ({n} messages, {d} drops seen, longest reception "
          "to disk 90 ms)")


def test_a_complete_bag_has_no_problem(tmp_path):
    run = _run(tmp_path, CLOSED.format(n=5000, d=0))
    assert bag_problems(run) == []
    assert _with_bag_check(str(run), 0) == 0


def test_drops_failures_and_unfinished_bags_are_reported(tmp_path, capsys):
    (tmp_path / "a").mkdir()
    run = _run(tmp_path / "a", CLOSED.format(n=4000, d=2506))
    assert any("dropped 2506 messages" in p for p in bag_problems(run))
    assert _with_bag_check(str(run), 0) == BAG_INCOMPLETE_EXIT
    assert "BAG INCOMPLETE: the recorder dropped 2506" in capsys.readouterr().err
    assert _with_bag_check(str(run), 1) == 1  # the loop's own failure code wins
    (tmp_path / "b").mkdir()
    full = _run(tmp_path / "b", "[ERROR] [2.0] [recorder]: writing the bag failed, recording stops: [Errno 28] "
                "No space left on device\n" + CLOSED.format(n=10, d=0), code=1)
    assert any("No space left on device" in p for p in bag_problems(full))
    (tmp_path / "c").mkdir()
    killed = _run(tmp_path / "c", "", code=-9, metadata=False)
    assert any("par4 bag recover" in p for p in bag_problems(killed))
    (tmp_path / "d").mkdir()
    assert bag_problems(_run(tmp_path / "d", "", metadata=False, record=False)) == []


def test_a_full_disk_is_said_once_with_the_recover_command(tmp_path, monkeypatch, capsys):
    import shutil
    from collections import namedtuple

    line = ("[ERROR] [2.0] [recorder]: writing the bag failed, recording stops: [Errno 28] No space left on device "
            "(the disk is full); 752 messages up to 04:02:05.441 UTC are on disk in runs/x/bag/bag_0.mcap, later ones "
            "are not recorded; `par4 bag recover runs/x/bag -o <a folder on another disk>` rebuilds the bag\n"
            "recorder_node: error: the bag runs/x/bag is not finished: write error ([Errno 28] No space left on "
            "device): 752 messages on disk, the 21 received after them not recorded\n")
    (tmp_path / "a").mkdir()
    run = _run(tmp_path / "a", line, code=1, metadata=False)
    assert _with_bag_check(str(run), 0) == BAG_INCOMPLETE_EXIT
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "752 messages up to" in err[0] and "-o <a folder on another disk>" in err[0]
    # the log itself lost to the full disk: the free space says it
    Usage = namedtuple("Usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda _p: Usage(1 << 20, 1 << 20, 0))
    (tmp_path / "b").mkdir()
    problems = bag_problems(_run(tmp_path / "b", "", code=1, metadata=False))
    assert problems == [f"the bag was not finished (no metadata.yaml; its disk is full, 0 kB free): `par4 bag "
                        f"recover {tmp_path / 'b' / 'bag'} -o <a folder on another disk>`"]
