"""The recorder node: subscribes (raw CDR, no deserialisation) to the topics it discovers, writes a bag.

``recorder_node --ros-args -p output_dir:=runs/x/bag -p include_regex:='^/(camera|servo)/'`` (or
``ros2 run par4_bag recorder_node ...``). Parameters: :mod:`par4_bag.recorder_params`. Every
``discovery_period`` it lists the graph's topics and subscribes to each new one that matches, with
the reliability and durability its publishers offer, and records their offered QoS.

SIGINT, SIGTERM and SIGHUP finish the bag (summary, index, ``metadata.yaml``) and exit 0: the node
runs through :func:`par4_runtime.ros_main.run_node` in its patient mode, where no signal interrupts
the file while a record is being written. After a SIGKILL, ``par4 bag recover`` rebuilds the bag
from the chunks already on disk.
"""

from __future__ import annotations

import errno
import re
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import rclpy
import yaml
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

from par4_bag import msgdefs
from par4_bag.decode import message_class
from par4_bag.mcap_writer import BagWriteError, BagWriter
from par4_bag.recorder import ReceptionClock, Recorder, TopicSink
from par4_bag.recorder_params import (
    IMAGE_EVERY_KEY,
    IMAGE_TYPE,
    SCHEMA,
    parse_custom_data,
    parse_topics,
    validate,
)
from par4_description.names import CLOCK
from par4_runtime.param_guard import install_parameter_guard
from par4_runtime.ros_main import declare_realtime_priority, run_node, stop_requested
from par4_runtime.ros_spin import DirectSpinner, take_on_demand, take_queued


def _policy(enum: Any, value: Any) -> str:
    try:
        return enum(int(value)).name.lower()
    except (ValueError, TypeError):
        return "unknown"


def qos_dict(q: QoSProfile) -> dict[str, Any]:
    """An offered QoS profile (from the graph) as the writer's plain dict (durations in ns)."""
    return {
        "history": _policy(HistoryPolicy, q.history),
        "depth": int(q.depth),
        "reliability": _policy(ReliabilityPolicy, q.reliability),
        "durability": _policy(DurabilityPolicy, q.durability),
        "deadline": int(q.deadline.nanoseconds),
        "lifespan": int(q.lifespan.nanoseconds),
        "liveliness": _policy(LivelinessPolicy, q.liveliness),
        "liveliness_lease_duration": int(q.liveliness_lease_duration.nanoseconds),
        "avoid_ros_namespace_conventions": bool(q.avoid_ros_namespace_conventions),
    }


def request_qos(offers: list[dict[str, Any]], depth: int) -> QoSProfile:
    """Reliable only if every publisher is, transient-local only if every publisher is (as rosbag2)."""
    reliable = bool(offers) and all(o["reliability"] == "reliable" for o in offers)
    latched = bool(offers) and all(o["durability"] == "transient_local" for o in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


# Every node publishes on these: the sequence numbers of writers that come and go interleave
# between two publisher counts, so holes in them are not losses.
SHARED_TOPICS = frozenset({"/parameter_events", "/rosout"})


def _writers(topic: str, publishers: int) -> int:
    """The publisher count the topic's loss count uses (several: holes are not counted)."""
    return max(2, publishers) if topic in SHARED_TOPICS else max(1, publishers)


def is_hidden(topic: str) -> bool:
    return any(part.startswith("_") for part in topic.split("/") if part)


def default_bag_dir() -> Path:
    return Path.cwd() / datetime.now(UTC).strftime("par4_bag_%Y%m%d_%H%M%S")


class RecorderNode(Node):
    """Discovery, subscriptions and parameters; the writing is :class:`par4_bag.recorder.Recorder`."""

    def __init__(self) -> None:
        super().__init__("recorder")
        # --- parameters (read-only: they fix the file being written) ----------------------------
        for spec in SCHEMA:
            self.declare_parameter(spec.name, spec.default, ParameterDescriptor(description=spec.description,
                                                                               read_only=True))
        install_parameter_guard(self)  # NOT_SET refused (rclpy would undeclare a parameter)
        # SCHED_FIFO below the loop's (e.g. 5 under a loop at 10) keeps what a SIGKILL can lose within
        # flush_period on a loaded machine: at normal scheduling a starved recorder receives late.
        declare_realtime_priority(self)
        self.cfg = validate({s.name: self.get_parameter(s.name).value for s in SCHEMA})
        custom = parse_custom_data(self.cfg["custom_data"])
        custom.update(self._model_custom_data())
        custom[IMAGE_EVERY_KEY] = str(self.cfg["image_every"])
        self._include = re.compile(self.cfg["include_regex"]) if self.cfg["include_regex"] else None
        self._exclude = re.compile(self.cfg["exclude_regex"]) if self.cfg["exclude_regex"] else None

        # --- the bag ----------------------------------------------------------------------------
        bag_dir = Path(self.cfg["output_dir"]) if self.cfg["output_dir"] else default_bag_dir()
        writer = BagWriter(bag_dir, self.cfg["compression"], self.cfg["chunk_size"], custom_data=custom,
                           compression_level=self.cfg["compression_level"])
        self.bag_dir = bag_dir
        self.recorder = Recorder(
            writer,
            flush_period=self.cfg["flush_period"],
            max_queue_bytes=int(self.cfg["max_queue_mb"] * 1024 * 1024),
            on_error=self._write_failed,
        )
        self._subs: dict[str, Any] = {}
        self._types: dict[str, str] = {}  # preset topics whose publishers were not seen yet
        self._skipped: set[str] = set()
        self._t0 = time.monotonic()
        every = self.cfg["image_every"]
        self.get_logger().info(
            f"recording to {writer.path} (compression {self.cfg['compression']}, chunk {self.cfg['chunk_size']} B"
            + (f", one image in {every}" if every > 1 else "") + ")"
        )
        # --- timers -----------------------------------------------------------------------------
        self.create_timer(self.cfg["discovery_period"], self.discover)
        if self.cfg["stats_period"] > 0:
            self.create_timer(self.cfg["stats_period"], self._log_counts)
        for topic, type_name in parse_topics(self.cfg["topics"]).items():
            self._subscribe(topic, type_name, None)
        self._use_sim_time()
        self._annotate()
        self.discover()

    def _write_failed(self, exc: BaseException) -> None:
        """The writer thread's error (a full disk...): one line saying what is kept and what to do."""
        r = self.recorder
        full = isinstance(exc, OSError) and exc.errno == errno.ENOSPC
        until = "" if r.on_disk_end_ns is None else " up to " + _utc(r.on_disk_end_ns)
        where = " -o <a folder on another disk>" if full else ""
        self.get_logger().error(
            f"writing the bag failed, recording stops: {exc}{' (the disk is full)' if full else ''}; "
            f"{r.on_disk} messages{until} are on disk in {r.writer.path}, later ones are not recorded; "
            f"`par4 bag recover {self.bag_dir}{where}` rebuilds the bag")

    def _annotate(self) -> None:
        """Bags get vision/edge_annotations (foxglove_msgs/ImageAnnotations) from leg_edges, for Foxglove."""
        if self.cfg["edge_annotations"]:
            from par4_bag.annotations import EdgeAnnotator

            annotate = EdgeAnnotator()  # sees every recorded message; writes what the regexes let through
            self.recorder.derive = lambda topic, data: [d for d in annotate(topic, data) if self.wanted(d[0])]

    def _use_sim_time(self) -> None:
        """With ``use_sim_time`` (lockstep runs) each message's log time is the ROS clock when it
        was received (:class:`par4_bag.recorder.ReceptionClock`); before the first /clock, the
        receive time. ``ros2 bag record --use-sim-time`` reads the clock when its callback runs,
        which on a loaded host is a backlog later.

        The /clock messages wait in their own subscription's queue and are taken each time a
        recorded message needs its log time: every /clock received before that message is then in
        hand, whatever order the callbacks ran in."""
        if not self.get_parameter("use_sim_time").value:
            return
        from rosgraph_msgs.msg import Clock

        shown = ReceptionClock()
        sub = self.create_subscription(Clock, CLOCK, lambda _msg: None,
                                       QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        take_on_demand(sub)

        def log_time(received_ns: int) -> int | None:
            for msg, info in take_queued(sub):
                shown.add(info["received_timestamp"], msg.clock.sec * 1_000_000_000 + msg.clock.nanosec)
            return shown.at(received_ns)

        self.recorder.clock = log_time

    def _model_custom_data(self) -> dict[str, str]:
        """The robot/camera model in use, so reports and re-processing use the same one."""
        try:
            from par4_description.params import params_to_dict
            from par4_runtime.node_params import declare_model_parameters
        except ImportError:
            return {}
        params = declare_model_parameters(self)  # ParamError (naming the key) when invalid
        return {"par4_params": yaml.safe_dump(params_to_dict(params), sort_keys=False)}

    def wanted(self, topic: str) -> bool:
        if not self.cfg["include_hidden"] and is_hidden(topic):
            return False
        if self._include is not None and not self._include.search(topic):
            return False
        return not (self._exclude is not None and self._exclude.search(topic))

    def discover(self) -> None:
        """Subscribe to each new matching topic that has a publisher; update publisher counts."""
        for topic, types in self.get_topic_names_and_types():
            if topic in self._skipped or not self.wanted(topic):
                continue
            pubs = self.get_publishers_info_by_topic(topic)
            if topic in self._subs:
                self.recorder.sinks[topic].publishers = _writers(topic, len(pubs))
                preset = self._types.pop(topic, None)
                if preset is not None and types != [preset]:
                    self.get_logger().error(f"{topic} is published as {types}, not {preset} as the 'topics' "
                                            "parameter says: it is not recorded")
                elif preset is not None and pubs and any(qos_dict(p.qos_profile)["reliability"] != "reliable"
                                                         for p in pubs):
                    self.get_logger().warning(f"{topic} has best-effort publishers: the preset reliable "
                                              "subscription does not receive them")
                continue
            if not pubs:
                continue  # only subscribers so far: wait for a publisher (and its QoS)
            if len(types) != 1:
                self._skip(topic, f"has several types {types}")
                continue
            self._subscribe(topic, types[0], pubs)

    def _skip(self, topic: str, why: str) -> None:
        self._skipped.add(topic)
        self.get_logger().warning(f"not recording {topic}: {why}")

    def _subscribe(self, topic: str, type_name: str, pubs: list[Any] | None) -> None:
        """Subscribe raw; ``pubs`` None: a preset topic, subscribed before it has publishers."""
        try:
            cls = message_class(type_name)
        except (ImportError, AttributeError, ValueError):
            self._skip(topic, f"type {type_name} is not installed here")
            return
        definition = msgdefs.definition(type_name)
        if not definition.encoding:
            self.get_logger().warning(f"{topic}: no .msg text found for {type_name}; recorded without a schema text")
        sink: TopicSink
        every = self.cfg["image_every"] if type_name == IMAGE_TYPE else 1
        if pubs is None:
            offers: Any = lambda: [qos_dict(p.qos_profile) for p in self.get_publishers_info_by_topic(topic)]  # noqa: E731
            # /tf_static is latched by convention: a volatile subscriber would miss what was sent before
            durability = "transient_local" if topic == "/tf_static" else "volatile"
            qos = request_qos([{"reliability": "reliable", "durability": durability}], self.cfg["queue_depth"])
            sink = self.recorder.add_topic(topic, definition, offers, every)
            self._types[topic] = type_name
        else:
            if not definition.type_hash and pubs[0].topic_type_hash:
                definition = msgdefs.MessageDefinition(
                    definition.type_name, definition.encoding, definition.text, str(pubs[0].topic_type_hash)
                )
            offers = [qos_dict(p.qos_profile) for p in pubs]
            sink = self.recorder.add_topic(topic, definition, offers, every)
            sink.publishers = _writers(topic, len(pubs))
            qos = request_qos(offers, self.cfg["queue_depth"])
        self._subs[topic] = self.create_subscription(cls, topic, sink, qos, raw=True)
        kept = f", one message in {every} recorded" if every > 1 else ""
        self.get_logger().info(f"subscribed to {topic} [{type_name}] ({qos.reliability.name.lower()}{kept})")

    def _log_counts(self) -> None:
        c = self.recorder.counts()
        total = sum(v["received"] for v in c.values())
        drops = self.recorder.drops()
        backlog = self.recorder.backlog_bytes() / 1e6
        msg = f"{len(c)} topics, {total} messages, {drops} drops seen, backlog {backlog:.1f} MB"
        # Two call sites: rclpy refuses a change of severity at one logging call site (ValueError).
        if drops:
            self.get_logger().warning(msg)
        else:
            self.get_logger().info(msg)

    def finish(self) -> dict[str, Any]:
        """Finish the bag; log the per-topic table."""
        elapsed = time.monotonic() - self._t0
        info = self.recorder.stop()
        self.get_logger().info(
            f"bag closed: {self.bag_dir} ({info['message_count']} messages, {self.recorder.drops()} drops seen, "
            f"longest reception to disk {self.recorder.max_flush_delay * 1e3:.0f} ms)\n"
            + self.recorder.table(elapsed)
        )
        return info


def _utc(t_ns: int) -> str:
    return datetime.fromtimestamp(t_ns * 1e-9, UTC).strftime("%H:%M:%S.%f")[:-3] + " UTC"


def drain(spinner: DirectSpinner, node: RecorderNode, limit: float = 3.0, quiet: float = 0.1) -> None:
    """Take what the middleware already holds for us (a recorder behind its publishers) before
    closing: spin until nothing arrived for ``quiet`` seconds, at most ``limit`` seconds."""

    def received() -> int:
        return sum(s.counts.received for s in node.recorder.sinks.values())

    deadline = time.monotonic() + limit
    last, idle_since = received(), time.monotonic()
    while time.monotonic() < deadline and node.recorder.error is None and rclpy.ok():
        spinner.spin_once(timeout_sec=0.02)
        now, count = time.monotonic(), received()
        if count != last:
            last, idle_since = count, now
        elif now - idle_since > quiet:
            return


def _record(node: RecorderNode) -> int:
    """Spin until a signal, a shutdown or a write error, then take what is still on its way; -> 1 on
    a write error."""
    spinner = DirectSpinner(node)  # ~2000 messages/s in a 250 Hz demo: no per-message executor set-up
    try:
        while not stop_requested() and rclpy.ok() and node.recorder.error is None:
            spinner.spin_once(timeout_sec=0.1)
        drain(spinner, node)
    finally:
        spinner.destroy()
    return 1 if node.recorder.error is not None else 0


def _finish(node: RecorderNode) -> int:
    try:
        node.finish()
    except Exception as exc:  # the file could not be finished: say so, exit 1
        print(f"recorder_node: error: the bag {node.bag_dir} is not finished: {exc}\n"
              + node.recorder.table(time.monotonic() - node._t0), file=sys.stderr)
        return 1
    return 0


def main(args: list[str] | None = None) -> int:
    # patient: SIGINT, SIGTERM and SIGHUP finish the bag; no second signal interrupts the writing
    return run_node(RecorderNode, args, "recorder_node", refused=(ValueError, BagWriteError), spin=_record,
                    on_exit=_finish, patient=True)


if __name__ == "__main__":
    sys.exit(main())
