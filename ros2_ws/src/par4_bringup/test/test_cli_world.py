"""`par4 world`: the file it writes reads back as the drawn world; model and render accept it."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from par4_bringup.commands import model as model_cmd
from par4_bringup.commands import render as render_cmd
from par4_bringup.commands import world as cmd
from par4_description.params import load_params, params_to_dict
from par4_description.world import WorldMagnitudes, draw_world


def run(module, name: str, *argv: str) -> int:
    parser = argparse.ArgumentParser(prog="par4")
    module.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args([name, *argv])
    return args.func(args)


def test_world_file_round_trips(tmp_path, capsys):
    out = tmp_path / "w.yaml"
    assert run(cmd, "world", "--seed", "5", "-o", str(out)) == 0
    text = out.read_text()
    assert text.startswith("# Par4 world") and "seed 5" in text and "k1 +-0.05" in text
    world = load_params(out)
    drawn = draw_world(load_params(), 5, WorldMagnitudes())
    assert params_to_dict(world) == params_to_dict(drawn)  # the file holds the draw exactly
    assert world.robot == drawn.robot and world.camera == drawn.camera
    r, m = world.robot, load_params().robot
    assert not r.symmetric and 0.0 < np.abs(r.arm_lengths - m.arm_lengths).max() <= 0.005
    assert np.abs(r.P - m.P).max() <= 0.005 and np.abs(r.b - m.b).max() <= 0.005
    assert 0.0 < np.abs(np.degrees(world.joint_offsets)).max() <= 0.5
    assert 0.0 < abs(world.camera.distortion[0]) <= 0.05 and world.camera.distortion[1:] == (0.0,) * 4
    assert np.abs(np.degrees(world.camera.rpy)).max() <= 1.0
    assert np.abs(world.camera.btc - load_params().camera.btc).max() <= 0.010
    # the same seed draws the same world; another seed another one
    again = tmp_path / "again.yaml"
    assert run(cmd, "world", "--seed", "5", "-o", str(again)) == 0 and again.read_text() == text
    assert run(cmd, "world", "--seed", "6", "-o", str(again)) == 0 and again.read_text() != text


def test_magnitudes_are_applied(tmp_path):
    out = tmp_path / "w.yaml"
    assert run(cmd, "world", "--seed", "1", "--length-mm", "0", "--point-mm", "0", "--axis-angle-deg", "0",
               "--joint-offset-deg", "0", "--camera-angle-deg", "0", "--camera-position-mm", "0", "--k1", "0",
               "-o", str(out)) == 0
    w, m = load_params(out), load_params()
    assert np.array_equal(w.robot.P, m.robot.P) and np.array_equal(w.robot.forearm_lengths, m.robot.forearm_lengths)
    assert w.camera == m.camera and np.array_equal(w.joint_offsets, np.zeros(4))


@pytest.mark.parametrize("argv", [["--k1", "-0.1"], ["--length-mm", "nan"], ["--model", "/nonexistent.yaml"],
                                  ["--length-mm", "400"]])
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, argv):
    assert run(cmd, "world", "--seed", "1", "-o", str(tmp_path / "w.yaml"), *argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("par4 world: error:") and err.count("\n") == 1
    assert not (tmp_path / "w.yaml").exists()


def test_model_and_render_accept_a_world_file(tmp_path, capsys):
    out = tmp_path / "w.yaml"
    assert run(cmd, "world", "--seed", "2", "-o", str(out)) == 0
    capsys.readouterr()
    assert run(model_cmd, "model", "--params", str(out), "--pose", "0.1", "-0.1", "-0.85", "20") == 0
    d = json.loads(capsys.readouterr().out)
    world = load_params(out)
    from par4_description.geometry import igm

    assert np.allclose(d["joints"]["rad"], igm(world.robot, world.scenarios["general"]))
    png = tmp_path / "w.png"
    assert run(render_cmd, "render", "--params", str(out), "--scenario", "general", "-o", str(png)) == 0
    assert png.stat().st_size > 0 and json.loads((tmp_path / "w.json").read_text())["params_file"] == str(out)


def test_a_zero_magnitude_leaves_the_rest_of_the_draw_unchanged():
    m = load_params()
    a = draw_world(m, 9, WorldMagnitudes())
    b = draw_world(m, 9, WorldMagnitudes(k1=0.0))
    assert a.robot == b.robot and np.array_equal(a.joint_offsets, b.joint_offsets)
    assert a.camera.rpy == b.camera.rpy and a.camera.distortion[0] != 0.0 and b.camera.distortion[0] == 0.0
