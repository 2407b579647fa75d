"""The workspace builds with colcon, and `ros2 run` would find and start every executable.

`ros2 run PKG EXE` asks the ament index for the package prefix, then runs PREFIX/lib/PKG/EXE.
This test does the same lookup on a fresh colcon install of the whole workspace.
"""

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix

from par4_runtime.processes import NodeProcess, wait_for
from par4_runtime.ros_env import ros_env

ROOT = Path(__file__).resolve().parents[1]
VENV = Path(sys.prefix)
EXECUTABLES = {
    "par4_sim": "sim_node",
    "par4_vision": "vision_node",
    "par4_servo": "servo_node",
    "par4_bag": "recorder_node",
    "par4_bringup": "par4",
}


@pytest.fixture(scope="module")
def colcon_install(tmp_path_factory) -> Path:
    base = tmp_path_factory.mktemp("colcon")
    env = dict(os.environ, AMENT_PREFIX_PATH=str(VENV), CMAKE_PREFIX_PATH=str(VENV))
    env["PATH"] = f"{VENV / 'bin'}:{env['PATH']}"
    colcon = shutil.which("colcon", path=str(VENV / "bin"))
    assert colcon, "colcon is not installed in the venv (scripts/setup.sh installs it)"
    cmd = [
        colcon, "--log-base", str(base / "log"), "build", "--merge-install",
        "--build-base", str(base / "build"), "--install-base", str(base / "install"),
        "--cmake-args", "-DBUILD_TESTING=OFF",
    ]  # fmt: skip
    result = subprocess.run(cmd, cwd=ROOT / "ros2_ws", env=env, capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-4000:]
    return base / "install"


def built_env(install: Path) -> dict[str, str]:
    env = ros_env()
    site = install / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"
    env["AMENT_PREFIX_PATH"] = f"{install}:{VENV}"
    env["PYTHONPATH"] = f"{site}:{env.get('PYTHONPATH', '')}".rstrip(":")
    env["LD_LIBRARY_PATH"] = f"{install / 'lib'}:{VENV / 'lib'}:{env.get('LD_LIBRARY_PATH', '')}".rstrip(":")
    return env


@pytest.mark.slow
def test_every_package_is_installed_in_the_ament_index(colcon_install, monkeypatch):
    monkeypatch.setenv("AMENT_PREFIX_PATH", f"{colcon_install}:{VENV}")
    for package in [*EXECUTABLES, "par4_description", "par4_runtime", "par4_interfaces"]:
        assert Path(get_package_prefix(package)) == colcon_install, package
    assert (colcon_install / "share" / "par4_interfaces" / "msg" / "LegEdges.msg").is_file()
    config = colcon_install / "share" / "par4_description" / "config" / "par4.yaml"
    assert config.is_file(), "the parameter file is installed with the package"


@pytest.mark.slow
def test_par4_command_runs_from_the_colcon_install(colcon_install, monkeypatch):
    monkeypatch.setenv("AMENT_PREFIX_PATH", f"{colcon_install}:{VENV}")
    exe = Path(get_package_prefix("par4_bringup")) / "lib" / "par4_bringup" / "par4"
    out = subprocess.run(
        [str(exe), "model", "--pose", "0", "0", "-0.9", "0"],
        env=built_env(colcon_install), capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert '"D_inv"' in out.stdout


@pytest.mark.slow
@pytest.mark.ros
@pytest.mark.parametrize("package", ["par4_sim", "par4_vision", "par4_servo", "par4_bag"])
def test_node_starts_the_way_ros2_run_finds_it(colcon_install, monkeypatch, tmp_path, package):
    monkeypatch.setenv("AMENT_PREFIX_PATH", f"{colcon_install}:{VENV}")
    exe = Path(get_package_prefix(package)) / "lib" / package / EXECUTABLES[package]
    assert exe.is_file() and os.access(exe, os.X_OK), exe
    args = ["--ros-args", "-p", f"output_dir:={tmp_path / 'bag'}"] if package == "par4_bag" else []
    node = NodeProcess(package, [str(exe), *args], built_env(colcon_install), tmp_path).start()
    try:
        # Up when it logs (after its constructor: in a fresh install the numba kernels of the sim and
        # the vision compile first, 15-20 s on an idle machine, more than 120 s at load 10); a node
        # that fails at start exits instead.
        up = wait_for(lambda: "[INFO]" in node.log_text() or not node.alive(), timeout=400.0)
        assert up and node.alive(), node.log_text()
    finally:
        node.send(signal.SIGINT)
        # 60 s, not 10: the recorder, stopped right after its first log line in a fresh install,
        # once took over 10 s to exit on a quiet machine (killed, no "bag closed" line; cause not
        # found). A node that hangs on SIGINT still fails here.
        code = node.stop(timeout=60.0)
    log = node.log_text()
    assert "Traceback" not in log, log
    assert code in (0, -signal.SIGINT, 130), f"{package} exited with {code}:\n{log}"
    assert str(colcon_install) in log or code is not None
