"""`par4 detect`: JSON of the 8 edges from an image file, drawing, one-line errors (exit 2)."""

from __future__ import annotations

import argparse
import json
import math
import subprocess

import cv2
import numpy as np
import pytest

from par4_bringup.commands import detect as cmd
from par4_runtime.processes import find_executable
from par4_vision.edges import segment_line_error


def run(capsys, *argv: str) -> tuple[int, str, str]:
    parser = argparse.ArgumentParser(prog="par4")
    cmd.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["detect", *argv])
    assert args.func is cmd.run
    rc = args.func(args)
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture()
def png(tmp_path, scene, params):
    f = scene.frame(params.scenarios["general"], noise=True)
    path = tmp_path / "frame.png"
    cv2.imwrite(str(path), f.res.image)
    return path, f


def test_joints_in_edges_out(capsys, png):
    path, f = png
    rc, out, err = run(capsys, str(path), "--joints", *[f"{math.degrees(v):.9f}" for v in f.q])
    assert rc == 0 and err == ""
    d = json.loads(out)
    assert d["valid"] == 8 and len(d["edges"]) == 8
    assert [(e["leg"], e["edge"]) for e in d["edges"]] == [(i, j) for i in range(1, 5) for j in (1, 2)]
    assert d["prediction"]["pose"]["theta_deg"] == pytest.approx(20.0, abs=1e-6)  # the FGM found the pose
    for e in d["edges"]:
        i, j = e["leg"] - 1, e["edge"] - 1
        assert e["valid"] and e["status"] == "ok" and e["num_samples"] > 16
        rms, _ = segment_line_error(np.array(e["normal_pixel"]), f.res.segments[i, j])
        assert rms < 0.3
        assert np.dot(e["normal_camera"], f.res.edges_camera[i, j]) > 0.99995


def test_pose_in_and_drawing_out(capsys, png, tmp_path):
    path, _ = png
    out_png = tmp_path / "drawn.png"
    rc, out, err = run(capsys, str(path), "--pose", "0.1", "-0.1", "-0.85", "20", "--draw", str(out_png))
    assert rc == 0, err
    d = json.loads(out)
    assert d["valid"] == 8 and d["drawing"] == str(out_png)
    drawn = cv2.imread(str(out_png))
    assert drawn.shape == (480, 640, 3) and np.any(drawn[..., 0] != drawn[..., 2])  # coloured lines


def test_pgm_and_colour_images(capsys, png, tmp_path):
    path, f = png
    pgm = tmp_path / "frame.pgm"
    cv2.imwrite(str(pgm), f.res.image)
    colour = tmp_path / "colour.png"
    cv2.imwrite(str(colour), cv2.cvtColor(f.res.image, cv2.COLOR_GRAY2BGR))
    for p in (pgm, colour):
        rc, out, _ = run(capsys, str(p), "--pose", "0.1", "-0.1", "-0.85", "20")
        assert rc == 0 and json.loads(out)["valid"] == 8


def test_wrong_prediction_gives_invalid_edges_not_an_error(capsys, png):
    path, _ = png
    rc, out, _ = run(capsys, str(path), "--pose", "-0.1", "0.1", "-0.8", "-25")  # far from the image's pose
    assert rc == 0
    d = json.loads(out)
    assert d["valid"] < 8
    assert all(e["normal_pixel"] == [0.0, 0.0, 0.0] for e in d["edges"] if not e["valid"])


@pytest.mark.parametrize(
    "argv, message",
    [
        (["missing.png", "--pose", "0", "0", "-0.9", "0"], "no such image file"),
        (["{png}", "--pose", "0", "0", "-3", "0"], "unreachable pose"),
        (["{png}", "--joints", "200", "200", "200", "200"], "forward geometric model failed"),
        (["{txt}", "--pose", "0", "0", "-0.9", "0"], "cannot read image"),
        (["{small}", "--pose", "0", "0", "-0.9", "0"], "the camera is 640 x 480"),
        (["{png}", "--pose", "0", "0", "-0.9", "0", "--set", "camera.fx=-1"], "bad parameters"),
    ],
)
def test_errors_are_one_line_and_exit_2(capsys, png, tmp_path, argv, message):
    path, _ = png
    txt = tmp_path / "not_an_image.png"
    txt.write_text("hello")
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((100, 100), np.uint8))
    argv = [a.format(png=path, txt=txt, small=small) for a in argv]
    rc, out, err = run(capsys, *argv)
    assert rc == 2 and out == ""
    assert err.startswith("par4 detect: error: ") and message in err and err.count("\n") == 1


def test_the_par4_command(png):
    path, _ = png
    r = subprocess.run(
        [find_executable("par4"), "detect", str(path), "--pose", "0.1", "-0.1", "-0.85", "20"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["valid"] == 8
