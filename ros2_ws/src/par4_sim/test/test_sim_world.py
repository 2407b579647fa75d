"""sim_node with a world_file: images, joint states (encoder offsets), camera_info and ground truth
are the world's, not the model's; a bad world file stops the node with the file or key named."""

import math
import zlib

import numpy as np
import pytest

from par4_description import igm, load_params
from par4_description.world import WorldMagnitudes, draw_world, world_header, write_world
from par4_runtime.processes import wait_for
from par4_sim.render import Renderer, RenderOptions
from par4_sim.testing import start_sim, wait_images

pytestmark = pytest.mark.ros
MODEL = load_params()


def test_the_sim_simulates_the_world(tmp_path, probe):
    world = draw_world(MODEL, 3)
    path = write_world(tmp_path / "world.yaml", world, world_header("par4.yaml", 3, WorldMagnitudes()))
    assert np.abs(world.joint_offsets).max() > 0 and world.camera.distortion[0] != 0.0
    sim = start_sim(tmp_path, world_file=str(path), camera_rate=20.0, joint_state_rate=50.0)
    try:
        assert wait_images(probe, 3, 120.0, sim), sim.log_text()
        images, joints = probe.snapshot()
        with probe.lock:
            infos, poses = list(probe.infos), list(probe.poses)
    finally:
        assert sim.stop() == 0, sim.log_text()
    X0 = world.start_pose
    q_true = igm(world.robot, X0)
    # joint states: the encoder readings of the world's joints, q_read = q - dq
    np.testing.assert_allclose(joints[-1][1], q_true - world.joint_offsets, atol=1e-12)
    assert np.abs(q_true - igm(MODEL.robot, X0)).max() > 1e-3  # (the model's IGM would be another q)
    # camera_info: the model's K and plumb_bob D (the calibration a driver publishes), not the world's
    info = infos[-1][1]
    assert info.distortion_model == "plumb_bob"
    np.testing.assert_allclose(np.reshape(info.k, (3, 3)), MODEL.camera.K)
    np.testing.assert_allclose(info.d, MODEL.camera.D)
    assert world.camera.D[0] != MODEL.camera.D[0]  # the world's lens is a calibration error, not told
    # ground truth: the start pose in the world
    p = poses[-1][1].pose
    np.testing.assert_allclose([p.position.x, p.position.y, p.position.z], X0[:3], atol=1e-9)
    assert 2.0 * math.atan2(p.orientation.z, p.orientation.w) == pytest.approx(float(X0[3]), abs=1e-9)
    # the image: the world rendered at the true joints (not the model)
    crc_world = zlib.crc32(Renderer(world, RenderOptions()).render(q_true, X0, 0.0).image.tobytes())
    crc_model = zlib.crc32(Renderer(MODEL, RenderOptions()).render(igm(MODEL.robot, X0), X0, 0.0).image.tobytes())
    assert crc_world != crc_model
    assert images[-1][1] == crc_world


@pytest.mark.parametrize(("content", "message"), [(None, "cannot read parameter file"),
                                                   ("robot: {colour: red}\n", "robot.colour")])
def test_a_bad_world_file_stops_the_node_naming_it(tmp_path, content, message):
    path = tmp_path / "world.yaml"
    if content is not None:
        path.write_text(content)
    sim = start_sim(tmp_path, world_file=str(path))
    assert wait_for(lambda: not sim.alive(), 120.0)
    assert sim.stop() == 2
    log = sim.log_text()
    assert message in log and "Traceback" not in log, log


def test_initial_joints_place_the_world_robot_by_its_fgm(tmp_path, probe):
    """initial_joints are encoder readings: the world robot stands at FGM_world(reading + dq)."""
    from par4_description.geometry import fgm

    world = draw_world(MODEL, 4)
    path = write_world(tmp_path / "world.yaml", world)
    goal = MODEL.scenarios["general"]
    q_read = igm(MODEL.robot, goal)  # what joint-space control with the (nominal) model commands
    sim = start_sim(tmp_path, world_file=str(path), camera_rate=20.0, joint_state_rate=50.0,
                    initial_joints=[math.degrees(v) for v in q_read])
    try:
        assert wait_images(probe, 2, 120.0, sim), sim.log_text()
        _, joints = probe.snapshot()
        with probe.lock:
            poses = list(probe.poses)
    finally:
        assert sim.stop() == 0, sim.log_text()
    X = fgm(world.robot, world.joints_from_encoders(q_read), world.start_pose)
    p = poses[-1][1].pose
    np.testing.assert_allclose([p.position.x, p.position.y, p.position.z], X[:3], atol=1e-9)
    np.testing.assert_allclose(joints[-1][1], q_read, atol=1e-9)
    assert np.linalg.norm(X[:3] - goal[:3]) > 1e-3  # the world is not the model: it misses the goal
