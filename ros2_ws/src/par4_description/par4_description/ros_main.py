"""The ``main()`` of a Par4 node: init, build, spin, stop cleanly (rclpy is imported when called).

ros2/demos style: Ctrl-C (SIGINT) and an external shutdown end the spin quietly, a bad parameter
is one line on stderr and exit code 2 (never a traceback), and the node is destroyed and the
context shut down whatever happened.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

__all__ = ["run_node", "stopping"]


def stopping(grace: float = 0.5) -> bool:
    """True if the context is shut down, or is within ``grace`` seconds (SIGINT handling).

    An exception out of the executor while a SIGINT is being handled (a publish or a take racing
    the shutdown, e.g. rclpy's "Unable to convert call argument" from take_message) is a normal
    stop; the context's ``ok()`` may turn false only a moment after the exception.
    """
    import time

    import rclpy

    deadline = time.monotonic() + grace
    while rclpy.ok():
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.01)
    return True


def run_node(
    make_node: Callable[[], Any],
    args: list[str] | None,
    name: str,
    refused: tuple[type[BaseException], ...] = (),
    on_exit: Callable[[Any], None] | None = None,
) -> None:
    """Run ``make_node()`` under ``rclpy.spin`` until shutdown.

    ``refused``: exceptions of the node's construction that mean a bad parameter (exit 2).
    ``on_exit(node)``: called before the node is destroyed (e.g. to print counters).
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException

    rclpy.init(args=args)
    node = None
    try:
        node = make_node()
        rclpy.spin(node)
    except refused as exc:
        print(f"{name}: invalid parameter: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # a publish or take raced the shutdown of the context (SIGINT): a normal stop
        if not stopping():
            raise
    finally:
        if node is not None:
            if on_exit is not None:
                on_exit(node)
            node.destroy_node()
        rclpy.try_shutdown()
