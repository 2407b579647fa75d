"""The report of a synthetic run whose answers are known (decay rate = gain, latencies 1/2/3 ms)."""

import json
import math
import shutil

import numpy as np
import pytest

from par4_bag import synthetic
from par4_bag.reader import open_bag
from par4_bag.report import FIGURES, ReportError, make_report
from par4_bag.report_figures import line_in_image
from par4_bag.report_load import load_run, parse_goal
from par4_bag.report_stats import fit_decay, frame_gaps, late_frames
from par4_description import names

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def run_bag(tmp_path_factory):
    return synthetic.write_bag(tmp_path_factory.mktemp("run") / "bag", frames=60, rate=50.0)


def test_latencies_are_the_publishers_not_a_recorder_behind_the_loop(tmp_path):
    """A recorder 2 s behind takes each frame's messages in batches: the latencies stay 1/2/3 ms."""
    late = synthetic.write_bag(tmp_path / "late", frames=60, rate=50.0, recorder_behind=2.0)
    m = next(iter(open_bag(late).messages(topics=["/leg_edges"])))
    assert m.log_time - m.publish_time > 2e9  # the bag's receive times are late
    lat = make_report(open_bag(late), tmp_path / "rep").summary["latency"]
    assert {k: (v["median_ms"], v["max_ms"]) for k, v in lat.items()} == {
        "edges": (pytest.approx(1.0), pytest.approx(1.0)), "status": (pytest.approx(2.0), pytest.approx(2.0)),
        "commands": (pytest.approx(3.0), pytest.approx(3.0))}


def test_every_figure_and_both_tables(run_bag, tmp_path):
    result = make_report(open_bag(run_bag), tmp_path / "rep")
    for name in FIGURES:
        assert (tmp_path / "rep" / name).read_bytes()[:8] == PNG, name
    summary = json.loads((tmp_path / "rep" / "summary.json").read_text())
    assert summary == json.loads(json.dumps(result.summary, default=float))
    md = (tmp_path / "rep" / "summary.md").read_text()
    assert "| fitted decay rate [1/s] | 2 |" in md
    # ||e|| = 0.5 exp(-2 t): the fitted rate is the gain
    assert summary["servo"]["decay_rate_fit_per_s"] == pytest.approx(synthetic.GAIN, rel=1e-6)
    assert summary["servo"]["initial_error_norm"] == pytest.approx(0.5)
    # write_bag logs the k-th message of a frame (k + 1) ms after its stamp, in the order joints,
    # image (2 ms), edges (3 ms), status (4 ms), command (5 ms): image -> edges 1 ms, -> status 2, -> command 3
    lat = summary["latency"]
    assert lat["edges"]["median_ms"] == pytest.approx(1.0)
    assert lat["status"]["median_ms"] == pytest.approx(2.0)
    assert lat["commands"]["median_ms"] == pytest.approx(3.0)
    # pose = goal + (start - goal) exp(-2 t): initial error |start - goal| = 150 mm, 20 deg
    pe = summary["pose_error"]
    assert pe["reference"].startswith("goal (bag metadata")
    assert pe["initial_position_mm"] == pytest.approx(150.0, rel=1e-6)
    assert pe["initial_theta_deg"] == pytest.approx(-20.0, rel=1e-6)
    t_end = 59 / 50
    assert pe["final_position_mm"] == pytest.approx(150.0 * math.exp(-2 * t_end), rel=1e-6)
    assert summary["frames"] == {"images": 60, "period_s": pytest.approx(0.02), "missing_frames": 0,
                                 "late_frames": 0, "images_without_edges": 0, "edges_without_status": 0}


def test_the_goal_the_servo_published_is_found_in_the_bag(run_bag):
    """s* comes from servo/desired_edges (what the servo publishes), not from the model at the goal."""
    run = load_run(open_bag(run_bag))
    assert run.goal_edges_source == "/" + names.SERVO_DESIRED_EDGES
    np.testing.assert_array_equal(run.goal_edges[:, :3], np.array(synthetic.edges_at(0.0)))
    assert not [n for n in run.notes if "desired_edges" in n or "goal_edges" in n]


def test_goal_option_overrides_and_run_json(run_bag, tmp_path):
    r = make_report(open_bag(run_bag), tmp_path / "a", goal=[0.0, 0.0, -0.9, 0.0])
    assert r.summary["pose_error"]["initial_position_mm"] == pytest.approx(0.0, abs=1e-9)
    assert r.summary["goal_source"] == "--goal"
    # no goal in the metadata: run.json beside the bag
    bag2 = tmp_path / "run" / "bag"
    shutil.copytree(run_bag, bag2)
    meta = (bag2 / "metadata.yaml").read_text().replace("goal: 0.1 -0.1 -0.85 20.0", "other: x")
    (bag2 / "metadata.yaml").write_text(meta)
    (tmp_path / "run" / "run.json").write_text(json.dumps({"goal": [0.1, -0.1, -0.9, 20.0]}))
    r = make_report(open_bag(bag2), tmp_path / "b")
    assert r.summary["goal_source"].endswith("run.json")
    assert r.summary["pose_error"]["initial_position_mm"] == pytest.approx(math.hypot(100, 100), rel=1e-6)
    with pytest.raises(ReportError, match="4 finite"):
        parse_goal([1, 2, 3])


def test_frame_drops_are_counted(tmp_path):
    stamps = np.array([0, 20, 40, 100, 120, 180]) * 1_000_000  # 20 ms period, 2 + 2 frames missing
    dt, period, missing = frame_gaps(stamps)
    assert period == pytest.approx(0.02) and missing == 4
    assert late_frames(dt, period) == 2


def test_a_late_frame_is_not_a_missing_one():
    stamps = np.array([0, 20, 40, 72, 80, 100, 120]) * 1_000_000  # frame 3 12 ms late, then on time
    dt, period, missing = frame_gaps(stamps)
    assert period == pytest.approx(0.02) and missing == 0 and late_frames(dt, period) == 1
    dt, period, missing = frame_gaps(np.delete(stamps, 3))  # the same frame absent
    assert missing == 1 and late_frames(dt, period) == 1


def test_decay_fit_and_line_clipping():
    t = np.linspace(0, 1, 20)
    rate, rms = fit_decay(t, 3.0 * np.exp(-1.5 * t))
    assert rate == pytest.approx(1.5) and rms < 1e-12
    assert fit_decay(t[:2], t[:2] + 1) is None
    # u = 100 (vertical line): from (100, 0) to (100, 240)
    u, v = line_in_image(np.array([1.0, 0.0, -100.0]), 320, 240)
    assert sorted(u) == [100, 100] and sorted(v) == [0, 240]
    assert line_in_image(np.array([1.0, 0.0, -1000.0]), 320, 240) is None


def test_a_bag_without_the_run_topics_still_gives_every_figure(tmp_path):
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from par4_bag.mcap_writer import BagWriter
    from par4_bag.msgdefs import definition

    w = BagWriter(tmp_path / "b")
    w.add_topic("/chatter", definition("std_msgs/msg/String"))
    w.write("/chatter", serialize_message(String(data="x")), 1)
    w.close()
    r = make_report(open_bag(tmp_path / "b"), tmp_path / "rep")
    assert sorted(r.figures) == sorted(FIGURES)
    assert any("servo/status" in n for n in r.summary["notes"])


def test_undecodable_messages_are_counted_and_the_rest_reported(run_bag, tmp_path):
    from par4_bag.mcap_writer import BagWriter
    from par4_bag.msgdefs import definition

    src = open_bag(run_bag)
    w = BagWriter(tmp_path / "b")
    for t in src.topics.values():
        w.add_topic(t.name, definition(t.type_name))
    n = 0
    for m in src.messages():
        data = m.data
        if m.topic == "/servo/status":
            n += 1
            data = b"\x00\x01\x00\x00\xff" if n % 2 else data  # every other status is garbage
        w.write(m.topic, data, m.log_time)
    w.close()
    r = make_report(open_bag(tmp_path / "b"), tmp_path / "rep")
    assert any("could not be decoded" in n and "/servo/status" in n for n in r.summary["notes"])
    assert r.summary["servo"]["cycles"] == 30 and sorted(r.figures) == sorted(FIGURES)
