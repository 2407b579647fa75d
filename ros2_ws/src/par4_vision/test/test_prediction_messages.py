"""Prediction (FGM warm start), node parameter schema, message conversions."""

from __future__ import annotations

import array

import numpy as np
import pytest
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import Header

from par4_description.geometry import FGMNotConvergedError, igm
from par4_description.lines import model_edges
from par4_interfaces.msg import LegEdge
from par4_vision.config import TrackerConfig
from par4_vision.edges import EdgeSet, EdgeStatus
from par4_vision.messages import camera_from_msg, distortion_from_msg, edges_to_msg, image_from_msg
from par4_vision.node_params import all_specs, tracker_config, validate
from par4_vision.prediction import PosePredictor, predict_from_joints, predict_from_pose


def test_prediction_from_joints_is_the_models_edges(params):
    X = np.asarray(params.scenarios["general"])
    q = igm(params.robot, X)
    p = predict_from_joints(params, q)
    m = model_edges(params, q, X)
    assert np.allclose(p.X, X, atol=1e-9) and np.allclose(p.n_pixel, m.n_p, atol=1e-9)
    assert np.allclose(p.ends, m.end_pixels) and p.in_front.all()
    assert np.allclose(predict_from_pose(params, X).n_pixel, m.n_p)


def test_pose_predictor_warm_starts_and_recovers(params):
    pred = PosePredictor(params)
    X = np.asarray(params.scenarios["rotation"])
    p = pred.predict(igm(params.robot, X))
    assert np.allclose(pred.last_pose, X, atol=1e-9) and np.allclose(p.X, X, atol=1e-9)
    with pytest.raises(ValueError):
        pred.predict(np.array([0.0, np.nan, 0.0, 0.0]))
    with pytest.raises(FGMNotConvergedError):
        pred.predict(np.radians([200.0, 200.0, 200.0, 200.0]))
    pred.last_pose = np.array([0.5, 0.5, 0.0, 1.0])  # a bad warm start: the start pose is tried next
    X2 = np.asarray(params.scenarios["general"])
    assert np.allclose(pred.predict(igm(params.robot, X2)).X, X2, atol=1e-9)


def test_node_parameter_schema():
    specs = {s.name: s for s in all_specs()}
    assert specs["debug_image"].default is False  # off by default
    for f in ("search_range", "min_contrast", "samples_per_edge", "max_residual"):
        assert "tracker." + f in specs and "[" in specs["tracker." + f].description  # units in the text
    values = {s.name: s.default for s in specs.values()}
    assert validate(values) is None
    assert tracker_config(values) == TrackerConfig()
    assert "max_joint_state_age" in validate({**values, "max_joint_state_age": 0.0})
    assert "qos_depth" in validate({**values, "qos_depth": 0})
    assert "tracker.search_range" in validate({**values, "tracker.search_range": -2.0})


def _image(pixels: np.ndarray, encoding: str, step: int | None = None, big: bool = False) -> Image:
    h, w = pixels.shape[:2]
    msg = Image(height=h, width=w, encoding=encoding, is_bigendian=int(big))
    msg.step = pixels.strides[0] if step is None else step
    msg.data = array.array("B", pixels.tobytes())
    return msg


def test_image_conversions():
    rng = np.random.default_rng(0)
    g = rng.integers(0, 256, (6, 8), dtype=np.uint8)
    img, why = image_from_msg(_image(g, "mono8"))
    assert why == "" and np.array_equal(img, g)
    padded = np.zeros((6, 12), np.uint8)
    padded[:, :8] = g
    assert np.array_equal(image_from_msg(_image(padded, "mono8", step=12))[0][:, :8], g)
    bgr = np.stack((g, g, g), axis=-1)
    assert np.array_equal(image_from_msg(_image(bgr, "bgr8"))[0], g)
    assert np.array_equal(image_from_msg(_image(bgr, "rgb8"))[0], g)
    g16 = g.astype(np.uint16) * 256
    assert np.array_equal(image_from_msg(_image(g16, "mono16"))[0], g16)
    assert np.array_equal(image_from_msg(_image(g16.astype(">u2"), "mono16", big=True))[0], g16)
    for msg, text in (
        (_image(g.astype(np.float32), "32FC1"), "unsupported image encoding"),
        (_image(g, "mono8", step=4), "step"),
        (_image(np.zeros((0, 8), np.uint8), "mono8"), "empty"),
    ):
        out, why = image_from_msg(msg)
        assert out is None and text in why
    short = _image(g, "mono8")
    short.data = array.array("B", g.tobytes()[:20])
    assert "image data has 20 bytes" in image_from_msg(short)[1]


def test_camera_info_and_joint_state_conversions(params):
    info = CameraInfo(width=640, height=480, k=[float(v) for v in np.asarray(params.camera.K).ravel()])
    (K, w, h), why = camera_from_msg(info)
    assert why == "" and np.allclose(K, params.camera.K) and (w, h) == (640, 480)
    assert camera_from_msg(CameraInfo(width=640, height=480))[0] is None  # K all zero
    info.k[0] = float("nan")
    assert "finite" in camera_from_msg(info)[1]
    # lens distortion: plumb_bob accepted, zeros or empty D mean none, other models refused with the reason
    D, why = distortion_from_msg(CameraInfo(distortion_model="plumb_bob", d=[-0.05, 0.01, 0.001, 0.0, 0.0]))
    assert why == "" and np.allclose(D, [-0.05, 0.01, 0.001, 0.0, 0.0])
    assert not np.any(distortion_from_msg(CameraInfo())[0])
    assert not np.any(distortion_from_msg(CameraInfo(distortion_model="equidistant", d=[0.0] * 4))[0])
    D, why = distortion_from_msg(CameraInfo(distortion_model="rational_polynomial", d=[0.1] + [0.0] * 7))
    assert D is None and "plumb_bob only" in why
    D, why = distortion_from_msg(CameraInfo(distortion_model="plumb_bob", d=[float("nan")] + [0.0] * 4))
    assert D is None and "finite" in why


def test_edges_message_never_carries_a_nan():
    e = EdgeSet.invalid(EdgeStatus.OK)
    e.valid[0, 0] = True
    e.normal_pixel[0, 0] = [np.nan, 0.0, 1.0]
    e.normal_pixel[1, 0] = [0.6, 0.8, 0.0]  # invalid edges publish zeros
    e.residual[2, 1] = np.inf
    msg = edges_to_msg(e, Header(frame_id="cam"))
    assert msg.header.frame_id == "cam" and len(msg.edges) == 8
    vals = np.array([[*x.normal_pixel, *x.normal_camera, x.residual] for x in msg.edges])
    assert np.all(np.isfinite(vals))
    assert not msg.edges[0].valid and list(msg.edges[2].normal_pixel) == [0.0, 0.0, 0.0]
    assert msg.edges[0].status == LegEdge.STATUS_BAD_IMAGE  # claimed valid, not finite: refused with a code


def test_edge_status_values_match_the_message():
    for s in EdgeStatus:
        assert getattr(LegEdge, f"STATUS_{s.name}") == s.value
    assert {k for k in dir(LegEdge) if k.startswith("STATUS_")} == {f"STATUS_{s.name}" for s in EdgeStatus}


def test_pose_predictor_equals_predict_from_pose_and_reuses_a_repeated_q(params):
    """The predictor's folded-constant edges are the model's (predict_from_pose); the same q from
    the pose it gave returns the same prediction, a reset warm start recomputes it."""
    pred = PosePredictor(params)
    start, goal = np.asarray(params.start_pose), np.asarray(params.scenarios["general"])
    for s in np.linspace(0.0, 1.0, 12):
        X = start + s * (goal - start)
        q = igm(params.robot, X)
        p = pred.predict(q)
        ref = predict_from_pose(params, p.X, q)
        assert np.allclose(p.X, X, atol=1e-9)
        assert np.allclose(p.n_pixel, ref.n_pixel, atol=1e-12, rtol=0.0)
        assert np.allclose(p.ends, ref.ends, atol=1e-9, rtol=0.0) and np.array_equal(p.in_front, ref.in_front)
    assert pred.predict(q.copy()) is p
    pred.last_pose = None
    again = pred.predict(q)
    assert again is not p and np.allclose(again.n_pixel, p.n_pixel, atol=1e-12)


def test_edges_message_fields_and_serialisation():
    from rclpy.serialization import deserialize_message, serialize_message

    from par4_interfaces.msg import LegEdges

    e = EdgeSet.invalid(EdgeStatus.OK)
    e.valid[1, 1] = True
    e.normal_pixel[1, 1] = [0.6, 0.8, -3.0]
    e.normal_camera[1, 1] = [0.0, 0.6, 0.8]
    e.residual[1, 1] = 0.25
    e.num_samples[1, 1] = 40
    e.num_samples[0, 0] = -1  # never negative on the wire
    e.status[0, 1] = int(EdgeStatus.NOT_FOUND)
    msg = deserialize_message(serialize_message(edges_to_msg(e, Header(frame_id="cam"))), LegEdges)
    got = [(x.leg, x.edge, x.valid, x.num_samples) for x in msg.edges]
    assert got[:4] == [(1, 1, False, 0), (1, 2, False, 0), (2, 1, False, 0), (2, 2, True, 40)]
    assert list(msg.edges[3].normal_pixel) == [0.6, 0.8, -3.0] and msg.edges[3].residual == 0.25
    assert list(msg.edges[3].normal_camera) == [0.0, 0.6, 0.8]
    assert [x.status for x in msg.edges[:4]] == [LegEdge.STATUS_OK, LegEdge.STATUS_NOT_FOUND, 0, 0]


@pytest.mark.parametrize("frame_id", ["par4_camera", "", "cam"])
def test_edges_cdr_is_rclpys_serialisation_of_the_message(frame_id):
    """edges_to_cdr == serialize_message(edges_to_msg) byte for byte (NaN, invalid, odd frame ids)."""
    from builtin_interfaces.msg import Time
    from rclpy.serialization import deserialize_message, serialize_message

    from par4_interfaces.msg import LegEdges
    from par4_vision.messages import edges_to_cdr

    rng = np.random.default_rng(3)
    for trial in range(20):
        e = EdgeSet.invalid(EdgeStatus.BAD_IMAGE)
        e.normal_pixel = rng.normal(size=(4, 2, 3))
        e.normal_camera = rng.normal(size=(4, 2, 3))
        e.residual = rng.uniform(0, 1, size=(4, 2))
        e.num_samples = rng.integers(0, 65, size=(4, 2))
        e.valid = rng.uniform(size=(4, 2)) < 0.7
        e.status = np.where(e.valid, 0, rng.integers(1, 11, size=(4, 2)))
        if trial % 3 == 0:
            e.normal_camera[1, 0, 2] = np.nan  # published invalid, zeros
            e.residual[2, 1] = np.inf
        header = Header(stamp=Time(sec=1_700_000_000 + trial, nanosec=123_456_789 * (trial % 8)), frame_id=frame_id)
        data = edges_to_cdr(e, header)
        assert data == serialize_message(edges_to_msg(e, header))
        back = deserialize_message(data, LegEdges)
        assert back.header.frame_id == frame_id and len(back.edges) == 8
        sane = e.sanitised()  # an edge claimed valid with a NaN: BAD_IMAGE
        assert [x.status for x in back.edges] == sane.status.reshape(8).tolist()
