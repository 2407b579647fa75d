"""`par4 model`: JSON content and one-line errors (exit 2), through the command module's run()."""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import pytest

from par4_bringup.commands import model as cmd
from par4_description import geometry, lines
from par4_description.params import default_params_path, load_params


def run(capsys, *argv: str) -> tuple[int, str, str]:
    parser = argparse.ArgumentParser(prog="par4")
    cmd.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["model", *argv])
    assert args.func is cmd.run
    rc = args.func(args)
    out, err = capsys.readouterr()
    return rc, out, err


def test_pose_report(capsys):
    rc, out, err = run(capsys, "--pose", "0.1", "-0.1", "-0.85", "20")
    assert rc == 0 and err == ""
    d = json.loads(out)
    p = load_params()
    X = np.array([0.1, -0.1, -0.85, math.radians(20)])
    q = geometry.igm(p.robot, X)
    me = lines.model_edges(p, q, X)
    assert d["params_file"] == str(default_params_path().resolve())
    assert np.allclose(d["joints"]["rad"], q) and np.allclose(d["joints"]["deg"], np.degrees(q))
    assert d["pose"]["theta_deg"] == pytest.approx(20.0) and d["pose"]["in_workspace"] is True
    assert len(d["edges"]) == 8
    assert [(e["leg"], e["edge"]) for e in d["edges"]] == [(i, j) for i in range(1, 5) for j in (1, 2)]
    for e in d["edges"]:
        i, j = e["leg"] - 1, e["edge"] - 1
        assert np.allclose(e["normal_camera"], me.n_c[i, j]) and np.allclose(e["normal_pixel"], me.n_p[i, j])
        assert np.array(e["L_camera"]).shape == (3, 4) and np.array(e["L_pixel"]).shape == (3, 4)
    assert np.array(d["D_inv"]).shape == (4, 4)
    assert [leg["leg"] for leg in d["leg_end_pixels"]] == [1, 2, 3, 4]
    assert np.allclose(d["leg_end_pixels"][0]["A_i1"], me.end_pixels[0, 0])
    assert all(leg["visible"] for leg in d["leg_end_pixels"])


def test_joints_use_the_fgm(capsys):
    p = load_params()
    X = p.scenarios["general"]
    q_deg = np.degrees(geometry.igm(p.robot, X))
    rc, out, _ = run(capsys, "--joints", *(repr(float(v)) for v in q_deg))
    assert rc == 0
    pose = json.loads(out)["pose"]
    assert np.allclose([pose["x"], pose["y"], pose["z"], pose["theta_rad"]], X, atol=1e-9)


def test_overrides_and_params_file(capsys, tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text(default_params_path().read_text().replace("fx: 1000.0", "fx: 800.0"))
    rc, out, _ = run(capsys, "--params", str(path), "--set", "camera.fy=800")
    assert rc == 0
    d = json.loads(out)
    assert d["params_file"] == str(path.resolve())
    p = load_params(path, {"camera.fy": 800})
    me = lines.model_edges(p, None, p.start_pose)
    assert np.allclose(d["edges"][0]["normal_pixel"], me.n_p[0, 0])


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--pose", "0", "0", "-2", "0"], "unreachable pose: leg 1"),
        (["--joints", "170", "0", "0", "0"], "FGM did not converge"),
        (["--set", "camera.fx=-1"], "camera.fx"),
        (["--set", "camera.fxx=1"], "camera.fxx"),
        (["--set", "nonsense"], "KEY=VALUE"),
        (["--params", "/nonexistent/par4.yaml"], "/nonexistent/par4.yaml"),
    ],
)
def test_errors_are_one_line_exit_2(capsys, argv, words):
    rc, out, err = run(capsys, *argv)
    assert rc == 2 and out == ""
    assert err.startswith("par4 model: error:") and words in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_a_camera_that_cannot_see_the_robot_is_refused(capsys):
    # between the motors and the nacelle (the leg ends B_i1 behind it), above the robot looking up,
    # an absurd image size: one line naming the key, exit 2, before anything is computed
    for setting, words in (("camera.position=[0, 0, -0.5]", "behind the camera"),
                           ("camera.position=[0, 0, 2.5]", "behind the camera"),
                           ("camera.width=1000000000", "camera.width: 1000000000 px is beyond 16384 px")):
        rc, out, err = run(capsys, "--set", setting)
        assert rc == 2 and out == "" and words in err and err.count("\n") == 1, (setting, err)
