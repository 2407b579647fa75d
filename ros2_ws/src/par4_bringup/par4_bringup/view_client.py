"""A Foxglove WebSocket client (protocol ``foxglove.sdk.v1``) that subscribes to every channel a
server advertises and keeps what arrives: how the tests and ``benchmarks/e2e.py --view`` see the
live view as a user's Foxglove app would. Needs ``websockets``."""

from __future__ import annotations

import json
import struct
import threading
import time
from collections import deque

import numpy as np
from websockets.sync.client import connect

from par4_runtime.image_cdr import decode_image


def protobuf_fields(data: bytes) -> dict[int, list]:
    """Protocol-buffer wire format -> {field number: [values]} (varints as int, the rest as bytes)."""
    out: dict[int, list] = {}
    i = 0
    while i < len(data):
        key, i = _varint(data, i)
        field, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _varint(data, i)
        elif wire == 1:
            value, i = data[i:i + 8], i + 8
        elif wire == 2:
            n, i = _varint(data, i)
            value, i = data[i:i + n], i + n
        elif wire == 5:
            value, i = data[i:i + 4], i + 4
        else:
            raise ValueError(f"wire type {wire}")
        out.setdefault(field, []).append(value)
    return out


def _varint(data: bytes, i: int) -> tuple[int, int]:
    shift = value = 0
    while True:
        b = data[i]
        i += 1
        value |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            return value, i


STATS_TOPIC = "/par4/view"  # the view's own counts (par4_bringup.foxglove_view.TOPICS["stats"])


class ClientQueries:
    """What a test or benchmark asks of a client (this module's and ``view_socket_client``'s): both
    keep ``channels`` (id -> advertised channel), ``_subs`` (subscription id -> topic) and
    ``log_times`` (topic -> log times received)."""

    channels: dict[int, dict]
    _subs: dict[int, str]
    log_times: dict[str, list]

    def _subscribe_all(self, channels: list[dict]) -> str:
        """Record advertised ``channels`` and return the subscribe message for all of them."""
        subs = []
        for c in channels:
            sid = len(self._subs) + 1
            self.channels[c["id"]] = c
            self._subs[sid] = c["topic"]
            subs.append({"id": sid, "channelId": c["id"]})
        return json.dumps({"op": "subscribe", "subscriptions": subs})

    def channels_by_topic(self) -> dict[str, dict]:
        """The advertised channels (topic, encoding, schemaName, schema, ...) by topic."""
        return {c["topic"]: c for c in self.channels.values()}

    def count(self, topic: str) -> int:
        return len(self.log_times.get(topic, ()))

    def wait_subscribed(self, n: int, timeout: float = 10.0) -> None:
        """Wait until ``n`` channels are advertised and subscribed to."""
        end = time.monotonic() + timeout
        while len(self._subs) < n and time.monotonic() < end:
            time.sleep(0.05)
        if len(self._subs) < n:
            raise TimeoutError(f"{len(self._subs)} of {n} channels advertised: {sorted(self._subs.values())}")
        time.sleep(0.3)  # the server handles the subscribe message


class Client(ClientQueries):
    """A Foxglove WebSocket client: subscribes to every advertised channel, keeps what arrives.

    Every message's log time and arrival time are kept; its payload too, or only the last ``keep``
    per topic (a long run's images would otherwise fill the memory)."""

    def __init__(self, port: int, keep: int | None = None) -> None:
        self.ws = connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], open_timeout=10, legacy=True,
                          max_size=None)
        self.channels: dict[int, dict] = {}
        self.keep = keep
        # topic -> (log time, payload): a list, or a deque of the last ``keep``
        self.messages: dict[str, list[tuple[int, bytes]] | deque[tuple[int, bytes]]] = {}
        self.log_times: dict[str, list[int]] = {}  # topic -> log times [ns], every message
        self.arrivals: dict[str, list[int]] = {}  # topic -> wall-clock receive times [ns]
        self.view_stats: dict | None = None  # the last /par4/view message: what the view sent and lost
        self._subs: dict[int, str] = {}
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                m = self.ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except Exception:
                return
            if isinstance(m, str):
                d = json.loads(m)
                if d["op"] == "advertise":
                    self.ws.send(self._subscribe_all(d["channels"]))
            elif m[0] == 1:  # message data: opcode, subscription id, log time, payload
                _op, sid, t = struct.unpack_from("<BIQ", m)
                now = time.time_ns()
                topic = self._subs[sid]
                payload = bytes(m[13:])
                if topic not in self.messages:
                    self.messages[topic] = [] if self.keep is None else deque(maxlen=self.keep)
                    self.log_times[topic], self.arrivals[topic] = [], []
                self.messages[topic].append((t, payload))
                self.log_times[topic].append(t)
                self.arrivals[topic].append(now)
                if topic == STATS_TOPIC:
                    self.view_stats = json.loads(payload)

    def close(self) -> None:
        self._stop.set()
        self.thread.join(timeout=2)
        self.ws.close()


def check_image(payload: bytes) -> tuple[int, int]:
    """(width, height) of a ``/camera/image`` payload (CDR sensor_msgs/Image); ValueError unless
    mono8 with its pixels."""
    img = decode_image(payload)
    if img.encoding != "mono8" or img.step != img.width or img.data.size != img.width * img.height:
        raise ValueError(f"not a {img.width}x{img.height} mono8 image")
    return img.width, img.height


def annotation_lines(payload: bytes) -> list[np.ndarray]:
    """The LineList point sets of a foxglove.ImageAnnotations payload, each (n, 2) pixels."""
    out = []
    for pa in protobuf_fields(payload).get(2, []):
        fields = protobuf_fields(pa)
        if fields[2][0] != 4:
            raise ValueError(f"points annotation of type {fields[2][0]}, not LINE_LIST (4)")
        pts = [protobuf_fields(p) for p in fields.get(3, [])]
        # proto3 leaves out fields at their default: a coordinate 0.0 is absent
        out.append(np.array([[struct.unpack("<d", p[k][0])[0] if k in p else 0.0 for k in (1, 2)] for p in pts]))
    return out
