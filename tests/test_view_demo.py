"""`par4 demo --view`: a lockstep run served to a Foxglove WebSocket client while it runs (localhost)."""

from __future__ import annotations

import json
import socket
import threading
import time
from pathlib import Path

import pytest

from par4_bringup.demo import DemoConfig, run_demo
from par4_bringup.foxglove_view import TOPICS
from par4_bringup.node_logs import node_log_counts
from par4_bringup.view_client import Client, annotation_lines, check_image

pytestmark = [pytest.mark.ros, pytest.mark.slow]
def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_demo_view_serves_the_run_to_a_client(tmp_path):
    port = free_port()
    box: dict = {}
    done = threading.Event()

    def client() -> None:  # until the view is up, however long the nodes take to start on a loaded machine
        while not done.is_set() and "client" not in box:
            try:
                box["client"] = Client(port)
            except OSError:
                time.sleep(0.2)

    thread = threading.Thread(target=client, daemon=True)
    thread.start()
    try:
        result = run_demo(DemoConfig(scenario="rotation", mode="lockstep", timeout=150.0, output=str(tmp_path),
                                     quiet=True, report=False, view_port=port))
    finally:
        done.set()
    thread.join(timeout=5)
    c = box.get("client")
    assert c is not None, "no connection to the view"
    c.close()
    assert result.outcome in ("converged", "settled"), result
    got = c.messages
    frames = result.statuses  # one status per frame in lockstep
    images, states = got.get(TOPICS["image"], []), got.get(TOPICS["servo"], [])
    # the client connects while the nodes start: it may miss the first frames, not the run
    print(f"view: {len(images)} images, {len(states)} states, {len(got.get(TOPICS['annotations'], []))} "
          f"annotations received for {frames} frames in {result.wall_time:.1f} s")
    assert len(states) >= 0.8 * frames, (len(states), frames)
    # images: best effort, queue 2, the view at nice 10: under load it loses some before it, and
    # counts them (its exit line); it sends every one it takes (lockstep: image_every 1)
    view = node_log_counts(Path(result.run_dir) / "logs")["view"]
    print(f"view node: {view}")
    assert view["images_received"] + view["images_lost"] >= 0.8 * frames, (view, frames)
    assert view["images_skipped"] == 0 and view["images_sent"] + view["images_unwatched"] == view["images_received"]
    assert frames // 4 <= len(images) <= view["images_sent"], (len(images), view)
    assert {check_image(p) for _t, p in images[:5]} == {(640, 480)}
    assert len(got[TOPICS["annotations"]]) >= 0.8 * frames
    assert any(annotation_lines(p) for _t, p in got[TOPICS["annotations"]][-5:])
    last = json.loads(states[-1][1])
    assert last["state"] in ("CONVERGED", "SERVOING", "HOLDING") and last["error_norm"] < 1e-2
    assert got.get(TOPICS["tf"]) and got.get(TOPICS["markers"])
