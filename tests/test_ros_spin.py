"""DirectSpinner (par4_runtime.ros_spin) serves everything rclpy.spin serves, and the real-time
priority of the loop nodes (par4_runtime.ros_main)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import threading
import time

import pytest
import rclpy
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from par4_runtime.ros_spin import DirectSpinner, take_on_demand, take_queued

pytestmark = pytest.mark.ros


@pytest.fixture()
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize("public", [False, True], ids=["direct", "public-executor"])
def test_subscriptions_timers_guards_and_services_are_served(context, monkeypatch, public):
    """Also with the public executor only (the fallback where rclpy's private wait set is missing)."""
    if public:
        monkeypatch.setenv("PAR4_PUBLIC_EXECUTOR", "1")
    served = Node("spun", context=context)
    served.declare_parameter("gain", 1.0)
    plain, with_info, ticks, guard = [], [], [], []
    served.create_subscription(String, "spin_test", lambda m: plain.append(m.data), 10)
    served.create_subscription(String, "spin_test", lambda m, info: with_info.append((m.data, info)), 10)
    served.create_timer(0.02, lambda: ticks.append(1))
    gc = served.create_guard_condition(lambda: guard.append(1))
    spinner = DirectSpinner(served)
    assert spinner.direct is not public
    stop = threading.Event()

    def spin() -> None:
        while not stop.is_set():
            spinner.spin_once(0.05)

    thread = threading.Thread(target=spin)
    thread.start()
    other = Node("driver", context=context)
    pub = other.create_publisher(String, "spin_test", 10)
    client = other.create_client(SetParameters, "/spun/set_parameters")
    driver = SingleThreadedExecutor(context=context)
    driver.add_node(other)
    try:
        deadline = time.monotonic() + 10.0
        while pub.get_subscription_count() < 2 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert client.wait_for_service(timeout_sec=10.0)
        for k in range(5):
            pub.publish(String(data=f"m{k}"))
        gc.trigger()
        req = SetParameters.Request(parameters=[Parameter(
            name="gain", value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=2.5))])
        future = client.call_async(req)
        deadline = time.monotonic() + 10.0
        while not (future.done() and len(plain) == 5 and len(with_info) == 5 and guard and len(ticks) >= 5):
            assert time.monotonic() < deadline, (plain, with_info, guard, ticks, future.done())
            driver.spin_once(timeout_sec=0.02)
    finally:
        stop.set()
        thread.join()
    assert future.result().results[0].successful
    assert served.get_parameter("gain").value == 2.5
    assert plain == [f"m{k}" for k in range(5)]
    assert [d for d, _ in with_info] == plain
    assert all(info["source_timestamp"] > 0 for _, info in with_info)  # the message info is handed over
    # both subscriptions are on the direct path (a message can also go through the executor when it
    # serves a timer in the same wake-up: one entity per executor call)
    # the timer on the direct path too; the guard and the service through rclpy's executor
    assert spinner.direct_calls >= 5 + len(ticks) if not public else spinner.direct_calls == 0
    assert spinner.executor_calls >= 2
    spinner.destroy()
    driver.shutdown()
    served.destroy_node()
    other.destroy_node()


@pytest.mark.parametrize("public", [False, True], ids=["direct", "public-executor"])
def test_qos_events_are_served(context, monkeypatch, public):
    """The waitables (QoS event handlers) are left out of the direct wait set but still served, by
    the executor within WAITABLE_PERIOD: a best-effort publisher meets a reliable subscription."""
    if public:
        monkeypatch.setenv("PAR4_PUBLIC_EXECUTOR", "1")
    served = Node("spun_events", context=context)
    incompatible = []
    served.create_subscription(
        String, "spin_events", lambda m: None, QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE),
        event_callbacks=SubscriptionEventCallbacks(incompatible_qos=incompatible.append))
    spinner = DirectSpinner(served)
    other = Node("events_driver", context=context)
    other.create_publisher(String, "spin_events", QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
    try:
        deadline = time.monotonic() + 10.0
        while not incompatible:
            assert time.monotonic() < deadline, "the incompatible-QoS event was never served"
            spinner.spin_once(0.05)
    finally:
        spinner.destroy()
        served.destroy_node()
        other.destroy_node()
    assert incompatible[0].total_count >= 1


@pytest.mark.parametrize("public", [False, True], ids=["direct", "public-executor"])
def test_on_demand_subscription_waits_in_its_queue_until_taken(context, monkeypatch, public):
    """A subscription marked take_on_demand is not called by the direct path (no wake-up for it), nor
    by the executor: its messages wait, in order, for take_queued; unmarked, the spinner calls it again."""
    if public:
        monkeypatch.setenv("PAR4_PUBLIC_EXECUTOR", "1")
    served = Node("spun_on_demand", context=context)
    called, ticks = [], []
    qos = QoSProfile(depth=20, reliability=ReliabilityPolicy.RELIABLE)
    sub = served.create_subscription(String, "spin_on_demand", lambda m: called.append(m.data), qos)
    served.create_timer(0.01, lambda: ticks.append(1))
    take_on_demand(sub)
    spinner = DirectSpinner(served)
    assert spinner.direct is not public
    other = Node("on_demand_driver", context=context)
    pub = other.create_publisher(String, "spin_on_demand", qos)
    try:
        deadline = time.monotonic() + 10.0
        while pub.get_subscription_count() < 1:
            assert time.monotonic() < deadline, "no match"
            spinner.spin_once(0.01)
        for i in range(5):
            pub.publish(String(data=str(i)))
        t_end = time.monotonic() + 0.5
        while time.monotonic() < t_end:
            spinner.spin_once(0.01)
        assert ticks, "the timer was not served"
        assert called == []
        deadline = time.monotonic() + 10.0
        taken: list[str] = []
        while len(taken) < 5:
            assert time.monotonic() < deadline, f"only {taken} taken"
            taken += [m.data for m, _ in take_queued(sub)]
            spinner.spin_once(0.01)
        assert taken == ["0", "1", "2", "3", "4"]
        take_on_demand(sub, False)
        pub.publish(String(data="5"))
        deadline = time.monotonic() + 10.0
        while not called:
            assert time.monotonic() < deadline, "the subscription was not served once unmarked"
            spinner.spin_once(0.05)
        assert called == ["5"]
    finally:
        spinner.destroy()
        served.destroy_node()
        other.destroy_node()


_PRIORITY_SCRIPT = textwrap.dedent("""
    import os, sys, threading, rclpy
    from rclpy.node import Node
    from par4_runtime.ros_main import declare_realtime_priority, realtime_priority
    from par4_description.params import ParamError
    rclpy.init(args=["--ros-args", "-p", "realtime_priority:=" + sys.argv[1]])
    node = Node("prio_test")
    try:
        declare_realtime_priority(node)
    except ParamError as exc:
        print("PARAM_ERROR", exc)
        raise SystemExit(0)
    got = realtime_priority(node)
    later = threading.Thread(target=lambda: None)
    later.start(); later.join()
    child = []
    t = threading.Thread(target=lambda: child.append(os.sched_getscheduler(0))); t.start(); t.join()
    policies = {int(tid): os.sched_getscheduler(int(tid)) for tid in os.listdir("/proc/self/task")}
    print("GOT", got, "THREADS", len(policies), "FIFO", sum(p == os.SCHED_FIFO for p in policies.values()),
          "CHILD_FIFO", child[0] == os.SCHED_FIFO)
""")


def _run_priority(value: str) -> str:
    out = subprocess.run([sys.executable, "-c", _PRIORITY_SCRIPT, value], capture_output=True, text=True,
                         timeout=60, env=os.environ.copy())
    assert out.returncode == 0, out.stderr
    return out.stdout + out.stderr


@pytest.mark.parametrize("value", ["-1", "100", "'high'", "2.5"])
def test_realtime_priority_refuses_bad_values(value):
    assert "PARAM_ERROR realtime_priority: must be an integer in [0, 99]" in _run_priority(value)


def test_realtime_priority_zero_keeps_normal_scheduling():
    out = _run_priority("0")
    assert "GOT 0 " in out and " FIFO 0 " in out


def test_realtime_priority_puts_every_thread_at_sched_fifo():
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except PermissionError:  # the node then logs why and keeps normal scheduling
        out = _run_priority("5")
        assert "GOT 0" in out and "not permitted" in out
        return
    out = _run_priority("5")
    words = out.split()
    threads, fifo = int(words[words.index("THREADS") + 1]), int(words[words.index("FIFO") + 1])
    assert "GOT 5" in out and threads > 1 and fifo == threads, out  # the middleware's threads too
    assert "CHILD_FIFO True" in out  # and a thread started afterwards
    assert "process at SCHED_FIFO 5" in out


_RUN_SCRIPT = textwrap.dedent("""
    import sys, time
    from rclpy.node import Node
    from par4_description.params import ParamError
    from par4_runtime.ros_main import run_node

    mode = sys.argv[1]

    def make():
        if mode == "bad":
            raise ParamError("gain", "must be finite and > 0 (got -1.0)")
        return Node("run_node_test")

    def start(node):
        print("STARTED", flush=True)

    def on_exit(node):
        print("EXITING", flush=True)
        time.sleep(1.0)  # a second signal arrives meanwhile
        print("FINISHED", flush=True)
        return 1 if mode == "late" else None

    sys.exit(run_node(make, [], "run_node_test", start=start, on_exit=on_exit, patient=mode == "patient"))
""")


def _run_until_started(mode: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", _RUN_SCRIPT, mode], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    if mode != "bad":
        assert proc.stdout.readline().strip() == "STARTED"
        time.sleep(0.3)  # spinning
    return proc


@pytest.mark.parametrize(("mode", "second_signal_interrupts"), [("plain", True), ("patient", False)])
def test_run_node_stops_on_the_first_signal_and_a_second_interrupts_unless_patient(mode, second_signal_interrupts):
    import signal

    proc = _run_until_started(mode)
    proc.send_signal(signal.SIGINT)
    assert proc.stdout.readline().strip() == "EXITING"  # the spin ended, on_exit runs before the node goes
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=30)
    if second_signal_interrupts:
        assert "FINISHED" not in out and proc.returncode != 0, (out, err)
    else:
        assert "FINISHED" in out and proc.returncode == 0, (out, err)


def test_run_node_exit_codes():
    import signal

    bad = _run_until_started("bad")
    out, err = bad.communicate(timeout=30)
    assert bad.returncode == 2 and err.strip() == "run_node_test: invalid parameter: gain: must be finite and > 0 " \
        "(got -1.0)" and "Traceback" not in err
    late = _run_until_started("late")
    late.send_signal(signal.SIGINT)
    out, err = late.communicate(timeout=30)
    assert late.returncode == 1 and "FINISHED" in out, (out, err)  # on_exit's code when nothing failed before
