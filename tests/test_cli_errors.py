"""Every bad input to the `par4` command is one line on stderr, exit code 2, and nothing written."""

from __future__ import annotations

import subprocess
import sys

import pytest
import yaml

from par4_bringup.demo_args import make_run_dir
from par4_description.params import default_params_path


def par4(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "par4_bringup.cli", *args], capture_output=True, text=True,
                          timeout=120, cwd=cwd)


def _one_line_2(p: subprocess.CompletedProcess, words: str) -> None:
    err = p.stderr.strip()
    assert p.returncode == 2, (p.returncode, p.stderr[-2000:])
    assert len(err.splitlines()) == 1 and "Traceback" not in err and words in err, err


@pytest.mark.parametrize(("key", "value", "words"), [
    ("position", [0.0, 0.0, 2.5], "behind the camera"),  # above the robot, looking up
    ("width", 1_000_000_000, "camera.width"),
])
def test_render_refuses_a_camera_that_cannot_see_and_writes_nothing(tmp_path, key, value, words):
    raw = yaml.safe_load(default_params_path().read_text())
    raw["camera"][key] = value
    params = tmp_path / "bad.yaml"
    params.write_text(yaml.safe_dump(raw))
    out = tmp_path / "out"
    out.mkdir()
    p = par4("render", "--pose", "0", "0", "-0.9", "0", "-o", str(out / "img.png"), "--params", str(params))
    _one_line_2(p, words)
    assert list(out.iterdir()) == []


def test_detect_draw_to_a_non_image_file(tmp_path):
    img = tmp_path / "img.png"
    assert par4("render", "--pose", "0", "0", "-0.9", "0", "-o", str(img)).returncode == 0
    p = par4("detect", str(img), "--pose", "0", "0", "-0.9", "0", "--draw", str(tmp_path / "out.txt"))
    _one_line_2(p, "--draw")
    assert not (tmp_path / "out.txt").exists()


@pytest.mark.parametrize(("args", "words"), [
    (["--goal", "0", "0", "-0.9", "80"], "outside the workspace"),
    (["--camera-rate", "0"], "--camera-rate"),
    (["--noise", "-1"], "--noise"),
    (["--timeout", "0"], "--timeout"),
    (["--scenario", "nowhere"], "unknown scenario"),
    (["--start", "0", "0", "-0.5", "0"], "--start"),
])
def test_demo_with_bad_arguments_starts_nothing_and_leaves_no_run_folder(tmp_path, args, words):
    runs = tmp_path / "runs"
    p = par4("demo", "--output", str(runs), "--quiet", *args, cwd=tmp_path)
    _one_line_2(p, words)
    assert not runs.exists() or list(runs.iterdir()) == []


def test_two_run_folders_in_the_same_second_do_not_collide(tmp_path):
    dirs = [make_run_dir(tmp_path, "general", "lockstep") for _ in range(3)]
    assert len({d.name for d in dirs}) == 3 and all(d.is_dir() for d in dirs)
