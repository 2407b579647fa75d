"""Start and stop Par4 nodes as separate processes (the launcher of `par4 demo` and the tests).

There is no `ros2 launch` on a PyPI install, so the project brings this small one: each node is
its console script, started with the environment of :func:`par4_runtime.ros_env.ros_env`, its
output in a log file, stopped with SIGINT, then SIGTERM, then SIGKILL.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import IO


def find_executable(name: str) -> str:
    """Path of a console script: next to this interpreter first, then on PATH."""
    here = Path(sys.executable).parent
    found = shutil.which(name, path=str(here)) or shutil.which(name)
    if found is None:
        raise FileNotFoundError(f"executable '{name}' not found next to {sys.executable} or on PATH")
    return found


def ros_args(
    parameters: Mapping[str, object] | None = None,
    params_file: str | Path | None = None,
    remap: Mapping[str, str] | None = None,
) -> list[str]:
    """Build ``--ros-args`` for a node: parameters file, then ``-p name:=value``, then ``-r``."""
    args: list[str] = []
    if params_file is not None:
        args += ["--params-file", str(params_file)]
    for key, value in (parameters or {}).items():
        args += ["-p", f"{key}:={_yaml_value(value)}"]
    for src, dst in (remap or {}).items():
        args += ["-r", f"{src}:={dst}"]
    return ["--ros-args", *args] if args else []


def _yaml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_yaml_value(v) for v in value) + "]"
    if isinstance(value, str):
        return "'" + value.replace("'", "''") + "'"  # YAML single-quoted: stays a string
    return repr(value)


class NodeProcess:
    """One node in its own process, with its output in ``log_path``.

    ``niceness`` > 0 lowers the process's CPU priority (``nice``), for a node that must not take
    CPU from the control loop on a small machine (the recorder in `par4 demo`).
    """

    def __init__(
        self,
        name: str,
        argv: list[str],
        env: Mapping[str, str] | None = None,
        log_dir: str | Path | None = None,
        niceness: int = 0,
    ) -> None:
        self.name = name
        self.argv = argv
        self.niceness = int(niceness)
        self.env = dict(os.environ if env is None else env)
        self.log_path = Path(log_dir) / f"{name}.log" if log_dir is not None else None
        self._log: IO[bytes] | None = None
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> NodeProcess:
        if self.log_path is not None:
            self.log_path.parent.mkdir(parents=True, exist_ok=True)
            self._log = open(self.log_path, "ab")  # noqa: SIM115 - closed in stop()
        out = self._log if self._log is not None else subprocess.DEVNULL
        nice = self.niceness
        self.proc = subprocess.Popen(
            self.argv, env=self.env, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            preexec_fn=(lambda: os.nice(nice)) if nice > 0 else None,
        )
        return self

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def returncode(self) -> int | None:
        return None if self.proc is None else self.proc.poll()

    def send(self, sig: int) -> None:
        if self.alive():
            assert self.proc is not None
            self.proc.send_signal(sig)

    def stop(self, timeout: float = 5.0) -> int | None:
        """SIGINT, then SIGTERM, then SIGKILL; return the exit code."""
        if self.proc is None:
            return None
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if self.proc.poll() is not None:
                break
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                continue
        if self._log is not None:
            self._log.close()
            self._log = None
        return self.proc.poll()

    def log_text(self) -> str:
        if self.log_path is None or not self.log_path.exists():
            return ""
        return self.log_path.read_text(errors="replace")


class ProcessGroup:
    """Processes started together and stopped in reverse order (a context manager)."""

    def __init__(self) -> None:
        self.nodes: list[NodeProcess] = []

    def add(self, node: NodeProcess) -> NodeProcess:
        self.nodes.append(node.start())
        return node

    def dead(self) -> list[NodeProcess]:
        return [n for n in self.nodes if not n.alive()]

    def stop(self, timeout: float = 5.0, order: Iterable[NodeProcess] | None = None) -> dict[str, int | None]:
        """Stop the nodes of ``order`` in that order (default: the reverse of their start), then every
        other node of the group: none is left running -> {name: exit code}."""
        first = list(order) if order is not None else list(reversed(self.nodes))
        rest = [n for n in reversed(self.nodes) if all(n is not m for m in first)]
        codes = {}
        for node in first + rest:
            codes[node.name] = node.stop(timeout)
        return codes

    def __enter__(self) -> ProcessGroup:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def wait_for(predicate, timeout: float, period: float = 0.05) -> bool:
    """Poll ``predicate()`` until it is true or ``timeout`` seconds pass."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period)
    return bool(predicate())


def prepare_restart(departed: Callable[[], bool], timeout: float = 30.0) -> bool:
    """Before a SIGKILLed node is started again: wait until the running participants have dropped it
    (``departed()``, e.g. its topic's publisher count at 0; the project's Fast DDS profile drops a
    participant not heard for 3 s), then remove the dead processes' shared-memory files
    (`fastdds shm clean`). Until the others drop it they go on writing to its port and testing it
    for a zombie, which takes the port's lock: a node restarted on that port meanwhile can fail to
    open it (``open_and_lock_file failed``) and is never heard. -> whether it was dropped in time."""
    dropped = wait_for(departed, timeout)
    subprocess.run([find_executable("fastdds"), "shm", "clean"], capture_output=True, timeout=60)
    return dropped
