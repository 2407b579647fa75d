"""`par4 calibrate`: collect (rendered, tracked in-process), solve, check; the calibrated file loads
where the nominal one does; bad data give one clear line and exit 2."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from par4_bringup.commands import calibrate as cmd
from par4_bringup.commands import model as model_cmd
from par4_bringup.commands import render as render_cmd
from par4_bringup.pipeline import Pipeline, model_goal
from par4_description.params import load_params
from par4_description.world import draw_world, write_world


def run(module, name: str, *argv: str) -> int:
    parser = argparse.ArgumentParser(prog="par4")
    module.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args([name, *argv])
    return args.func(args)


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    d = tmp_path_factory.mktemp("cal")
    write_world(d / "world.yaml", draw_world(load_params(), 2))
    w = str(d / "world.yaml")
    assert run(cmd, "calibrate", "collect", "--world", w, "--configs", "14", "--candidates", "80", "--k1",
               "-o", str(d / "obs.npz")) == 0
    assert run(cmd, "calibrate", "collect", "--world", w, "--selection", "random", "--configs", "4", "--seed", "9",
               "-o", str(d / "held.npz")) == 0
    assert run(cmd, "calibrate", "solve", str(d / "obs.npz"), "--k1", "--quiet", "-o", str(d / "cal.yaml"),
               "--figure", str(d / "res.png"), "--report", str(d / "rep.json")) == 0
    return d


@pytest.mark.slow
def test_collect_solve_check(calibrated, capsys):
    d = calibrated
    rep = json.loads((d / "rep.json").read_text())
    assert rep["rms_before_px"] > 2.0 and rep["rms_after_px"] < 0.1
    assert {"H1", "H2", "H3", "H4"} <= set(rep["held"]) and "H1" not in rep["estimated"]
    assert (d / "res.png").stat().st_size > 1000
    capsys.readouterr()
    assert run(cmd, "calibrate", "check", str(d / "held.npz"), "--params", str(d / "cal.yaml"),
               "--world", str(d / "world.yaml"), "--gauged-world", str(d / "gw.yaml"), "--json") == 0
    out = json.loads(capsys.readouterr().out)
    assert out["before"]["line_rms_px"] > 1.0 and out["after"]["line_rms_px"] < 0.1
    # renders, 14 configurations: the tracker's sub-pixel bias limits the parameters (docs/results.md: 30)
    print(out["errors_before"], out["errors_after"])
    assert out["errors_after"]["lengths_points_mm"] < 0.25 * out["errors_before"]["lengths_points_mm"]
    assert out["errors_after"]["joint_offset_deg"] < 0.25 * out["errors_before"]["joint_offset_deg"]
    load_params(d / "gw.yaml")


@pytest.mark.slow
def test_calibrated_file_loads_everywhere(calibrated, capsys):
    path = str(calibrated / "cal.yaml")
    text = (calibrated / "cal.yaml").read_text()
    assert text.startswith("# Par4 model calibrated") and "not observable" in text
    p = load_params(path)
    assert not p.robot.symmetric and p.camera.distortion[0] != 0.0
    assert run(model_cmd, "model", "--params", path) == 0
    assert run(render_cmd, "render", "--params", path, "-o", str(calibrated / "img.png")) == 0
    pipe = Pipeline(p, p.start_pose, model_goal(p, p.scenarios["general"]))
    q_meas, edges, out = pipe.frame()
    assert edges.valid.all() and np.isfinite(out.qdot).all()


@pytest.mark.slow
def test_a_second_pass_tracks_the_first_passs_readings(calibrated):
    """``--configs-from`` with the calibrated model: the same encoder readings (the same robot
    poses), though that model's encoder offsets differ from the nominal one's."""
    from par4_description.calibration import Observations

    d = calibrated
    assert run(cmd, "calibrate", "collect", "--world", str(d / "world.yaml"), "--params", str(d / "cal.yaml"),
               "--configs-from", str(d / "held.npz"), "--part-clearance", "4", "-o", str(d / "held2.npz")) == 0
    first, second = Observations.load(d / "held.npz"), Observations.load(d / "held2.npz")
    assert np.allclose(second.q_read, first.q_read, rtol=0.0, atol=1e-12)
    offsets = load_params(d / "cal.yaml").joint_offsets - load_params().joint_offsets
    assert np.abs(offsets).max() > 1e-5  # the readings differ from the same joint angles in that model
    assert second.meta["selection"] == f"from {d / 'held.npz'}"
    with pytest.raises(SystemExit):
        run(cmd, "calibrate", "collect", "--world", "w.yaml", "--configs-file", "q.txt", "--configs-from",
            str(d / "held.npz"), "-o", str(d / "x.npz"))


def test_bad_data_one_line_exit_2(tmp_path, capsys):
    (tmp_path / "junk.npz").write_bytes(b"\x00" * 64)
    assert run(cmd, "calibrate", "solve", str(tmp_path / "junk.npz"), "-o", str(tmp_path / "c.yaml")) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "corrupt" in err[0]
    assert not (tmp_path / "c.yaml").exists()
    assert run(cmd, "calibrate", "check", str(tmp_path / "none.npz"), "--params", str(tmp_path / "c.yaml")) == 2
    assert "no such file" in capsys.readouterr().err
