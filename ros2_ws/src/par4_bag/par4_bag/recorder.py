"""The recorder's core: counts what arrives, queues it, writes it from one thread (no rclpy).

The subscription callbacks only call :meth:`TopicSink.__call__` (count, check the publisher's
sequence number, append to a queue); a writer thread builds the chunks, compresses them and writes
them. A chunk is written out (to the OS: a SIGKILL of this process then loses nothing of it) once its
first message was *received* half a ``flush_period`` ago, by its receive time, so the time a message
spent in the backlog counts too; flushes are at least ``flush_period / 8`` apart, so a writer behind
its input catches up in chunks rather than one message at a time. :attr:`Recorder.max_flush_delay`
is the longest a message waited between its reception and the disk: what a SIGKILL can lose, with
what the middleware had not handed over yet. Drops it can see, per topic:

- ``seq_gaps``: holes in the publisher's sequence numbers (only while the topic has one publisher;
  these are messages the middleware never delivered);
- ``overflow``: messages refused because the writer's backlog exceeded ``max_queue_bytes``.

Not a drop: ``skipped``, the messages a topic's ``every`` (the node's ``image_every``) leaves out on
purpose, kept when ``(sequence number - 1) % every == 0`` so that a lost message does not shift
which are kept.
"""

from __future__ import annotations

import bisect
import json
import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

from par4_bag.mcap_writer import BagWriteError, BagWriter
from par4_bag.msgdefs import MessageDefinition
from par4_runtime.sequence import SequenceGaps

_STOP = object()


@dataclass
class TopicCounts:
    received: int = 0
    written: int = 0
    bytes: int = 0
    seq_gaps: int = 0
    overflow: int = 0
    skipped: int = 0  # left out by ``TopicSink.every`` (not a drop)


class TopicSink:
    """The callable a raw subscription calls with (CDR bytes, message info dict)."""

    __slots__ = ("name", "counts", "every", "_gaps", "_rec", "_deferred")

    def __init__(self, name: str, recorder: Recorder, every: int = 1) -> None:
        self.name = name
        self.counts = TopicCounts()
        self.every = every  # record one message in this many (by sequence number)
        self._gaps = SequenceGaps()
        self._rec = recorder
        self._deferred: tuple[MessageDefinition, Callable[[], Sequence[Mapping[str, Any]]]] | None = None

    @property
    def publishers(self) -> int:
        return self._gaps.publishers

    @publishers.setter
    def publishers(self, n: int) -> None:
        self._gaps.publishers = n

    def __call__(self, data: bytes, info: Mapping[str, Any] | None) -> None:  # no default: rclpy then passes info
        if self._deferred is not None:  # a topic subscribed before it had a publisher: register it now
            definition, offers = self._deferred
            self._deferred = None
            self._rec._queue.put((None, (self.name, definition, list(offers()))))
        c = self.counts
        c.received += 1
        now = time.time_ns()
        log_time = pub_time = now
        seq = 0
        if info:
            log_time = info.get("received_timestamp") or now
            pub_time = info.get("source_timestamp") or log_time
            seq = info.get("publication_sequence_number") or 0
            c.seq_gaps += self._gaps.update_info(info)
        if self.every > 1 and ((seq or c.received) - 1) % self.every:
            c.skipped += 1
            return
        if self._rec.clock is not None:  # use_sim_time: the ROS clock at the reception (see ReceptionClock)
            log_time = self._rec.clock(log_time) or log_time
        self._rec._enqueue(self, data, log_time, pub_time, seq)


class ReceptionClock:
    """The ROS clock (/clock) as it stood when a message was received, for sim-time log times.

    The log time of a message recorded with ``use_sim_time`` is the /clock value last received
    before it, both by their reception times in the middleware (the message info's
    ``received_timestamp``). Reading the node's clock when the callback runs instead stamps a
    message that waited in its queue with a later tick (the callbacks take one message per
    subscription and wake-up): beside six busy processes, robot markers up to 10 frames late, and
    a replay's timing is the bag's.
    """

    def __init__(self, keep: int = 4096) -> None:
        self._received: deque[int] = deque(maxlen=keep)
        self._clock: deque[int] = deque(maxlen=keep)

    def add(self, received_ns: int, clock_ns: int) -> None:
        """A /clock message showing ``clock_ns``, received at ``received_ns`` (in reception order)."""
        if self._received and received_ns < self._received[-1]:  # the system clock stepped back
            self._received.clear()
            self._clock.clear()
        self._received.append(int(received_ns))
        self._clock.append(int(clock_ns))

    def at(self, received_ns: int) -> int | None:
        """The clock shown by the last /clock received at or before ``received_ns``; None if none was."""
        i = bisect.bisect_right(self._received, received_ns)
        return self._clock[i - 1] if i else None


class Recorder:
    """Queue and write messages of many topics into one :class:`BagWriter`."""

    def __init__(
        self,
        writer: BagWriter,
        flush_period: float = 0.2,
        max_queue_bytes: int = 512 * 1024 * 1024,
        on_error: Callable[[BaseException], None] | None = None,
    ) -> None:
        self.writer = writer
        self.flush_period = float(flush_period)
        self.max_queue_bytes = int(max_queue_bytes)
        self.sinks: dict[str, TopicSink] = {}
        # receive time [ns, system clock] -> log time [ns]; None or a None result: the receive time
        self.clock: Callable[[int], int | None] | None = None
        # topic, CDR -> [(topic, definition, CDR)] written after it, same times (bag annotations)
        self.derive: Callable[[str, bytes], list[tuple[str, MessageDefinition, bytes]]] | None = None
        self.error: BaseException | None = None
        self._on_error = on_error
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self.max_flush_delay = 0.0  # [s] longest reception -> disk of a message (writer thread)
        self.flushes = 0
        # what a failed write leaves: the messages of the chunks handed to the OS before it
        self.on_disk = 0  # messages
        self.on_disk_end_ns: int | None = None  # newest log time among them
        self._written = 0
        self._written_end_ns: int | None = None
        self._pushed_bytes = 0  # written by the callbacks' thread only
        self._written_bytes = 0  # written by the writer thread only
        self._thread = threading.Thread(target=self._run, name="par4_bag_writer", daemon=True)
        self._started = time.monotonic()
        self._thread.start()

    # --- called from the ROS side --------------------------------------------------------------
    def add_topic(
        self,
        name: str,
        definition: MessageDefinition,
        qos_profiles: Sequence[Mapping[str, Any]] | Callable[[], Sequence[Mapping[str, Any]]] = (),
        every: int = 1,
    ) -> TopicSink:
        """Declare a topic (its channel is registered by the writer thread); return its sink, which
        records one message in ``every``.

        ``qos_profiles`` may be a function: the channel is then registered when the first message
        arrives, with the offers the function returns then (a topic subscribed before it had a
        publisher has no offered QoS to record yet; a topic without messages gets no channel)."""
        if name in self.sinks:
            return self.sinks[name]
        sink = TopicSink(name, self, every)
        self.sinks[name] = sink
        if callable(qos_profiles):
            sink._deferred = (definition, qos_profiles)
        else:
            self._queue.put((None, (name, definition, list(qos_profiles))))
        return sink

    def _enqueue(self, sink: TopicSink, data: bytes, log_time: int, pub_time: int, seq: int) -> None:
        size = len(data)
        if self.error is not None or self._pushed_bytes - self._written_bytes + size > self.max_queue_bytes:
            sink.counts.overflow += 1
            return
        self._pushed_bytes += size
        self._queue.put((sink, (data, log_time, pub_time, seq)))

    def backlog_bytes(self) -> int:
        return max(0, self._pushed_bytes - self._written_bytes)

    # --- the writer thread ---------------------------------------------------------------------
    def _run(self) -> None:
        writer = self.writer
        due_ns = int(self.flush_period * 0.5e9)  # a chunk goes out once its first message is this old
        gap = self.flush_period / 8.0  # [s] between two flushes at least
        first_ns: int | None = None  # receive time (system clock) of the chunk's first message
        last_flush = time.monotonic() - gap
        get = self._queue.get
        while True:
            if first_ns is None:
                timeout = self.flush_period
            else:
                wait_due = (first_ns + due_ns - time.time_ns()) * 1e-9
                timeout = max(0.0, wait_due, last_flush + gap - time.monotonic())
            try:
                item = get(timeout=timeout)
            except queue.Empty:
                item = None
            if item is _STOP:
                break
            try:
                if item is not None:
                    sink, payload = item
                    if sink is None:
                        name, definition, qos = payload
                        writer.add_topic(name, definition, qos)
                    else:
                        data, log_time, pub_time, seq = payload
                        writer.write(sink.name, data, log_time, pub_time, seq)
                        if self.derive is not None:
                            self._write_derived(sink.name, data, log_time, pub_time)
                        sink.counts.written += 1
                        sink.counts.bytes += len(data)
                        self._written_bytes += len(data)
                        self._written += 1
                        if self._written_end_ns is None or log_time > self._written_end_ns:
                            self._written_end_ns = log_time
                        if first_ns is None or log_time < first_ns:
                            first_ns = log_time
                if (first_ns is not None and time.time_ns() - first_ns >= due_ns
                        and time.monotonic() - last_flush >= gap):
                    writer.flush()
                    self.on_disk, self.on_disk_end_ns = self._written, self._written_end_ns
                    self.max_flush_delay = max(self.max_flush_delay, (time.time_ns() - first_ns) * 1e-9)
                    self.flushes += 1
                    first_ns, last_flush = None, time.monotonic()
            except Exception as exc:  # disk full, closed file...: stop writing, keep counting
                self.error = exc
                if self._on_error is not None:
                    self._on_error(exc)
                break

    def _write_derived(self, topic: str, data: bytes, log_time: int, pub_time: int) -> None:
        try:
            derived = self.derive(topic, data)
        except Exception:  # a message the derivation cannot read is recorded as it is, nothing more
            return
        for name, definition, out in derived:
            self.writer.add_topic(name, definition)
            self.writer.write(name, out, log_time, pub_time)

    def stop(self, custom_data: Mapping[str, str] | None = None) -> dict[str, Any]:
        """Write what is queued, finish the file and ``metadata.yaml``; return the bag metadata.

        After a write error the file is closed as it is (its complete chunks readable, `par4 bag
        recover` rebuilds it) and :class:`BagWriteError` raised: a summary written after a chunk
        that was cut short would index bytes that are not there."""
        if self._thread.is_alive():
            self._queue.put(_STOP)
            self._thread.join()
        if self.error is not None:
            self.writer.abandon()
            received = sum(c.counts.received for c in self.sinks.values())
            raise BagWriteError(f"write error ({self.error}): {self.on_disk} messages on disk, the "
                                f"{received - self.on_disk} received after them not recorded")
        extra = dict(custom_data or {})
        extra["par4_recorder_counts"] = json.dumps(self.counts(), separators=(",", ":"), sort_keys=True)
        return self.writer.close(extra)

    # --- reporting -----------------------------------------------------------------------------
    def counts(self) -> dict[str, dict[str, int]]:
        return {name: asdict(s.counts) for name, s in sorted(self.sinks.items())}

    def drops(self) -> int:
        return sum(s.counts.seq_gaps + s.counts.overflow for s in self.sinks.values())

    def table(self, elapsed: float | None = None) -> str:
        """Per-topic counts as a Markdown table (received, written, rate, drops)."""
        elapsed = time.monotonic() - self._started if elapsed is None else elapsed
        rows = ["| topic | received | written | rate [Hz] | seq gaps | overflow | skipped (1 in N kept) |",
                "|---|---:|---:|---:|---:|---:|---:|"]
        for name, s in sorted(self.sinks.items()):
            c = s.counts
            rate = c.received / elapsed if elapsed > 0 else 0.0
            kept = f" (N = {s.every})" if s.every > 1 else ""
            rows.append(f"| {name} | {c.received} | {c.written} | {rate:.1f} | {c.seq_gaps} | {c.overflow} | "
                        f"{c.skipped}{kept} |")
        return "\n".join(rows)
