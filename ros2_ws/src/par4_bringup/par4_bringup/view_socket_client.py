"""A lean Foxglove WebSocket client (protocol ``foxglove.sdk.v1``) on a plain socket: what
``benchmarks/e2e.py --view`` and ``benchmarks/view.py`` measure the live view with.

The ``websockets`` client of :mod:`par4_bringup.view_client` (the tests' independent peer) costs
about 0.7 ms of CPU per 307 KB image on the project's machine, as much as the view's own work:
a measurement client that costly competes with the loop it measures. This one reads each frame
straight into one reused buffer (RFC 6455: the server's frames are not masked, so the payload
needs no pass in Python) and keeps only what it is asked to: counts, log and arrival times of
every message, the payloads of the last ``keep`` per topic. Same attributes as
:class:`par4_bringup.view_client.Client`.
"""

from __future__ import annotations

import base64
import contextlib
import hashlib
import json
import os
import socket
import struct
import threading
import time
from collections import deque

from par4_bringup.view_client import STATS_TOPIC, ClientQueries

_GUID = b"258EAFA5-E914-47DA-95CA-C5AB0DC85B11"  # RFC 6455, section 1.3
_TEXT, _BINARY, _CLOSE, _PING, _PONG = 0x1, 0x2, 0x8, 0x9, 0xA
_MESSAGE_DATA = 1  # foxglove.sdk.v1 binary opcode: subscription id u32, log time u64, payload


class SocketClient(ClientQueries):
    """Subscribes to every channel the server advertises; keeps counts, times, the last payloads."""

    def __init__(self, port: int, keep: int | None = None, host: str = "127.0.0.1", timeout: float = 10.0) -> None:
        self.sock = socket.create_connection((host, port), timeout=timeout)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        key = base64.b64encode(os.urandom(16))
        self.sock.sendall(b"GET / HTTP/1.1\r\nHost: %s:%d\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                          b"Sec-WebSocket-Key: %s\r\nSec-WebSocket-Version: 13\r\n"
                          b"Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n" % (host.encode(), port, key))
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError("the server closed the connection during the handshake")
            head += chunk
        head, rest = head.split(b"\r\n\r\n", 1)
        lines = head.split(b"\r\n")
        accept = base64.b64encode(hashlib.sha1(key + _GUID).digest())
        fields = {k.strip().lower(): v.strip() for k, _, v in (ln.partition(b":") for ln in lines[1:])}
        if b" 101 " not in lines[0] + b" " or fields.get(b"sec-websocket-accept") != accept:
            raise ConnectionError(f"not a WebSocket upgrade: {lines[0]!r}")
        self.sock.settimeout(None)  # the reader blocks; close() shuts the socket down to stop it
        self._rest = rest
        self._reader = self.sock.makefile("rb", buffering=1 << 16)
        self._send_lock = threading.Lock()
        self._scratch = bytearray(1 << 20)
        self.channels: dict[int, dict] = {}
        self.keep = keep
        self.messages: dict[str, list[tuple[int, bytes]] | deque[tuple[int, bytes]]] = {}
        self.log_times: dict[str, list[int]] = {}
        self.arrivals: dict[str, list[int]] = {}
        self.view_stats: dict | None = None
        self.cpu_s = 0.0  # CPU time of the reading thread, when it ends
        self.error: str | None = None  # why the reader stopped, if not close()
        self._subs: dict[int, str] = {}
        self._closing = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    # --- wire ---------------------------------------------------------------------------------
    def _read_into(self, view: memoryview) -> None:
        got = 0
        if self._rest:
            got = min(len(self._rest), len(view))
            view[:got] = self._rest[:got]
            self._rest = self._rest[got:]
        while got < len(view):
            n = self._reader.readinto(view[got:])
            if not n:
                raise ConnectionError("connection closed")
            got += n

    def _frame(self) -> tuple[int, bool, memoryview]:
        """(opcode, fin, payload): the payload a view of the scratch buffer, valid until the next call."""
        hdr = bytearray(2)
        self._read_into(memoryview(hdr))
        fin, op, masked, n = hdr[0] & 0x80, hdr[0] & 0x0F, hdr[1] & 0x80, hdr[1] & 0x7F
        if masked:
            raise ConnectionError("a masked frame from the server (RFC 6455 5.1)")
        if n >= 126:
            ext = bytearray(2 if n == 126 else 8)
            self._read_into(memoryview(ext))
            n = struct.unpack(">H" if n == 126 else ">Q", ext)[0]
        if n > len(self._scratch):
            self._scratch = bytearray(max(n, 2 * len(self._scratch)))
        view = memoryview(self._scratch)[:n]
        self._read_into(view)
        return op, bool(fin), view

    def _send(self, op: int, payload: bytes) -> None:
        """A masked frame (every client frame is, RFC 6455 5.3)."""
        mask = os.urandom(4)
        n = len(payload)
        head = bytes((0x80 | op,)) + (bytes((0x80 | n,)) if n < 126 else
                                      b"\xfe" + struct.pack(">H", n) if n < 1 << 16 else
                                      b"\xff" + struct.pack(">Q", n))
        body = bytes(b ^ mask[i & 3] for i, b in enumerate(payload))
        with self._send_lock:
            self.sock.sendall(head + mask + body)

    # --- protocol -----------------------------------------------------------------------------
    def _run(self) -> None:
        c0 = time.thread_time()
        partial: bytearray | None = None
        partial_op = 0
        try:
            while True:
                op, fin, payload = self._frame()
                if op == 0 and partial is not None:  # a continuation
                    partial += payload
                    if not fin:
                        continue
                    op, payload, partial = partial_op, memoryview(partial), None
                elif not fin:
                    partial, partial_op = bytearray(payload), op
                    continue
                if op == _BINARY:
                    self._binary(payload)
                elif op == _TEXT:
                    self._text(json.loads(bytes(payload)))
                elif op == _PING:
                    self._send(_PONG, bytes(payload))
                elif op == _CLOSE:
                    return
        except (ConnectionError, OSError, ValueError) as exc:
            if not self._closing:
                self.error = f"{type(exc).__name__}: {exc}"
        finally:
            self.cpu_s = time.thread_time() - c0

    def _binary(self, payload: memoryview) -> None:
        if len(payload) < 13 or payload[0] != _MESSAGE_DATA:
            return
        now = time.time_ns()
        _op, sid, t = struct.unpack_from("<BIQ", payload)
        topic = self._subs.get(sid)
        if topic is None:
            return
        if topic not in self.log_times:
            self.messages[topic] = [] if self.keep is None else deque(maxlen=self.keep)
            self.log_times[topic], self.arrivals[topic] = [], []
        self.log_times[topic].append(t)
        self.arrivals[topic].append(now)
        if self.keep != 0 or topic == STATS_TOPIC:
            data = bytes(payload[13:])  # the one copy of a kept payload
            if self.keep != 0:
                self.messages[topic].append((t, data))
            if topic == STATS_TOPIC:
                self.view_stats = json.loads(data)

    def _text(self, d: dict) -> None:
        if d.get("op") != "advertise":
            return
        self._send(_TEXT, self._subscribe_all(d["channels"]).encode())

    def close(self) -> None:
        self._closing = True
        with contextlib.suppress(OSError):  # already closed by the server
            self._send(_CLOSE, struct.pack(">H", 1000))  # a normal closure (RFC 6455 7.4.1)
            self.sock.shutdown(socket.SHUT_RDWR)
        self.thread.join(timeout=2)
        self._reader.close()
        self.sock.close()
