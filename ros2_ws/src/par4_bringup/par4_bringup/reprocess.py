"""Offline re-processing: run the vision core or the control core over a bag, without ROS, and
compare what it gives now with what was recorded (``par4 reprocess BAG --stage vision|servo``).

- ``vision``: every ``camera/image_raw`` image, with the joint state whose stamp is the closest not
  after the image's (as the vision node pairs them), goes through a :class:`VisionStage`; its 8
  edges are compared with the recorded ``leg_edges`` of the same stamp: validity agreement, angle
  between the lines [deg] and difference of their distances to the image centre [px].
- ``servo``: every recorded ``leg_edges`` with its joint state goes through a :class:`ServoStage`;
  its joint velocities, ||e|| and state are compared with the recorded ``servo/status``.

The stages are small Protocols; the defaults wrap :class:`par4_vision.tracker.Tracker` (with
:class:`par4_vision.prediction.PosePredictor`) and :class:`par4_servo.control.Controller` (goal from
``--goal``, else the last recorded ``servo/desired_edges`` (the s* the servo used, with its q* from
``servo/desired_joints``), else
``servo/goal_edges``, ``servo/goal_pose`` or the bag's ``goal`` metadata). ``--impl module:factory``
runs another implementation: ``factory(params, bag, options)`` returns an object with the stage's
``process`` method. The model (robot, camera) is the one the recorder stored in the bag
(``par4_params``), else ``--params-file``, else the packaged one.

The stages and the bag reading they share are :mod:`par4_bringup.reprocess_stages`; this module
compares and writes the outcome.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from par4_bag.decode import DecodeError, decode, header_stamp_ns
from par4_bag.reader import Bag
from par4_bag.report_load import TOPICS, TYPES, ReportError, find_topic, image_array, load_model
from par4_bringup.reprocess_stages import (
    ControllerStage,
    EdgesResult,
    ReprocessError,
    ServoResult,
    ServoStage,
    TrackerStage,
    VisionStage,
    decoded_messages,
    edges_of,
    joint_history,
    joints_at,
    load_impl,
)
from par4_runtime.stamps import stamp_ns

__all__ = [
    "Comparison", "ControllerStage", "EdgesResult", "ReprocessError", "ServoResult", "ServoStage", "TrackerStage",
    "VisionStage", "line_differences", "load_impl", "reprocess_servo", "reprocess_vision", "run", "write_outputs",
]


def line_differences(a: np.ndarray, b: np.ndarray, centre: tuple[float, float]) -> tuple[float, float]:
    """Angle between two pixel lines [deg] (orientation ignored) and the difference of their signed
    distances to ``centre`` [px], after orienting ``b`` like ``a``."""
    na, nb = a[:2] / np.linalg.norm(a[:2]), b[:2] / np.linalg.norm(b[:2])
    sa, sb = a / np.linalg.norm(a[:2]), b / np.linalg.norm(b[:2])
    if na @ nb < 0:
        nb, sb = -nb, -sb
    angle = math.degrees(math.acos(float(np.clip(na @ nb, -1.0, 1.0))))
    u, v = centre
    return angle, float(abs((sa[0] * u + sa[1] * v + sa[2]) - (sb[0] * u + sb[1] * v + sb[2])))


@dataclass
class Comparison:
    stage: str
    frames: int = 0  # outputs computed
    matched: int = 0  # of which had a recorded counterpart
    rows: list[dict[str, Any]] = field(default_factory=list)
    overall: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def markdown(self) -> str:
        if not self.rows:
            return f"no {self.stage} output could be compared ({self.frames} computed)\n"
        keys = list(self.rows[0])
        lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
        for r in self.rows:
            lines.append("| " + " | ".join(_cell(r[k]) for k in keys) + " |")
        lines.append("")
        lines += [f"- {k}: {_cell(v)}" for k, v in self.overall.items()]
        lines += [f"- note: {n}" for n in self.notes]
        return "\n".join(lines) + "\n"

    def to_dict(self) -> dict[str, Any]:
        return {"stage": self.stage, "frames": self.frames, "matched": self.matched, "rows": self.rows,
                "overall": self.overall, "notes": self.notes}


def _cell(v: Any) -> str:
    if v is None:
        return "-"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _stat(values: list[float]) -> tuple[float | None, float | None]:
    return (float(np.median(values)), float(np.max(values))) if values else (None, None)


def reprocess_vision(bag: Bag, stage: VisionStage, params: Any, max_frames: int | None = None) -> Comparison:
    image_topic = find_topic(bag, TOPICS["image"], TYPES["image"])
    if image_topic is None:
        raise ReprocessError(f"the bag has no {TOPICS['image']} ({TYPES['image']}) to re-process")
    recorded: dict[int, EdgesResult] = {}
    edges_topic = find_topic(bag, TOPICS["edges"], TYPES["edges"])
    out = Comparison("vision")
    if edges_topic is not None:
        for _m, msg in decoded_messages(bag, edges_topic.name, None):
            recorded[stamp_ns(msg.header.stamp)] = edges_of(msg)
    else:
        out.notes.append(f"no recorded {TOPICS['edges']}: nothing to compare with")
    joints = joint_history(bag)
    centre = (params.camera.width / 2.0, params.camera.height / 2.0)
    agree = [0] * 8
    both = [0] * 8
    new_only = [0] * 8
    old_only = [0] * 8
    angles: list[list[float]] = [[] for _ in range(8)]
    dists: list[list[float]] = [[] for _ in range(8)]
    n = 0
    for m in bag.messages(topics=[image_topic.name]):
        if max_frames is not None and n >= max_frames:
            break
        stamp = header_stamp_ns(m.data)
        try:
            img = image_array(decode(m))
        except DecodeError as exc:
            out.notes.append(f"image at {stamp} skipped: {exc}")
            continue
        img = img if img.ndim == 2 else img.mean(axis=2).astype(np.uint8)
        result = stage.process(img, stamp, joints_at(joints, stamp))
        n += 1
        old = recorded.get(stamp)
        if old is None:
            continue
        out.matched += 1
        for k in range(8):
            a, b = bool(result.valid[k]), bool(old.valid[k])
            agree[k] += a == b
            new_only[k] += a and not b
            old_only[k] += b and not a
            if a and b:
                both[k] += 1
                ang, dist = line_differences(result.normal_pixel[k], old.normal_pixel[k], centre)
                angles[k].append(ang)
                dists[k].append(dist)
    out.frames = n
    for k in range(8):
        med_a, max_a = _stat(angles[k])
        med_d, max_d = _stat(dists[k])
        out.rows.append({"edge": f"e{k // 2 + 1}{k % 2 + 1}", "both valid": both[k],
                         "validity agrees [%]": 100.0 * agree[k] / out.matched if out.matched else None,
                         "valid now only": new_only[k], "valid then only": old_only[k],
                         "angle median [deg]": med_a, "angle max [deg]": max_a,
                         "offset median [px]": med_d, "offset max [px]": max_d})
    all_a = [a for row in angles for a in row]
    all_d = [d for row in dists for d in row]
    out.overall = {"images processed": n, "with recorded edges": out.matched,
                   "angle max [deg]": _stat(all_a)[1], "offset max [px]": _stat(all_d)[1]}
    return out


def reprocess_servo(bag: Bag, stage: ServoStage, max_frames: int | None = None) -> Comparison:
    edges_topic = find_topic(bag, TOPICS["edges"], TYPES["edges"])
    if edges_topic is None:
        raise ReprocessError(f"the bag has no {TOPICS['edges']} ({TYPES['edges']}) to re-process")
    out = Comparison("servo")
    recorded: dict[int, ServoResult] = {}
    status_topic = find_topic(bag, TOPICS["status"], TYPES["status"])
    if status_topic is not None:
        for _m, msg in decoded_messages(bag, status_topic.name, None):
            recorded[stamp_ns(msg.header.stamp)] = ServoResult(np.asarray(msg.joint_velocities, dtype=float),
                                                       float(msg.error_norm), int(msg.state))
    else:
        out.notes.append(f"no recorded {TOPICS['status']}: nothing to compare with")
    joints = joint_history(bag)
    dq: list[np.ndarray] = []
    de: list[float] = []
    rel_e: list[float] = []
    same_state = 0
    n = 0
    for _m, msg in decoded_messages(bag, edges_topic.name, max_frames):
        stamp = stamp_ns(msg.header.stamp)
        result = stage.process(edges_of(msg), joints_at(joints, stamp), stamp)
        n += 1
        old = recorded.get(stamp)
        if old is None:
            continue
        out.matched += 1
        dq.append(np.abs(result.qdot - old.qdot))
        de.append(abs(result.error_norm - old.error_norm))
        if old.error_norm > 0:
            rel_e.append(abs(result.error_norm - old.error_norm) / old.error_norm)
        same_state += result.state == old.state
    out.frames = n
    if dq:
        d = np.asarray(dq)
        for k in range(4):
            out.rows.append({"joint": f"q{k + 1}", "abs dqdot median [rad/s]": float(np.median(d[:, k])),
                             "abs dqdot max [rad/s]": float(d[:, k].max())})
    identical = sum(int(d.max() <= 1e-9) for d in dq)  # the same pairing and goal give the same command
    out.overall = {"cycles computed": n, "with recorded status": out.matched,
                   "state agrees [%]": 100.0 * same_state / out.matched if out.matched else None,
                   "same command (1e-9 rad/s) [%]": 100.0 * identical / out.matched if out.matched else None,
                   "abs(‖e‖ now - ‖e‖ then) max": _stat(de)[1],
                   "relative ‖e‖ difference max": _stat(rel_e)[1]}
    return out


def run(bag: Bag, stage_name: str, *, params_file: str | None = None, impl: str | None = None,
        options: Mapping[str, Any] | None = None, goal: list[float] | None = None,
        max_frames: int | None = None) -> Comparison:
    """Build the stage (default or ``impl``) and compare it with the recording."""
    try:
        params = load_model(bag, params_file)
    except ReportError as exc:
        raise ReprocessError(str(exc)) from None
    if params is None:
        raise ReprocessError("par4_description is not installed: no robot/camera model")
    if stage_name == "vision":
        stage = load_impl(impl)(params, bag, dict(options or {})) if impl else TrackerStage(params, bag, options)
        return reprocess_vision(bag, stage, params, max_frames)
    if stage_name == "servo":
        stage = load_impl(impl)(params, bag, dict(options or {})) if impl else ControllerStage(
            params, bag, options, goal)
        result = reprocess_servo(bag, stage, max_frames)
        if isinstance(stage, ControllerStage):
            result.notes.append(f"goal from {stage.goal_source}")
        return result
    raise ReprocessError(f"stage must be 'vision' or 'servo', not {stage_name!r}")


def write_outputs(result: Comparison, out_dir: Path) -> tuple[Path, Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    md = out_dir / f"reprocess_{result.stage}.md"
    md.write_text(f"# Re-processing: {result.stage}\n\n" + result.markdown(), encoding="utf-8")
    js = out_dir / f"reprocess_{result.stage}.json"
    js.write_text(json.dumps(result.to_dict(), indent=2), encoding="utf-8")
    return md, js
