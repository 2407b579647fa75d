"""`bag recover` keeps every intact chunk of a damaged file, and leaves nothing when it cannot write."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from par4_bag.mcap_writer import BagWriter
from par4_bag.msgdefs import definition
from par4_bag.reader import open_bag
from par4_bag.recover import recover, salvage_records

T0 = 1_700_000_000_000_000_000
N = 400


def _bag(tmp_path, name="bag"):
    """A complete bag of N numbered messages in many small chunks."""
    w = BagWriter(tmp_path / name, chunk_size=2048, compression="zstd")
    w.add_topic("/chatter", definition("std_msgs/msg/String"))
    for k in range(N):
        w.write("/chatter", serialize_message(String(data=f"m{k:04d}" + "x" * 60)), T0 + k * 1000)
    w.close()
    return w.path


def _numbers(bag_path) -> list[int]:
    bag = open_bag(bag_path)
    return [int((m.log_time - T0) // 1000) for m in bag.messages(["/chatter"])]


def _chunk_offsets(path) -> list[int]:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return [c.chunk_start_offset for c in make_reader(f).get_summary().chunk_indexes]


def test_a_corrupt_chunk_is_skipped_every_intact_one_kept(tmp_path):
    path = _bag(tmp_path)
    offsets = _chunk_offsets(path)
    assert len(offsets) > 10
    data = bytearray(path.read_bytes())
    for k in (2, 7):  # flip bits inside the compressed data of chunks 2 and 7
        data[offsets[k] + 60] ^= 0xFF
        data[offsets[k] + 80] ^= 0x55
    killed = tmp_path / "killed"
    killed.mkdir()
    (killed / "killed_0.mcap").write_bytes(bytes(data[: offsets[-1] + 20]))  # and killed mid-chunk
    res = recover(killed, tmp_path / "out")
    kept = _numbers(tmp_path / "out")
    lost = sorted(set(range(N)) - set(kept))
    assert kept == sorted(kept) and len(set(kept)) == len(kept)
    # only the messages of the two damaged chunks and of the unfinished last one are missing
    per_chunk = N / len(offsets)
    assert 0 < len(lost) <= 3 * per_chunk + 2, (len(lost), per_chunk)
    assert sum("damaged record" in p for p in res.problems) == 2, res.problems
    assert any("incomplete" in p for p in res.problems), res.problems


def test_a_damaged_record_header_is_resynchronised(tmp_path):
    path = _bag(tmp_path)
    offsets = _chunk_offsets(path)
    data = bytearray(path.read_bytes())
    data[offsets[3] + 1: offsets[3] + 9] = (2**62).to_bytes(8, "little")  # chunk 3's length: impossible
    problems: list[str] = []
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    n = sum(1 for r in salvage_records(damaged, problems) if type(r).__name__ == "Message")
    assert any("damaged record header" in p for p in problems), problems
    assert N - 2 * N / len(offsets) <= n < N  # chunk 3 (and its message index) skipped, the rest read


def test_random_bit_flips_never_crash_and_flips_in_chunks_keep_most(tmp_path):
    """50 flipped bits anywhere: recover ends normally or with a BagError (a flip in both copies of a
    channel record loses that channel); 50 flipped bits inside 3 chunks: only those 3 chunks lost."""
    from par4_bag.reader import BagError

    path = _bag(tmp_path)
    clean = path.read_bytes()
    offsets = _chunk_offsets(path)
    rng = np.random.default_rng(0)
    for trial in range(10):
        data = bytearray(clean)
        inside = trial % 2 == 1
        hit = rng.choice(offsets[:-1], 3, replace=False)
        where = (rng.choice(hit, 50) + rng.integers(9, 200, 50)) if inside else rng.integers(8, len(data), 50)
        for i in where:
            data[int(i)] ^= 1 << int(rng.integers(0, 8))
        d = tmp_path / f"flip{trial}"
        d.mkdir()
        (d / "flip_0.mcap").write_bytes(bytes(data))
        try:
            recover(d, tmp_path / f"out{trial}")
            kept = _numbers(tmp_path / f"out{trial}")
        except BagError:
            assert not inside
            continue
        if inside:
            assert len(kept) >= N - 3 * N / len(offsets) - 3, (trial, len(kept), len(offsets))


def test_recover_to_a_place_it_cannot_write_is_one_line_and_leaves_nothing(tmp_path):
    """-o under a read-only folder (or, as root, under a regular file: root writes anywhere else)."""
    _bag(tmp_path)
    ro = tmp_path / "ro"
    ro.mkdir()
    target = ro / "out"
    if os.geteuid() == 0:
        (ro / "file").write_text("")
        target = ro / "file" / "out"
    ro.chmod(0o555)
    try:
        p = subprocess.run([sys.executable, "-m", "par4_bringup.cli", "bag", "recover", str(tmp_path / "bag"),
                            "-o", str(target)], capture_output=True, text=True, timeout=60)
        assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
        assert "Traceback" not in p.stderr and sorted(x.name for x in ro.iterdir()) in ([], ["file"])
    finally:
        ro.chmod(0o755)
