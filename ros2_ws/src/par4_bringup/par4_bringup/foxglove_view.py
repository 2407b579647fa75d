"""The loop as Foxglove shows it, served over Foxglove's WebSocket protocol with foxglove-sdk (no rclpy).

:class:`LoopView` turns the loop's messages into Foxglove channels of one server (localhost):

- ``/camera/image`` (foxglove.RawImage): camera/image_raw, from its CDR bytes (mono8);
- ``/camera/edge_annotations`` (foxglove.ImageAnnotations): the edges of leg_edges (detected,
  green) and of servo/desired_edges (desired, orange) as lines clipped to the image;
- ``/par4/servo`` (JSON ``par4.ServoState``: state, reason, error_norm, joint_velocities[4],
  twist[4]): servo/status (plots: ``/par4/servo.error_norm``, ``/par4/servo.joint_velocities[0]``);
- ``/par4/markers`` (foxglove.SceneUpdate): robot_markers (cylinders and cubes);
- ``/tf`` (foxglove.FrameTransforms): /tf and /tf_static.

Every message is logged with its stamp as log time, so Foxglove's timeline is the loop's clock.
``docs/foxglove/par4_layout.json`` opens these in an image panel (annotations on), two plots, a 3D
panel and a state panel.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from par4_bag.annotations import clip_line
from par4_runtime.image_cdr import decode_image
from par4_runtime.stamps import NS_PER_S, stamp_ns

DETECTED_COLOR = (0.1, 0.9, 0.2, 1.0)
DESIRED_COLOR = (1.0, 0.6, 0.1, 1.0)
STATE_NAMES = {0: "IDLE", 1: "SERVOING", 2: "CONVERGED", 3: "HOLDING", 4: "FAULT"}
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
          "markers": "/par4/markers", "tf": "/tf"}


class LoopView:
    """A Foxglove WebSocket server on ``host:port`` (0: any free port) with the loop's channels."""

    def __init__(self, host: str = "127.0.0.1", port: int = 8765, name: str = "par4",
                 playback_range: tuple[int, int] | None = None) -> None:
        import foxglove
        from foxglove.channels import (
            FrameTransformsChannel,
            ImageAnnotationsChannel,
            RawImageChannel,
            SceneUpdateChannel,
        )

        self._fg = foxglove
        self.context = foxglove.Context()
        self.server = foxglove.start_server(name=name, host=host, port=port, context=self.context,
                                            playback_time_range=playback_range)
        self.image_ch = RawImageChannel(TOPICS["image"], context=self.context)
        self.annotations_ch = ImageAnnotationsChannel(TOPICS["annotations"], context=self.context)
        schema = foxglove.Schema(name="par4.ServoState", encoding="jsonschema", data=json.dumps(SERVO_SCHEMA).encode())
        self.servo_ch = foxglove.Channel(TOPICS["servo"], schema=schema, message_encoding="json", context=self.context)
        self.markers_ch = SceneUpdateChannel(TOPICS["markers"], context=self.context)
        self.tf_ch = FrameTransformsChannel(TOPICS["tf"], context=self.context)
        self.size = (640, 480)
        self._detected: list[Any] = []
        self._desired: list[Any] = []
        self.logged = 0

    @property
    def port(self) -> int:
        return self.server.port

    def stop(self) -> None:
        self.server.stop()

    # --- inputs ---------------------------------------------------------------------------------
    def image_cdr(self, data: bytes) -> None:
        from foxglove.messages import RawImage, Timestamp

        img = decode_image(data)
        t = img.stamp_ns
        self.size = (img.width, img.height)
        self.image_ch.log(RawImage(timestamp=Timestamp(img.sec, img.nanosec), frame_id=img.frame_id, width=img.width,
                                   height=img.height, encoding=img.encoding, step=img.step, data=img.data.tobytes()),
                          log_time=t)
        self.logged += 1

    def edges(self, msg: Any, desired: bool = False) -> None:
        """A LegEdges message: the detected edges (leg_edges) or the desired ones (servo/desired_edges)."""
        lines = [np.asarray(e.normal_pixel, dtype=float) for e in msg.edges if e.valid]
        if desired:
            self._desired = lines
            return
        self._detected = lines
        self._annotate(stamp_ns(msg.header.stamp))

    def _annotate(self, t: int) -> None:
        from foxglove.messages import Color, ImageAnnotations, Point2, PointsAnnotation, PointsAnnotationType, Timestamp

        ts = Timestamp(*divmod(t, NS_PER_S))
        points = []
        for lines, color in ((self._desired, DESIRED_COLOR), (self._detected, DETECTED_COLOR)):
            ends = [seg for p in lines if (seg := clip_line(p, *self.size)) is not None]
            if ends:
                points.append(PointsAnnotation(
                    timestamp=ts, type=PointsAnnotationType.LineList,
                    points=[Point2(x=u, y=v) for seg in ends for (u, v) in seg],
                    outline_color=Color(r=color[0], g=color[1], b=color[2], a=color[3]), thickness=2.0))
        self.annotations_ch.log(ImageAnnotations(points=points), log_time=t)
        self.logged += 1

    def status(self, msg: Any) -> None:
        t = stamp_ns(msg.header.stamp)
        self.servo_ch.log(json.dumps({
            "state": STATE_NAMES.get(int(msg.state), str(msg.state)),
            "reason": str(msg.reason),
            "error_norm": float(msg.error_norm),
            "joint_velocities": [float(v) for v in msg.joint_velocities],
            "twist": [float(v) for v in msg.twist],
        }), log_time=t)
        self.logged += 1

    def markers(self, msg: Any) -> None:
        from foxglove.messages import (
            Color,
            CubePrimitive,
            CylinderPrimitive,
            Pose,
            Quaternion,
            SceneEntity,
            SceneUpdate,
            Timestamp,
            Vector3,
        )

        entities, t = [], 0
        for m in msg.markers:
            if m.type not in (m.CYLINDER, m.CUBE):
                continue
            t = max(t, stamp_ns(m.header.stamp))
            pose = Pose(position=Vector3(x=m.pose.position.x, y=m.pose.position.y, z=m.pose.position.z),
                        orientation=Quaternion(x=m.pose.orientation.x, y=m.pose.orientation.y,
                                               z=m.pose.orientation.z, w=m.pose.orientation.w))
            size = Vector3(x=m.scale.x, y=m.scale.y, z=m.scale.z)
            color = Color(r=m.color.r, g=m.color.g, b=m.color.b, a=m.color.a)
            prim = ({"cylinders": [CylinderPrimitive(pose=pose, size=size, bottom_scale=1.0, top_scale=1.0,
                                                     color=color)]}
                    if m.type == m.CYLINDER else {"cubes": [CubePrimitive(pose=pose, size=size, color=color)]})
            entities.append(SceneEntity(timestamp=Timestamp(*divmod(stamp_ns(m.header.stamp), NS_PER_S)),
                                        frame_id=m.header.frame_id, id=f"{m.ns}/{m.id}", **prim))
        self.markers_ch.log(SceneUpdate(entities=entities), log_time=t or None)
        self.logged += 1

    def tf(self, msg: Any) -> None:
        from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Timestamp, Vector3

        out, t = [], 0
        for ts in msg.transforms:
            t = max(t, stamp_ns(ts.header.stamp))
            v, q = ts.transform.translation, ts.transform.rotation
            out.append(FrameTransform(timestamp=Timestamp(*divmod(stamp_ns(ts.header.stamp), NS_PER_S)),
                                      parent_frame_id=ts.header.frame_id, child_frame_id=ts.child_frame_id,
                                      translation=Vector3(x=v.x, y=v.y, z=v.z),
                                      rotation=Quaternion(x=q.x, y=q.y, z=q.z, w=q.w)))
        self.tf_ch.log(FrameTransforms(transforms=out), log_time=t or None)
        self.logged += 1
