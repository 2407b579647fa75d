"""The servo's CDR paths: LegEdges read from its bytes, ServoStatus and the command written as bytes,
each against rclpy's (de)serialisation of the same message (rclpy leaves padding bytes unset, so
written bytes are compared as the messages they decode to, and by length)."""

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64MultiArray

from par4_description.params import load_params
from par4_interfaces.msg import LegEdge, LegEdges, ServoStatus
from par4_runtime.edges_cdr import EdgesCdrError, decode_leg_edges, encode_leg_edges
from par4_servo.control import Controller
from par4_servo.messages import (
    arrays_to_edges,
    command_cdr,
    command_msg,
    edges_quality,
    edges_to_arrays,
    received_edges_from_cdr,
    status_cdr,
    status_msg,
)
from par4_servo.status import Reason, ServoState

RNG = np.random.default_rng(7)


def _edges(frame_id: str = "camera_optical"):
    n_p = RNG.normal(size=(8, 3))
    n_c = RNG.normal(size=(8, 3))
    residual = RNG.random(8)
    samples = RNG.integers(0, 64, 8)
    valid = RNG.random(8) < 0.7
    status = RNG.integers(0, 11, 8)
    return encode_leg_edges(123, 456789, frame_id, n_p, n_c, residual.tolist(), samples.tolist(),
                            valid.tolist(), status.tolist()), (n_p, n_c, residual, samples, valid, status)


@pytest.mark.parametrize("frame_id", ["camera_optical", "c", "abc", "a_longer_frame_name_x"])
def test_leg_edges_decode_equals_rclpy(frame_id):
    data, (n_p, n_c, residual, samples, valid, status) = _edges(frame_id)
    sec, nanosec, fid, e = decode_leg_edges(data)
    msg = deserialize_message(data, LegEdges)
    assert (sec, nanosec, fid) == (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id)
    assert np.array_equal(e["normal_pixel"], n_p) and np.array_equal(e["normal_camera"], n_c)
    assert np.array_equal(e["residual"], residual) and np.array_equal(e["num_samples"], samples)
    assert np.array_equal(e["valid"] != 0, valid) and np.array_equal(e["status"], status)
    got = received_edges_from_cdr(data)
    (c, p, v), _, _ = edges_to_arrays(msg)
    assert np.array_equal(got.arrays[0], c) and np.array_equal(got.arrays[1], p) and np.array_equal(got.arrays[2], v)
    r, s = edges_quality(msg)
    assert np.array_equal(got.residual, r) and np.array_equal(got.num_samples, s)
    assert got.header.stamp.sec == 123 and got.header.frame_id == frame_id


def test_other_leg_edges_go_through_rclpy():
    msg = LegEdges()
    msg.edges = [LegEdge(leg=1, edge=1)] * 7
    data = serialize_message(msg)
    with pytest.raises(EdgesCdrError):
        decode_leg_edges(data)
    got = received_edges_from_cdr(data)  # the message path: refused as malformed, with the reason
    assert got.arrays is None and got.reason == Reason.MALFORMED_EDGES and "7 edges" in got.detail
    swapped = arrays_to_edges(np.ones((4, 2, 3)), np.ones((4, 2, 3)), np.ones((4, 2), dtype=bool))
    swapped.edges[0].edge, swapped.edges[1].edge = 2, 1
    data = serialize_message(swapped)
    with pytest.raises(EdgesCdrError):
        decode_leg_edges(data)
    assert received_edges_from_cdr(data).arrays is None
    good, _ = _edges()
    for bad in (good[:-1], good + b"\x00", good + b"\x00" * 4, b"\x00\x00\x00\x00" + good[4:], good[:10]):
        with pytest.raises(EdgesCdrError):
            decode_leg_edges(bad)


def test_padded_leg_edges_read_in_place():
    """Fast DDS pads a LegEdges that rclpy serialises to a multiple of 4 bytes: the fast path reads it."""
    good, _ = _edges()
    padded = good + b"\x00" * (-len(good) % 4)
    assert len(padded) > len(good)
    assert decode_leg_edges(padded)[3].tobytes() == decode_leg_edges(good)[3].tobytes()
    msg = arrays_to_edges(RNG.normal(size=(4, 2, 3)), RNG.normal(size=(4, 2, 3)), np.ones((4, 2), dtype=bool))
    data = serialize_message(msg)
    _, _, _, e = decode_leg_edges(data)  # no EdgesCdrError: not the rclpy fallback
    (c, p, v), _, _ = edges_to_arrays(msg)
    assert np.array_equal(e["normal_camera"].reshape(4, 2, 3), c) and np.array_equal(e["valid"].reshape(4, 2) != 0, v)


def _outputs(params):
    c = Controller(params)
    yield c.output(ServoState.IDLE, [Reason.NO_GOAL])
    yield c.output(ServoState.HOLDING, [Reason.STALE_EDGES, Reason.EDGES_DROPPED], "edges 61.2 ms old")
    e = RNG.normal(size=(4, 2, 3))
    used = RNG.random((4, 2)) < 0.8
    yield c.output(ServoState.SERVOING, [Reason.VELOCITY_SATURATED], "", qdot=RNG.normal(size=4),
                   twist=RNG.normal(size=4), error=e, used=used, error_norm=1.5, error_norm_camera=1.2, cond=12.5,
                   gain=0.8, scale=0.5)


def test_status_and_command_bytes_equal_rclpy():
    params = load_params()
    stamp = Time(sec=1765000000, nanosec=4000000)
    for out in _outputs(params):
        for space in ("camera", "pixel"):  # rclpy leaves its padding bytes unset: compare the messages
            want = status_msg(out, stamp, space, 3.2e-4)
            got = status_cdr(out, stamp, space, 3.2e-4)
            assert len(got) == len(serialize_message(want)) and deserialize_message(got, ServoStatus) == want
        want = command_msg(out.qdot)
        got = command_cdr(out.qdot)
        assert len(got) == len(serialize_message(want)) and deserialize_message(got, Float64MultiArray) == want
