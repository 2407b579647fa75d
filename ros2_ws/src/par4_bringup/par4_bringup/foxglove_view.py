"""The loop as Foxglove shows it, served over Foxglove's WebSocket protocol with foxglove-sdk (no rclpy).

:class:`LoopView` turns the loop's messages into Foxglove channels of one server (localhost):

- ``/camera/image`` (sensor_msgs/msg/Image, ROS 2 CDR): camera/image_raw as the
  :class:`ImagePolicy` says (every image at full size by default, else one in ``every`` and/or
  each side divided by ``scale``): at full size the message's own CDR bytes, forwarded as they
  came (no Python copy, no re-encoding: Foxglove decodes CDR with the ros2msg schema itself);
- ``/camera/edge_annotations`` (foxglove.ImageAnnotations, written here: :func:`annotations_payload`):
  the edges of leg_edges (detected, green) and of servo/desired_edges (desired, orange) as lines
  clipped to the image;
- ``/par4/servo`` (JSON ``par4.ServoState``: state, reason, error_norm, joint_velocities[4],
  twist[4]): servo/status (plots: ``/par4/servo.error_norm``, ``/par4/servo.joint_velocities[0]``);
- ``/par4/markers`` (visualization_msgs/msg/MarkerArray, ROS 2 CDR) and ``/tf``
  (tf2_msgs/msg/TFMessage, CDR: /tf and /tf_static, the last static one again to each new
  subscriber): the messages' own CDR bytes, forwarded without decoding (Foxglove reads both);
- ``/par4/view`` (JSON ``par4.ViewStats``, about once a second): what this view received, sent,
  skipped by its image policy and lost before it, per input (:class:`ViewStats`).

Nothing is converted for a channel no client subscribes to. The SDK queues at most
``message_backlog`` messages per client and drops the oldest beyond (the client's count against
``/par4/view``'s ``sent`` shows those).

Every message is logged with its stamp as log time, so Foxglove's timeline is the loop's clock.
``docs/foxglove/par4_layout.json`` opens these in an image panel (annotations on), two plots, a 3D
panel and a state panel.
"""

from __future__ import annotations

import json
import struct
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

from par4_bag.annotations import Segment, clip_segment
from par4_bringup.view_cdr import ServoCdrError, scaled_image_cdr, servo_status_fields
from par4_runtime.edges_cdr import EdgesCdrError, leg_edge_lines
from par4_runtime.image_cdr import decode_image
from par4_runtime.stamps import NS_PER_S, stamp_ns

DETECTED_COLOR = (0.1, 0.9, 0.2, 1.0)
DESIRED_COLOR = (1.0, 0.6, 0.1, 1.0)
STATE_NAMES = {0: "IDLE", 1: "SERVOING", 2: "CONVERGED", 3: "HOLDING", 4: "FAULT", 5: "SETTLED", 6: "STALLED"}
SERVO_SCHEMA = {
    "type": "object",
    "properties": {
        "state": {"type": "string"},
        "reason": {"type": "string"},
        "error_norm": {"type": "number"},
        "joint_velocities": {"type": "array", "items": {"type": "number"}},
        "twist": {"type": "array", "items": {"type": "number"}},
    },
}
TOPICS = {"image": "/camera/image", "annotations": "/camera/edge_annotations", "servo": "/par4/servo",
          "markers": "/par4/markers", "tf": "/tf", "stats": "/par4/view"}
INPUTS = ("image", "edges", "desired_edges", "status", "markers", "tf")  # the streams ViewStats counts
STATS_PERIOD_NS = NS_PER_S  # /par4/view about once a second (monotonic clock)
VIEW_NICENESS = 10  # the view node's nice value: below the recorder (0) and the loop (SCHED_FIFO or 0)
BATCH_PERIOD = 0.01  # [s] the view node takes and sends what came this often (one wake-up of the server per burst)
IMAGE_QUEUE = 3  # images the view node's queue holds (best effort, KEEP_LAST): a view behind sends the newest
MESSAGE_BACKLOG = 64  # messages queued per client by the SDK (its default 1024 is ~300 MB of images)
STOP_DRAIN_S = 0.5
"""[s] How long :meth:`LoopView.stop` keeps the server up for a subscribed client to take what the SDK
still queues for it (its stop drops that; the SDK says nothing of a client's queue, so a time: at
most MESSAGE_BACKLOG messages, about 60 MB of images, go out on localhost in well under this)."""


@dataclass(frozen=True)
class ImagePolicy:
    """Which camera images the view sends, and how large: one in ``every`` (1: all), each side
    divided by ``scale`` (1: full size; 2: every other row and column, a quarter of the bytes).
    The small streams (edges, servo state, markers, TF) always go at their full rate."""

    every: int = 1
    scale: int = 1

    def __post_init__(self) -> None:
        for name in ("every", "scale"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"image {name} must be an integer >= 1, got {v!r}")


@dataclass
class StreamCount:
    """One input stream of the view: received; sent to the server; skipped by the image policy;
    unwatched (no client subscribed, nothing converted); lost before the view (holes in the
    publisher's sequence numbers, counted by the node)."""

    received: int = 0
    sent: int = 0
    skipped: int = 0
    unwatched: int = 0
    lost: int = 0


@dataclass
class ViewStats:
    streams: dict[str, StreamCount] = field(default_factory=lambda: {k: StreamCount() for k in INPUTS})

    def as_dict(self) -> dict[str, dict[str, int]]:
        return {k: asdict(v) for k, v in self.streams.items()}

    def line(self) -> str:
        """One log line: ``image 812 received, 812 sent, 0 skipped, 0 unwatched, 3 lost; ...``."""
        return "; ".join(f"{k} " + ", ".join(f"{v} {n}" for n, v in asdict(c).items())
                         for k, c in self.streams.items())


def _varint(n: int) -> bytes:
    n &= (1 << 64) - 1  # negative int64: two's complement, as protobuf writes it
    out = bytearray()
    while n > 0x7F:
        out.append((n & 0x7F) | 0x80)
        n >>= 7
    out.append(n)
    return bytes(out)


def _bytes_field(number: int, value: bytes) -> bytes:
    return bytes([number << 3 | 2]) + _varint(len(value)) + value


_LINE_LIST = 4  # foxglove.PointsAnnotationType.LINE_LIST
_POINT2 = struct.Struct("<BBBdBd")  # PointsAnnotation.points (3): a Point2 of 18 bytes, x (1), y (2)
_COLOR = struct.Struct("<BBBdBdBdBd")  # PointsAnnotation.outline_color (4): r, g, b, a (1-4)


def annotations_payload(t_ns: int, groups: list[tuple[list[Segment], tuple[float, float, float, float]]],
                        thickness: float = 2.0) -> bytes:
    """The protobuf bytes of a foxglove.ImageAnnotations with one LINE_LIST PointsAnnotation per
    group (segments in pixels, colour RGBA), stamped ``t_ns`` (ImageAnnotations.proto: points = 2;
    PointsAnnotation: timestamp 1, type 2, points 3, outline_color 4, thickness 7)."""
    sec, nanosec = divmod(int(t_ns), NS_PER_S)
    head = _bytes_field(1, b"\x08" + _varint(sec) + b"\x10" + _varint(nanosec)) + bytes((2 << 3, _LINE_LIST))
    tail = struct.pack("<Bd", 7 << 3 | 1, thickness)
    out = []
    for segments, (r, g, b, a) in groups:
        points = b"".join(_POINT2.pack(0x1A, 18, 0x09, u, 0x11, v) for seg in segments for (u, v) in seg)
        body = b"".join((head, points, _COLOR.pack(0x22, 36, 0x09, r, 0x11, g, 0x19, b, 0x21, a), tail))
        out.append(_bytes_field(2, body))
    return b"".join(out)


class LoopView:
    """A Foxglove WebSocket server on ``host:port`` (0: any free port) with the loop's channels."""

    def __init__(self, host: str = "127.0.0.1", port: int = 8765, name: str = "par4",
                 playback_range: tuple[int, int] | None = None, policy: ImagePolicy | None = None,
                 message_backlog: int = MESSAGE_BACKLOG) -> None:
        import foxglove
        from foxglove.messages import ImageAnnotations
        from foxglove.websocket import ServerListener

        if isinstance(message_backlog, bool) or not isinstance(message_backlog, int) or message_backlog < 1:
            raise ValueError(f"message_backlog must be an integer >= 1, got {message_backlog!r}")
        self.policy = policy or ImagePolicy()
        self.context = foxglove.Context()
        view = self

        class Listener(ServerListener):
            def on_subscribe(self, client: Any, channel: Any) -> None:
                view._on_subscribe(channel.id)

        self._static_tf: bytes | None = None
        self.server = foxglove.start_server(name=name, host=host, port=port, context=self.context,
                                            playback_time_range=playback_range, server_listener=Listener(),
                                            message_backlog_size=message_backlog)
        self.image_ch = foxglove.Channel(TOPICS["image"], schema=ros2_schema("sensor_msgs/msg/Image"),
                                         message_encoding="cdr", context=self.context)
        self.annotations_ch = foxglove.Channel(TOPICS["annotations"], schema=ImageAnnotations.get_schema(),
                                               message_encoding="protobuf", context=self.context)
        schema = foxglove.Schema(name="par4.ServoState", encoding="jsonschema", data=json.dumps(SERVO_SCHEMA).encode())
        self.servo_ch = foxglove.Channel(TOPICS["servo"], schema=schema, message_encoding="json", context=self.context)
        self.markers_ch = foxglove.Channel(TOPICS["markers"], schema=ros2_schema("visualization_msgs/msg/MarkerArray"),
                                           message_encoding="cdr", context=self.context)
        self.tf_ch = foxglove.Channel(TOPICS["tf"], schema=ros2_schema("tf2_msgs/msg/TFMessage"),
                                      message_encoding="cdr", context=self.context)
        self.stats_ch = foxglove.Channel(TOPICS["stats"], message_encoding="json", context=self.context)
        self.size = (640, 480)
        self._detected: list[Any] = []
        self._desired: list[Any] = []
        self._desired_clipped: tuple[tuple[int, int], list[Segment]] = ((0, 0), [])
        self.stats = ViewStats()
        self._images_seen = 0
        self._last_t = 0
        self._stats_due = time.monotonic_ns() + STATS_PERIOD_NS

    @property
    def port(self) -> int:
        return self.server.port

    def stop(self, drain_s: float = STOP_DRAIN_S) -> None:
        """Stop the server, ``drain_s`` after the last message when a client subscribes to any channel,
        so the messages still queued for it are not dropped (the end of a played bag, for one)."""
        self.publish_stats()
        channels = (self.image_ch, self.annotations_ch, self.servo_ch, self.markers_ch, self.tf_ch, self.stats_ch)
        if drain_s > 0 and any(ch.has_sinks() for ch in channels):
            time.sleep(drain_s)
        self.server.stop()

    def publish_stats(self) -> None:
        """Log the counts on ``/par4/view`` (at the last input's stamp)."""
        self.stats_ch.log(json.dumps(self.stats.as_dict()), log_time=self._last_t or None)
        self._stats_due = time.monotonic_ns() + STATS_PERIOD_NS

    def _count(self, stream: str, sent: bool, t: int | None = None) -> None:
        c = self.stats.streams[stream]
        c.received += 1
        if sent:
            c.sent += 1
        else:
            c.unwatched += 1
        if t:
            self._last_t = t
        if time.monotonic_ns() >= self._stats_due:
            self.publish_stats()

    def lost(self, stream: str, n: int) -> None:
        """``n`` messages of ``stream`` lost before the view (the node's sequence-number count)."""
        self.stats.streams[stream].lost += n

    # --- inputs ---------------------------------------------------------------------------------
    def image_cdr(self, data: bytes) -> None:
        """A camera/image_raw message as its CDR bytes: sent as the :class:`ImagePolicy` says (at
        full size these very bytes: read, never copied here)."""
        img = decode_image(data)  # checks the layout; the pixels stay in ``data``
        t = img.stamp_ns
        self.size = (img.width, img.height)
        k, self._images_seen = self._images_seen, self._images_seen + 1
        if k % self.policy.every:
            self.stats.streams["image"].received += 1
            self.stats.streams["image"].skipped += 1
            self._last_t = t
            return
        watched = self.image_ch.has_sinks()
        if watched:
            scale = self.policy.scale
            payload = scaled_image_cdr(img, scale) if scale > 1 else data if isinstance(data, bytes) else bytes(data)
            self.image_ch.log(payload, log_time=t)
        self._count("image", watched, t)

    def edges(self, msg: Any, desired: bool = False) -> None:
        """A LegEdges message: the detected edges (leg_edges, sent as annotations) or the desired
        ones (servo/desired_edges, kept: drawn with every later annotation)."""
        self.edge_lines([[float(v) for v in e.normal_pixel] for e in msg.edges if e.valid],
                        stamp_ns(msg.header.stamp), desired)

    def edges_cdr(self, data: bytes, desired: bool = False) -> None:
        """A LegEdges message as its CDR bytes, 8 edges leg-major as the vision publishes it
        (:func:`par4_runtime.edges_cdr.leg_edge_lines`; EdgesCdrError for any other: then decode
        the message and call :meth:`edges`)."""
        sec, nanosec, lines = leg_edge_lines(data)
        self.edge_lines(lines, sec * NS_PER_S + nanosec, desired)

    def edges_any(self, data: bytes, decode: Callable[[bytes], Any], desired: bool = False) -> None:
        """A LegEdges message as its CDR bytes: read in place (:meth:`edges_cdr`), or, when it is not
        the vision's 8 edges leg-major, any valid LegEdges all the same, decoded by ``decode``."""
        try:
            self.edges_cdr(data, desired)
        except EdgesCdrError:
            self.edges(decode(data), desired)

    def edge_lines(self, lines: list[list[float]], t: int, desired: bool = False) -> None:
        """Edge lines (a, b, c: a u + b v + c = 0 in pixels) of a LegEdges stamped ``t`` [ns]."""
        if desired:
            self._desired = lines
            self._desired_clipped = ((0, 0), [])
            self._count("desired_edges", True)
            return
        self._detected = lines
        watched = self.annotations_ch.has_sinks()
        if watched:
            self._annotate(t)
        self._count("edges", watched, t)

    def _annotate(self, t: int) -> None:
        if self._desired_clipped[0] != self.size:  # the desired edges change rarely: clipped once
            self._desired_clipped = (self.size, clip_lines(self._desired, self.size))
        self.annotations_ch.log(edge_annotations(t, self._detected, self._desired_clipped[1], self.size), log_time=t)

    def status(self, msg: Any) -> None:
        """A ServoStatus message (object)."""
        self._status(stamp_ns(msg.header.stamp), int(msg.state), str(msg.reason), float(msg.error_norm),
                     msg.twist, msg.joint_velocities)

    def status_cdr(self, data: bytes) -> None:
        """A ServoStatus as its CDR bytes (:func:`par4_bringup.view_cdr.servo_status_fields`,
        whose ServoCdrError says it is none)."""
        sec, nanosec, state, reason, error_norm, twist, qdot = servo_status_fields(data)
        self._status(sec * NS_PER_S + nanosec, state, reason, error_norm, twist, qdot)

    def status_any(self, data: bytes, decode: Callable[[bytes], Any]) -> None:
        """A ServoStatus as its CDR bytes: read in place (:meth:`status_cdr`), else decoded by ``decode``."""
        try:
            self.status_cdr(data)
        except ServoCdrError:
            self.status(decode(data))

    def _status(self, t: int, state: int, reason: str, error_norm: float, twist: Any, qdot: Any) -> None:
        watched = self.servo_ch.has_sinks()
        if watched:
            self.servo_ch.log(servo_json(state, reason, error_norm, twist, qdot), log_time=t)
        self._count("status", watched, t)

    def markers_cdr(self, data: bytes) -> None:
        """robot_markers (visualization_msgs/MarkerArray) as its CDR bytes, forwarded as they are."""
        self._forward(self.markers_ch, "markers", data)

    def tf_cdr(self, data: bytes, static: bool = False) -> None:
        """/tf or /tf_static (tf2_msgs/TFMessage) as its CDR bytes, forwarded as they are; the last
        /tf_static is sent again to every client that subscribes later (it is latched in ROS)."""
        if static:
            self._static_tf = bytes(data)
        self._forward(self.tf_ch, "tf", data)

    def _forward(self, channel: Any, stream: str, data: bytes) -> None:
        t = first_stamp_cdr(data)
        watched = channel.has_sinks()
        if watched:
            channel.log(bytes(data), log_time=t)
        self._count(stream, watched, t)

    def _on_subscribe(self, channel_id: int) -> None:
        if channel_id == self.tf_ch.id() and self._static_tf is not None:
            self.tf_ch.log(self._static_tf, log_time=first_stamp_cdr(self._static_tf))


def edge_annotations(t_ns: int, detected: list[Any], desired_segments: list[Segment], size: tuple[int, int]) -> bytes:
    """The /camera/edge_annotations payload: the desired edges' segments (clipped once, they change
    rarely) in orange and the detected edge lines, clipped to the image, in green."""
    groups = [(ends, color) for ends, color in ((desired_segments, DESIRED_COLOR),
                                                (clip_lines(detected, size), DETECTED_COLOR)) if ends]
    return annotations_payload(t_ns, groups)


def servo_json(state: int, reason: str, error_norm: float, twist: Any, qdot: Any) -> str:
    """The /par4/servo message (JSON ``par4.ServoState``)."""
    return json.dumps({
        "state": STATE_NAMES.get(state, str(state)),
        "reason": reason,
        "error_norm": float(error_norm),
        "joint_velocities": [float(v) for v in qdot],
        "twist": [float(v) for v in twist],
    })


def clip_lines(lines: list[Any], size: tuple[int, int]) -> list[Segment]:
    w, h = float(size[0]), float(size[1])
    return [seg for a, b, c in lines if (seg := clip_segment(a, b, c, w, h)) is not None]


def first_stamp_cdr(data: bytes) -> int | None:
    """The stamp [ns] of the first element of a CDR message that starts with a sequence of stamped
    messages (tf2_msgs/TFMessage, visualization_msgs/MarkerArray), None if it is empty or short."""
    if len(data) < 16 or data[1] not in (0, 1):
        return None
    e = "<" if data[1] == 1 else ">"
    n, sec, nanosec = struct.unpack_from(e + "IiI", data, 4)
    return sec * NS_PER_S + nanosec if n else None


def ros2_schema(type_name: str) -> Any:
    """The foxglove.Schema of a ROS 2 message type (ros2msg text, as rosbag2 writes it in MCAP)."""
    import foxglove

    from par4_bag.msgdefs import definition

    d = definition(type_name)
    return foxglove.Schema(name=type_name, encoding=d.encoding, data=d.text.encode())
