"""The ``main()`` of every Par4 node: init, build, spin, stop cleanly (rclpy is imported when called).

ros2/demos style: Ctrl-C (SIGINT), SIGTERM and an external shutdown end the spin quietly, a bad
parameter is one line on stderr and exit code 2 (never a traceback), and the node is destroyed
and the context shut down whatever happened. A node's ``main`` is
``return run_node(TheNode, args, "the_node", ...)``.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable
from typing import Any

from par4_description.params import ParamError

__all__ = [
    "REALTIME_PRIORITY", "declare_realtime_priority", "freeze_startup_objects", "init_ros", "realtime_priority",
    "run_node", "set_process_realtime", "stop_requested", "stopping",
]

# ROS parameter of sim, vision and servo: SCHED_FIFO priority of the node's process (0 = normal
# scheduling). Applied once the node is built, so its start-up work (numba kernels, parameter
# files) runs with normal scheduling; the middleware's threads (Fast DDS delivers the messages
# from its own threads) get it too: a frame crosses them at every hop.
REALTIME_PRIORITY = "realtime_priority"


def set_process_realtime(priority: int) -> str:
    """Put every thread of this process (and the threads they start later) at SCHED_FIFO ``priority``.

    Returns "" on success or the reason it was not done (not permitted without CAP_SYS_NICE or an
    rtprio limit; not Linux). Never raises.
    """
    import contextlib
    import os

    if not (hasattr(os, "sched_setscheduler") and os.path.isdir("/proc/self/task")):
        return "SCHED_FIFO is not available on this system"
    param = os.sched_param(min(max(int(priority), 1), 99))
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, param)  # this thread first: it fails alone if not permitted
        for tid in os.listdir("/proc/self/task"):
            with contextlib.suppress(ProcessLookupError):  # a thread that just ended
                os.sched_setscheduler(int(tid), os.SCHED_FIFO, param)
    except OSError as exc:
        return f"SCHED_FIFO {priority} not permitted ({exc.strerror})"
    return ""


def freeze_startup_objects() -> None:
    """Collect once, then exclude every object alive now from Python's garbage collections.

    A node holds ~120 000 long-lived objects after start-up (numba, rclpy, message classes): a full
    collection over them takes ~30 ms here, a pause in the loop whenever it happens. Frozen, a full
    collection only visits what was allocated since (``gc.freeze``).
    """
    import gc

    gc.collect()
    gc.freeze()


def declare_realtime_priority(node: Any) -> None:
    """Declare :data:`REALTIME_PRIORITY` (read-only, default 0) in the node's constructor."""
    from rcl_interfaces.msg import ParameterDescriptor

    desc = ParameterDescriptor(
        description="SCHED_FIFO priority 1-99 of the node's process once started (0 = normal scheduling)",
        read_only=True)
    try:
        value = node.declare_parameter(REALTIME_PRIORITY, 0, desc).value
    except Exception as exc:  # rclpy's InvalidParameterTypeException: a string or a double given
        raise ParamError(REALTIME_PRIORITY, f"must be an integer in [0, 99] ({exc})") from None
    if not 0 <= value <= 99:
        raise ParamError(REALTIME_PRIORITY, f"must be an integer in [0, 99], got {value}")


def realtime_priority(node: Any) -> int:
    """Apply the node's :data:`REALTIME_PRIORITY` to its process and log the outcome; return the
    priority obtained (0: normal scheduling)."""
    if not node.has_parameter(REALTIME_PRIORITY):
        return 0
    priority = int(node.get_parameter(REALTIME_PRIORITY).value)  # checked by declare_realtime_priority
    if priority == 0:
        return 0
    why = set_process_realtime(priority)
    if why:
        node.get_logger().warning(f"{why}: normal scheduling")
        return 0
    node.get_logger().info(f"process at SCHED_FIFO {priority}")
    return priority


def stopping(grace: float = 0.5) -> bool:
    """True if the context is shut down, or is within ``grace`` seconds (SIGINT handling).

    An exception out of the executor while a SIGINT is being handled (a publish or a take racing
    the shutdown, e.g. rclpy's "Unable to convert call argument" from take_message) is a normal
    stop; the context's ``ok()`` may turn false only a moment after the exception.
    """
    import time

    import rclpy

    deadline = time.monotonic() + grace
    while rclpy.ok() and not _STOP.is_set():
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.01)
    return True


_STOP = threading.Event()  # set by SIGINT / SIGTERM (init_ros): the main thread leaves its spin
_PATIENT = False  # init_ros(patient=True): a second signal does not interrupt either


def stop_requested() -> bool:
    """True once SIGINT or SIGTERM came (after :func:`init_ros`)."""
    return _STOP.is_set()


def _on_signal(signum: int, _frame: Any) -> None:
    if _STOP.is_set() and not _PATIENT:  # the second one: the stop is taking too long, interrupt what runs
        raise KeyboardInterrupt(f"signal {signum}")
    _STOP.set()


def init_ros(args: list[str] | None, patient: bool = False) -> None:
    """``rclpy.init`` without rclpy's signal handlers: SIGINT and SIGTERM set :func:`stop_requested`
    (a second one raises KeyboardInterrupt), and the main thread leaves its spin within 0.1 s.

    rclpy's SIGINT handler shuts the context down from a thread of its own while the node may be in
    a take or a publish: rclpy errors such as "Unable to convert call argument", or a SIGSEGV of the
    node at exit. Here the main thread stops spinning, destroys the node, then shuts the context
    down. The first signal does not raise either: a KeyboardInterrupt raised inside a numba kernel
    comes out as a SystemError, which a node's guard around its core takes for a failure of the core.

    ``patient`` (the recorder): SIGHUP stops too, and every further signal only sets the flag again,
    so a bag being finished is never interrupted half-written.
    """
    import signal

    import rclpy
    from rclpy.signals import SignalHandlerOptions

    global _PATIENT
    _PATIENT = patient
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM, *((signal.SIGHUP,) if patient else ())):
        signal.signal(sig, _on_signal)


def _spin(node: Any) -> None:
    from .ros_spin import spin_direct

    spin_direct(node, until=stop_requested)


PROFILE_ENV = "PAR4_PROFILE_DIR"  # a folder: each node writes <name>.prof (cProfile) of its spin there


def _profiled(spin: Callable[[Any], int | None], node: Any, name: str) -> int | None:
    """``spin(node)``, under cProfile when ``$PAR4_PROFILE_DIR`` is set (where a node's CPU goes as
    it runs: ``python -m pstats DIR/<name>.prof``)."""
    import os

    folder = os.environ.get(PROFILE_ENV, "")
    if not folder:
        return spin(node)
    import cProfile
    from pathlib import Path

    prof = cProfile.Profile()
    try:
        return prof.runcall(spin, node)
    finally:
        Path(folder).mkdir(parents=True, exist_ok=True)
        prof.dump_stats(str(Path(folder) / f"{name}.prof"))


def run_node(
    make_node: Callable[[], Any],
    args: list[str] | None,
    name: str,
    refused: tuple[type[BaseException], ...] = (ParamError,),
    *,
    start: Callable[[Any], None] | None = None,
    spin: Callable[[Any], int | None] | None = None,
    on_exit: Callable[[Any], int | None] | None = None,
    patient: bool = False,
) -> int:
    """The whole ``main()`` of a node: run ``make_node()`` until a signal or a shutdown; -> the exit code.

    ``refused``: exceptions that mean the node cannot run as configured (a bad parameter, a bag
    that cannot be written): one line on stderr and exit code 2, never a traceback.
    ``start(node)``: called once the node is built and prioritised (threads it starts inherit
    the priority). ``spin(node)``: runs the node until :func:`stop_requested` (default: the direct
    spinner); it may return an exit code. ``on_exit(node)``: called before the node is destroyed
    (counters, finishing files); an exit code it returns is used when nothing failed before.
    ``patient``: see :func:`init_ros`.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException

    init_ros(args, patient=patient)
    node = None
    code = 0
    try:
        node = make_node()
        freeze_startup_objects()
        realtime_priority(node)
        if start is not None:
            start(node)
        code = _profiled(spin or _spin, node, name) or 0
    except refused as exc:
        what = "invalid parameter" if isinstance(exc, ParamError) else "error"
        print(f"{name}: {what}: {exc}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # a publish or take raced the shutdown of the context (SIGINT): a normal stop
        if not stopping():
            raise
    finally:
        if node is not None:
            late = on_exit(node) if on_exit is not None else None
            code = code or (late or 0)
            node.destroy_node()
        rclpy.try_shutdown()
    return code
