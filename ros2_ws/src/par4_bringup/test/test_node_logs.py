"""node_logs: the nodes' exit counts read back from their logs (a warning's count is not the total)."""

from par4_bringup.node_logs import loop_lost, loop_skipped, node_log_counts


def test_exit_lines_are_read_and_warnings_ignored(tmp_path):
    (tmp_path / "sim.log").write_text(
        "[WARN] [1.0] [par4_sim]: 600 ms behind the camera schedule (over 0.5 s): 150 frames skipped (150 in all)\n"
        "[par4_sim] published 1663 frames and 3325 joint states in 6.7 s (3325 publishing events), "
        "150 frames skipped\n")
    (tmp_path / "vision.log").write_text(
        "[WARN] [1.0] [vision_node]: 3 images lost before the vision (3 in all; publisher sequence gaps): ...\n"
        "[par4_vision] answered 1577 images (2 with no valid edge), 0.295 ms per image, 19 images lost before "
        "the vision (sequence gaps), 7 skipped as older than max_image_age, 11 skipped for a newer image\n")
    (tmp_path / "servo.log").write_text(
        "[WARN] [1.0] [servo_node]: 4 edges messages lost before the servo (4 in all; ...): its queue overflowed\n"
        "[par4_servo] answered 1546 edges messages, 5 lost before the servo (sequence gaps), 3 skipped for newer "
        "edges\n")
    c = node_log_counts(tmp_path)
    assert c["sim"] == {"frames": 1663, "joint_states": 3325, "seconds": 6.7, "frames_skipped": 150}
    assert c["vision"]["images_lost"] == 19 and c["vision"]["images"] == 1577
    assert c["servo"] == {"edges": 1546, "edges_lost": 5, "edges_skipped": 3}
    assert c["vision"]["images_superseded"] == 11
    assert loop_lost(c) == 150 + 19 + 5
    assert loop_skipped(c) == 7 + 11 + 3 and loop_skipped({}) == 0


def test_a_node_without_its_exit_line_gives_no_total(tmp_path):
    (tmp_path / "sim.log").write_text("[par4_sim] published 10 frames and 20 joint states in 1.0 s, 0 frames skipped\n")
    (tmp_path / "vision.log").write_text("killed\n")
    c = node_log_counts(tmp_path)
    assert "vision" not in c and loop_lost(c) is None


def test_the_views_exit_line_is_read(tmp_path):
    (tmp_path / "view.log").write_text(
        "[INFO] [par4_view]: Foxglove WebSocket server on ws://127.0.0.1:8765\n"
        "[par4_view] view: image 812 received, 271 sent, 541 skipped, 0 unwatched, 9 lost; "
        "edges 820 received, 820 sent, 0 skipped, 0 unwatched, 1 lost\n")
    assert node_log_counts(tmp_path)["view"] == {"images_received": 812, "images_sent": 271, "images_skipped": 541,
                                                 "images_unwatched": 0, "images_lost": 9}
