"""Replay a bag: republish its serialized messages with their recorded timing (the ROS side).

Timing and selection are :mod:`par4_bag.schedule`; this module owns the publishers. Each topic is
republished with its recorded type and the reliability/durability its publishers offered; the
CDR bytes go out unchanged (``Publisher.publish(bytes)``), so the headers keep their stamps. A topic
whose bag schema lays its fields out otherwise than the installed type (a bag recorded before a
field was added) is re-encoded in the installed layout by the reader thread
(:func:`par4_bag.decode.transcode`), so a subscriber of the installed type reads it right.
"""

from __future__ import annotations

import contextlib
import os
import queue
import select
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from par4_bag.decode import DecodeError, message_class, same_layout, transcode
from par4_bag.reader import Bag, BagMessage
from par4_bag.schedule import JitterStats, ReplayClock, qos_settings, select_topics
from par4_description.names import CLOCK


@dataclass
class PlayOptions:
    rate: float = 1.0
    loop: bool = False
    start_offset: float = 0.0  # [s] from the bag start
    duration: float | None = None  # [s] of bag time, None = to the end
    topics: list[str] | None = None
    include: str | None = None
    exclude: str | None = None
    remap: dict[str, str] = field(default_factory=dict)
    clock_hz: float = 0.0  # 0 = no /clock
    delay: float = 1.0  # [s] between creating the publishers and the first message (discovery)
    wait_subscribers: float = 0.0  # [s] longest wait for a subscriber on every topic, after the delay
    keys: bool = True  # space bar toggles pause when stdin is a terminal


@dataclass
class PlayResult:
    published: Counter = field(default_factory=Counter)
    skipped: dict[str, str] = field(default_factory=dict)  # topic -> why
    loops: int = 0
    clock_messages: int = 0
    interrupted: bool = False
    jitter: dict[str, float] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)


def replay_qos(offered: str, depth: int = 10) -> QoSProfile:
    s = qos_settings(offered)
    reliable = s["reliability"] == "reliable"
    latched = s["durability"] == "transient_local"
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


class _Keys:
    """Space toggles pause while stdin is a terminal (cbreak mode, restored on close)."""

    def __init__(self, on_toggle: Callable[[], None]) -> None:
        self._on_toggle = on_toggle
        self._stop = threading.Event()
        self._saved: Any = None
        self._thread: threading.Thread | None = None
        if not sys.stdin.isatty():
            return
        import termios
        import tty

        fd = sys.stdin.fileno()
        self._saved = termios.tcgetattr(fd)
        tty.setcbreak(fd)
        self._thread = threading.Thread(target=self._run, args=(fd,), daemon=True)
        self._thread.start()

    def _run(self, fd: int) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([fd], [], [], 0.2)
            if ready and os.read(fd, 1) == b" ":
                self._on_toggle()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self._saved is not None:
            import termios

            termios.tcsetattr(sys.stdin.fileno(), termios.TCSADRAIN, self._saved)


class Player:
    """Publishers for the selected topics of ``bag`` on ``node``; :meth:`run` plays them."""

    def __init__(self, bag: Bag, node: Node, options: PlayOptions, log: Callable[[str], None] = print) -> None:
        self.bag, self.node, self.opts, self.log = bag, node, options, log
        self.result = PlayResult()
        self.toggle_requested = False
        self.stop_requested = False
        names = select_topics(bag.topics, options.topics, options.include, options.exclude)
        if options.clock_hz > 0 and CLOCK in names:
            names.remove(CLOCK)
            self.result.skipped[CLOCK] = "recorded /clock replaced by --clock"
        self.publishers: dict[str, Any] = {}
        self.transcoded: set[str] = set()  # topics re-encoded in the installed layout
        for name in names:
            info = bag.topics[name]
            try:
                cls = message_class(info.type_name)
            except (ImportError, AttributeError, ValueError):
                self.result.skipped[name] = f"type {info.type_name or '?'} is not installed here"
                continue
            out = options.remap.get(name, name)
            self.publishers[name] = node.create_publisher(cls, out, replay_qos(info.qos))
            if not same_layout(info.type_name, info.definition if info.schema_encoding == "ros2msg" else ""):
                self.transcoded.add(name)
        self.clock_pub = None
        if options.clock_hz > 0:
            from rosgraph_msgs.msg import Clock

            self.clock_pub = node.create_publisher(Clock, CLOCK, QoSProfile(depth=10))

    def all_subscribed(self) -> bool:
        return all(p.get_subscription_count() > 0 for p in self.publishers.values())

    def request_toggle(self) -> None:
        self.toggle_requested = True

    def _publish_clock(self, t_ns: int) -> None:
        from rosgraph_msgs.msg import Clock

        from par4_runtime.stamps import set_stamp

        msg = Clock()
        set_stamp(msg.clock, max(0, t_ns))
        self.clock_pub.publish(msg)
        self.result.clock_messages += 1

    def _wait(self, clock: ReplayClock, t_ns: int, next_tick: list[float]) -> bool:
        """Sleep until the message at bag time ``t_ns`` is due; False when asked to stop."""
        period = 1.0 / self.opts.clock_hz if self.clock_pub is not None else None
        while True:
            if self.stop_requested:
                return False
            if self.toggle_requested:
                self.toggle_requested = False
                self.log("paused" if clock.toggle_pause() else "resumed")
            now = time.monotonic()
            if clock.paused:
                time.sleep(0.05)
                continue
            if period is not None and now >= next_tick[0]:
                self._publish_clock(clock.bag_time(now))
                next_tick[0] = max(next_tick[0] + period, now)
            target = clock.due(t_ns)
            if now >= target:
                return True
            wake = min(target, next_tick[0]) if period is not None else target
            time.sleep(min(max(wake - now, 0.0), 0.05))

    def _prefetch(self, bag_0: int, end: int | None, depth: int = 256) -> Iterator[BagMessage]:
        """The messages, read and decompressed ahead by a thread so the publishing loop only waits."""
        q: queue.Queue[Any] = queue.Queue(maxsize=depth)
        done = object()
        cancel = threading.Event()

        def read() -> None:
            try:
                for m in self.bag.messages(topics=list(self.publishers), start_ns=bag_0, end_ns=end):
                    if m.topic in self.transcoded:
                        try:
                            m = replace(m, data=transcode(m))
                        except DecodeError as exc:
                            self.result.problems.append(f"{m.topic}: a message at {m.log_time} not replayed ({exc})")
                            continue
                    while not cancel.is_set():
                        try:
                            q.put(m, timeout=0.1)
                            break
                        except queue.Full:
                            continue
                    if cancel.is_set():
                        return
            finally:
                q.put(done)

        thread = threading.Thread(target=read, name="par4_replay_reader", daemon=True)
        thread.start()
        try:
            while (m := q.get()) is not done:
                yield m
        finally:
            cancel.set()
            with contextlib.suppress(queue.Empty):
                while True:
                    q.get_nowait()
            thread.join(timeout=2.0)

    def run(self) -> PlayResult:
        bag, opts = self.bag, self.opts
        start = bag.start_ns
        if start is None or not self.publishers:
            self.result.problems.append("nothing to replay")
            return self.result
        bag_0 = start + int(opts.start_offset * 1e9)
        end = bag_0 + int(opts.duration * 1e9) if opts.duration is not None else None
        jitter = JitterStats()
        keys = _Keys(self.request_toggle) if opts.keys else None
        switch = sys.getswitchinterval()
        sys.setswitchinterval(0.0005)  # the reader thread must hand the GIL back quickly
        try:
            deadline = time.monotonic() + max(0.0, opts.delay)
            while time.monotonic() < deadline and not self.stop_requested:
                time.sleep(0.02)
            deadline = time.monotonic() + max(0.0, opts.wait_subscribers)
            while time.monotonic() < deadline and not self.stop_requested and not self.all_subscribed():
                time.sleep(0.02)
            if opts.wait_subscribers > 0 and not self.all_subscribed():
                lonely = [t for t, p in self.publishers.items() if p.get_subscription_count() == 0]
                self.result.problems.append(f"no subscriber after {opts.wait_subscribers} s on {lonely}")
            clock = ReplayClock(bag_0, opts.rate)
            while not self.stop_requested:
                clock.restart(bag_0)
                next_tick = [time.monotonic()]
                for m in self._prefetch(bag_0, end):
                    if not self._wait(clock, m.log_time, next_tick):
                        break
                    jitter.add(time.monotonic() - clock.due(m.log_time))
                    self.publishers[m.topic].publish(m.data)
                    self.result.published[m.topic] += 1
                self.result.loops += 1
                if not opts.loop:
                    break
        finally:
            sys.setswitchinterval(switch)
            if keys is not None:
                keys.close()
        self.result.interrupted = self.stop_requested
        self.result.jitter = jitter.summary()
        self.result.problems.extend(bag.problems)
        return self.result
