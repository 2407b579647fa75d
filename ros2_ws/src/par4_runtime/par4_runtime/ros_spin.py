"""Spin one node with its subscriptions on a direct path (rclpy is imported when called).

``rclpy.spin`` rebuilds the wait set, the handle contexts and a task per callback on every
message: about 0.15 ms of Python per message on the project's machine, once per hop of the loop
(sim -> vision -> servo). :class:`DirectSpinner` waits on all the node's entities in one rcl wait
set it keeps, and calls the callbacks of ready subscriptions straight away (take, then call: what
the executor does, without the task machinery), and so of ready timers (rearm, then call; a
servo's 200 Hz watchdog through the executor cost a fifth of a core). Every other ready entity
(services such as the parameter services, clients, guard conditions, waitables such as QoS
events, coroutine callbacks) goes through an ordinary ``SingleThreadedExecutor.spin_once(0)``, so
their semantics are rclpy's own.

Waitables (here: the QoS event handlers rclpy gives every publisher and subscription, about 20 per
node) are not in the direct wait set: adding them and asking each whether it is ready cost about
0.25 ms per wake-up, a quarter of a core at the loop's message rates. They are served by the
executor every :data:`WAITABLE_PERIOD` instead, so a QoS event (incompatible QoS, lost messages)
is reported at most that late.

The direct path serves subscriptions whose callback is a plain function (of the message, or of
the message and its info); a coroutine callback goes through the executor. A subscription marked
with :func:`take_on_demand` is left out of the direct wait set: its messages wait in its queue
until the node takes them with :func:`take_queued` (a node that needs the joint states only when
an image comes need not wake up for each of them).

rclpy has no public wait set: the direct path needs rclpy's private ``_rclpy_pybind11.WaitSet``
(the executor's own), reached only through :func:`_wait_set_class`. Where it is missing (another
rclpy) or ``PAR4_PUBLIC_EXECUTOR=1`` is set, every entity goes through the public executor: the
same semantics, the per-message cost of ``rclpy.spin``.
"""

from __future__ import annotations

import inspect
import time
from collections.abc import Callable
from typing import Any

__all__ = ["WAITABLE_PERIOD", "DirectSpinner", "spin_direct", "take_on_demand", "take_queued"]

WAITABLE_PERIOD = 0.1  # [s] how often the direct path hands the waitables (QoS events) to the executor
ON_DEMAND = "_par4_on_demand"  # attribute of a subscription the direct path does not wait on


_held_group: Any = None


def take_on_demand(subscription: Any, on: bool = True) -> None:
    """Leave ``subscription`` out of every wait (``on``), or put it back: its messages then wait in
    its queue for :func:`take_queued`. The executor (the public path, and the direct path's calls
    for services and QoS events) is kept off it by a callback group that never executes."""
    global _held_group
    if _held_group is None:
        from rclpy.callback_groups import CallbackGroup

        class _Held(CallbackGroup):
            def can_execute(self, entity: Any) -> bool:
                return False

            def beginning_execution(self, entity: Any) -> bool:
                return False

            def ending_execution(self, entity: Any) -> None:
                pass

        _held_group = _Held()
    held = getattr(subscription, ON_DEMAND, False)
    if on and not held:
        subscription._par4_callback_group = subscription.callback_group
        subscription.callback_group = _held_group
    elif held and not on:
        subscription.callback_group = subscription._par4_callback_group
    setattr(subscription, ON_DEMAND, bool(on))


def _wait_set_class() -> Any:
    """rclpy's private WaitSet class, or None: use the public executor only."""
    import os

    if os.environ.get("PAR4_PUBLIC_EXECUTOR", "") not in ("", "0"):
        return None
    try:
        from rclpy import _rclpy_pybind11
    except ImportError:
        return None
    return getattr(_rclpy_pybind11, "WaitSet", None)


class DirectSpinner:
    """Spin ``node`` until its context shuts down or ``until()`` (see :meth:`spin`); with rclpy's
    signal handlers Ctrl-C raises KeyboardInterrupt as in rclpy.spin (the nodes use
    :func:`par4_runtime.ros_main.init_ros` instead: a stop flag)."""

    def __init__(self, node: Any) -> None:
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerGuardCondition

        self.node = node
        self.context = node.context
        self.executor = SingleThreadedExecutor(context=self.context)  # everything but subscriptions
        self.executor.add_node(node)
        # woken by SIGINT like the executor's own wait (an external shutdown: within the timeout)
        self._sigint_gc = SignalHandlerGuardCondition(self.context)
        self._destroyed = False
        self._layout: tuple | None = None
        self._wait_set: Any = None
        self._direct: dict[int, bool] = {}
        self._direct_timers: set[int] = set()
        self._next_waitables = 0.0  # time.monotonic() at which the executor serves the waitables next
        self.direct_calls = 0
        self.executor_calls = 0
        self._WaitSet = _wait_set_class()
        self.direct = self._WaitSet is not None  # False: everything through the public executor

    def _rebuild(self, layout: tuple, subs: tuple, timers: tuple, services: tuple, clients: tuple,
                 guards: tuple, waitables: tuple) -> None:
        from rclpy.subscription import Subscription

        counts = [len(subs), len(guards) + 1, len(timers), len(clients), len(services), 0]
        for w in waitables:
            e = w.get_num_entities()
            for i, k in enumerate(("num_subscriptions", "num_guard_conditions", "num_timers", "num_clients",
                                   "num_services", "num_events")):
                counts[i] += getattr(e, k)
        self._wait_set = self._WaitSet(*counts, self.context.handle)
        # id -> whether the callback takes the message info too
        self._direct = {
            id(s): s._callback_type is Subscription.CallbackType.WithMessageInfo
            for s in subs if not inspect.iscoroutinefunction(s.callback)
        }
        self._direct_timers = {id(t) for t in timers if not inspect.iscoroutinefunction(t.callback)}
        self._layout = layout

    def spin_once(self, timeout_sec: float = 0.1) -> None:
        """Wait at most ``timeout_sec`` for work, then do all the work that is ready."""
        if not self.direct:
            self.executor_calls += 1
            self.executor.spin_once(timeout_sec=timeout_sec)
            return
        n = self.node
        subs, timers, services, clients, guards, waitables = (
            tuple(n.subscriptions), tuple(n.timers), tuple(n.services), tuple(n.clients), tuple(n.guards),
            tuple(n.waitables))
        layout = (len(subs), len(timers), len(services), len(clients), len(guards), tuple(map(id, waitables)))
        if layout != self._layout:
            self._rebuild(layout, subs, timers, services, clients, guards, waitables)
        ws = self._wait_set
        ws.clear_entities()
        for s in subs:
            if not getattr(s, ON_DEMAND, False):
                ws.add_subscription(s.handle)
        for t in timers:
            ws.add_timer(t.handle)
        for c in clients:
            ws.add_client(c.handle)
        for v in services:
            ws.add_service(v.handle)
        for g in guards:
            ws.add_guard_condition(g.handle)
        ws.add_guard_condition(self._sigint_gc.handle)
        now = time.monotonic()
        serve_waitables = bool(waitables) and now >= self._next_waitables
        if waitables:
            timeout_sec = min(timeout_sec, max(self._next_waitables - now, 0.0))
        with self.context.handle:  # as rclpy's executor: the context is not destroyed under the wait
            ws.wait(int(timeout_sec * 1e9))
        if not self.context.ok():
            return
        ready = ws.get_ready_entities("subscription")
        other = False
        for s in subs:
            if s.handle.pointer in ready:
                with_info = self._direct.get(id(s))
                if with_info is not None:
                    taken = s.handle.take_message(s.msg_type, s.raw)
                    if taken is not None:
                        self.direct_calls += 1
                        if with_info:
                            s.callback(*taken)
                        else:
                            s.callback(taken[0])
                else:
                    other = True
        ready_timers = ws.get_ready_entities("timer")
        if ready_timers:
            for t in timers:
                if t.handle.pointer in ready_timers:
                    if id(t) not in self._direct_timers:  # a coroutine: the executor's task machinery
                        other = True
                        continue
                    with t.handle:  # as the executor's _take_timer: rearm, then call
                        t.handle.call_timer()
                    self.direct_calls += 1
                    t.callback()
        other = other or bool(ws.get_ready_entities("service") or ws.get_ready_entities("client"))
        guards_ready = ws.get_ready_entities("guard_condition")
        for g in guards:
            if g.handle.pointer in guards_ready:  # this wait took the trigger: hand it to the executor
                g._executor_triggered = True
                other = True
        if serve_waitables:
            self._next_waitables = time.monotonic() + WAITABLE_PERIOD
            other = True
        if other:
            # One entity per call, as rclpy's spin_once; what is still ready wakes the next wait.
            self.executor_calls += 1
            self.executor.spin_once(timeout_sec=0)

    def spin(self, until: Callable[[], bool] | None = None) -> None:
        """Spin until the context shuts down, or ``until()`` is true (checked at least every 0.1 s)."""
        while self.context.ok() and not (until is not None and until()):
            self.spin_once()

    def destroy(self) -> None:
        """Release the guard conditions and the executor (the node stays)."""
        if self._destroyed:
            return
        self._destroyed = True
        if self._wait_set is not None:  # finalised now, before the node's entities and the context
            self._wait_set.destroy_when_not_in_use()
            self._wait_set = None
            self._layout = None
        self.executor.remove_node(self.node)
        self._sigint_gc.destroy()
        self.executor.shutdown(timeout_sec=0)


def spin_direct(node: Any, until: Callable[[], bool] | None = None) -> None:
    """``rclpy.spin(node)`` with the direct subscription path of :class:`DirectSpinner` (``until``:
    see :meth:`DirectSpinner.spin`)."""
    spinner = DirectSpinner(node)
    try:
        spinner.spin(until)
    finally:
        spinner.destroy()


def take_queued(subscription: Any) -> list[tuple[Any, Any]]:
    """Every message waiting in ``subscription``'s queue, oldest first, as (message, info) pairs
    (the message as the subscription takes it: raw bytes or a message object), taken as rclpy's
    executor takes one; [] when none waits. For a node that answers the newest of a backlog."""
    out = []
    while True:
        with subscription.handle:
            taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
        if taken is None:
            return out
        out.append(taken)
