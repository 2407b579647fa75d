"""`par4 render`: the PNG is the renderer's image, the JSON holds the model's edges; bad input exits 2."""

import json
import math

import cv2
import numpy as np
import pytest

from par4_bringup.cli import main
from par4_description import igm, load_params, model_edges
from par4_sim.render import Renderer, RenderOptions

PARAMS = load_params()


def test_pose_writes_the_image_and_its_edges(tmp_path, capsys):
    png = tmp_path / "out" / "frame.png"
    assert main(["render", "--pose", "0.1", "-0.1", "-0.85", "20", "-o", str(png), "--noise", "2", "--seed", "4"]) == 0
    assert "8/8 edges visible" in capsys.readouterr().out
    X = np.array([0.1, -0.1, -0.85, math.radians(20.0)])
    q = igm(PARAMS.robot, X)
    image = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
    expected = Renderer(PARAMS, RenderOptions(noise_sigma=2.0, seed=4)).render(q, X).image
    assert image.dtype == np.uint8 and np.array_equal(image, expected)
    doc = json.loads(png.with_suffix(".json").read_text())
    me = model_edges(PARAMS, q, X)
    assert doc["pose"]["theta_deg"] == pytest.approx(20.0)
    np.testing.assert_allclose(doc["joints_deg"], np.degrees(q))
    assert [(e["leg"], e["edge"]) for e in doc["edges"]] == [(i, j) for i in range(1, 5) for j in (1, 2)]
    np.testing.assert_allclose([e["normal_pixel"] for e in doc["edges"]], me.n_p.reshape(8, 3), atol=1e-12)
    np.testing.assert_allclose([e["normal_camera"] for e in doc["edges"]], me.n_c.reshape(8, 3), atol=1e-12)
    assert all(e["visible"] and len(e["segment_px"]) == 2 for e in doc["edges"])


def test_joints_in_degrees_give_the_fgm_pose(tmp_path):
    X = np.array([0.02, 0.03, -0.88, math.radians(-10.0)])
    q_deg = np.degrees(igm(PARAMS.robot, X))
    png = tmp_path / "j.png"
    edges = tmp_path / "edges.json"
    assert main(["render", "--joints", *[f"{v:.12f}" for v in q_deg], "-o", str(png), "--edges", str(edges)]) == 0
    doc = json.loads(edges.read_text())
    p = doc["pose"]
    np.testing.assert_allclose([p["x"], p["y"], p["z"], math.radians(p["theta_deg"])], X, atol=1e-9)


@pytest.mark.parametrize(
    "argv",
    [["--pose", "0", "0", "-3", "0"], ["--joints", "40", "40", "45", "nan"], ["--scenario", "nowhere"],
     ["--noise", "-1"], ["--joints", "90", "0", "90", "0"], ["-o", "frame.unknown"], ["--params", "/no/file.yaml"]],
)  # fmt: skip
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["render", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("par4 render: error:") and "\n" not in err and "Traceback" not in err


def test_image_option_flags_draw_the_image_options(tmp_path):
    from par4_sim.image_options import ImageOptions

    png = tmp_path / "hard.png"
    argv = ["render", "--pose", "0.05", "-0.03", "-0.85", "10", "-o", str(png), "--seed", "3", "--shading", "0.5",
            "--light-angle", "20", "--texture", "6", "--texture-scale", "3", "--gradient", "30",
            "--motion-blur", "0.01", "--motion-samples", "4", "--joint-velocities", "40", "40", "-40", "-40",
            "--drift-gain", "0.2",
            "--drift-period", "4", "--time", "1", "--occluder", "disc", "--occluder-center", "250", "150",
            "--occluder-size", "30", "30", "--occluder-grey", "220"]  # fmt: skip
    assert main(argv) == 0
    X = np.array([0.05, -0.03, -0.85, math.radians(10.0)])
    image = ImageOptions(shading=0.5, light_angle=20.0, background_texture=6.0, background_texture_scale=3.0,
                         background_gradient=30.0, motion_blur_exposure=0.01, motion_blur_samples=4,
                         lighting_drift_gain=0.2, lighting_drift_period=4.0, occluder="disc",
                         occluder_center=(250.0, 150.0), occluder_size=(30.0, 30.0), occluder_grey=220.0,
                         texture_seed=3)  # fmt: skip
    expected = Renderer(PARAMS, RenderOptions(seed=3), image=image).render(
        igm(PARAMS.robot, X), X, 1.0, qdot=np.radians([40.0, 40.0, -40.0, -40.0])
    )
    assert np.array_equal(cv2.imread(str(png), cv2.IMREAD_UNCHANGED), expected.image)
    assert not np.array_equal(expected.image, Renderer(PARAMS).render(igm(PARAMS.robot, X), X).image)
    doc = json.loads(png.with_suffix(".json").read_text())
    assert doc["options"]["image"]["occluder_center"] == [250.0, 150.0] and doc["options"]["image"]["shading"] == 0.5
    assert doc["options"]["joint_velocities_deg_s"] == [40.0, 40.0, -40.0, -40.0]


@pytest.mark.parametrize(
    ("argv", "flag"),
    [(["--shading", "2"], "--shading"), (["--occluder-size", "0", "4"], "--occluder-size"),
     (["--motion-samples", "1"], "--motion-samples"), (["--drift-gain", "nan"], "--drift-gain"),
     (["--joint-velocities", "1", "inf", "0", "0"], "--joint-velocities"), (["--light-angle", "120"], "--light-angle")],
)  # fmt: skip
def test_bad_image_option_flags_name_the_flag(tmp_path, capsys, argv, flag, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["render", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"par4 render: error: {flag}") and "\n" not in err, err


def test_a_parameter_file_with_a_lens_renders_through_it(tmp_path):
    from par4_description.params import default_params_path

    text = default_params_path().read_text()
    assert "distortion: [0.0, 0.0, 0.0, 0.0, 0.0]" in text
    lens_file = tmp_path / "lens.yaml"
    lens_file.write_text(
        text.replace("distortion: [0.0, 0.0, 0.0, 0.0, 0.0]", "distortion: [-0.2, 0.0, 0.0, 0.0, 0.0]")
    )
    png = tmp_path / "lens.png"
    assert main(["render", "--params", str(lens_file), "-o", str(png)]) == 0
    lens = load_params(lens_file)
    X = np.asarray(PARAMS.start_pose, dtype=float)
    expected = Renderer(lens).render(igm(lens.robot, X), X).image
    image = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
    assert np.array_equal(image, expected) and not np.array_equal(
        image, Renderer(PARAMS).render(igm(PARAMS.robot, X), X).image
    )
    doc = json.loads(png.with_suffix(".json").read_text())
    assert doc["distortion"] == [-0.2, 0.0, 0.0, 0.0, 0.0]
    np.testing.assert_allclose(
        [e["normal_pixel"] for e in doc["edges"]],
        model_edges(lens, igm(lens.robot, X), X).n_p.reshape(8, 3),
        atol=1e-12,
    )
