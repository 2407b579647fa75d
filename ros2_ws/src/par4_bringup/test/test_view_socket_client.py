"""The lean socket client (``view_socket_client``) gets what the ``websockets`` client gets from
the same view: every message, its log time and its bytes, frames of each length encoding."""

from __future__ import annotations

import struct
import time

import numpy as np
from rclpy.serialization import serialize_message

from par4_bringup.foxglove_view import TOPICS, LoopView
from par4_bringup.view_client import Client, check_image
from par4_bringup.view_socket_client import SocketClient
from par4_description import names
from par4_interfaces.msg import ServoStatus
from par4_runtime.image_cdr import STAMP_OFFSET, encode_image_prefix


def _images(n: int, width: int, height: int) -> list[bytes]:
    prefix = bytearray(encode_image_prefix(names.CAMERA_FRAME, height, width, "mono8", width))
    rng = np.random.default_rng(0)
    out = []
    for k in range(n):
        struct.pack_into("<iI", prefix, STAMP_OFFSET, 1_700_000_000, k * 1000)
        out.append(bytes(prefix) + rng.integers(0, 255, width * height, dtype=np.uint8).tobytes())
    return out


def test_the_socket_client_gets_what_the_websockets_client_gets():
    view = LoopView(port=0, message_backlog=10000)
    lean = SocketClient(view.port)
    full = lean_keep0 = None
    try:
        full = Client(view.port)
        lean_keep0 = SocketClient(view.port, keep=0)  # counts and times only
        for c in (lean, full, lean_keep0):
            c.wait_subscribed(len(TOPICS))
        # 640 x 480 (a 64-bit length), 100 x 100 (16-bit), 8 x 8 (7-bit) images
        images = _images(5, 640, 480) + _images(5, 100, 100) + _images(5, 8, 8)
        for k, data in enumerate(images):
            view.image_cdr(data)
            status = ServoStatus(state=1, error_norm=1.0 / (k + 1), joint_velocities=[0.1 * k] * 4)
            status.header.stamp.sec, status.header.stamp.nanosec = 1_700_000_000, k * 1000
            view.status_cdr(serialize_message(status))
        view.publish_stats()
        time.sleep(1.0)
    finally:
        for c in (lean, full, lean_keep0):
            if c is not None:
                c.close()
        view.stop()
    assert lean.error is None and lean.thread.is_alive() is False
    for topic in (TOPICS["image"], TOPICS["servo"]):
        assert list(lean.messages[topic]) == list(full.messages[topic]) and len(lean.messages[topic]) == 15
        assert lean_keep0.log_times[topic] == lean.log_times[topic] and not lean_keep0.messages[topic]
    assert [p for _t, p in lean.messages[TOPICS["image"]]] == images
    assert {check_image(p) for _t, p in lean.messages[TOPICS["image"]]} == {(640, 480), (100, 100), (8, 8)}
    assert lean.view_stats == full.view_stats == lean_keep0.view_stats
    assert lean.view_stats["image"]["sent"] == 15
    assert lean.channels_by_topic() == full.channels_by_topic()
    assert lean.cpu_s > 0


def test_the_socket_client_refuses_a_server_that_is_not_websocket():
    import socket
    import threading

    import pytest

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)

    def answer() -> None:
        conn, _ = srv.accept()
        conn.recv(4096)
        conn.sendall(b"HTTP/1.1 200 OK\r\nContent-Length: 0\r\n\r\n")
        conn.close()

    threading.Thread(target=answer, daemon=True).start()
    with pytest.raises(ConnectionError, match="not a WebSocket upgrade"):
        SocketClient(srv.getsockname()[1])
    srv.close()
