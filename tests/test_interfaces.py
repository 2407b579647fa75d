"""par4_interfaces: the messages import, serialise, and cross a real process boundary intact."""

import sys
import textwrap

import pytest
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message

from par4_interfaces.msg import LegEdge, LegEdges, ServoStatus
from par4_runtime.processes import NodeProcess, wait_for
from par4_runtime.ros_env import ros_env


def make_edges(seq: int) -> LegEdges:
    msg = LegEdges()
    msg.header.frame_id = "par4_camera"
    msg.header.stamp.sec = seq
    msg.header.stamp.nanosec = 123
    for k in range(8):
        e = LegEdge(leg=k // 2 + 1, edge=k % 2 + 1)
        e.normal_pixel = [0.6, -0.8, 100.0 + k]
        e.normal_camera = [0.0, 1.0, -0.01 * k]
        e.residual = 0.05 * k
        e.num_samples = 40 + k
        e.valid = k != 3
        msg.edges.append(e)
    return msg


def test_constants_and_field_sizes():
    s = ServoStatus()
    assert [s.STATE_IDLE, s.STATE_SERVOING, s.STATE_CONVERGED, s.STATE_HOLDING, s.STATE_FAULT] == [0, 1, 2, 3, 4]
    assert len(s.edge_error_sq) == 8 and len(s.error) == 24 and len(s.twist) == 4


def test_serialisation_round_trip():
    msg = make_edges(7)
    back = deserialize_message(serialize_message(msg), LegEdges)
    assert back == msg
    status = ServoStatus(state=ServoStatus.STATE_HOLDING, reason="stale joint_states", feature_space="camera")
    status.error_norm = 1.5e-3
    assert deserialize_message(serialize_message(status), ServoStatus) == status


PUBLISHER = textwrap.dedent(
    """
    import sys, time, rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from par4_interfaces.msg import ServoStatus
    sys.path.insert(0, sys.argv[1])
    from test_interfaces import make_edges
    from par4_interfaces.msg import LegEdges
    rclpy.init()
    node = rclpy.create_node("par4_interfaces_test_pub")
    qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
    pe = node.create_publisher(LegEdges, "test_edges", qos)
    ps = node.create_publisher(ServoStatus, "test_status", qos)
    deadline = time.monotonic() + 20.0
    while pe.get_subscription_count() == 0 or ps.get_subscription_count() == 0:
        if time.monotonic() > deadline:
            sys.exit(3)
        time.sleep(0.05)
    for k in range(20):
        pe.publish(make_edges(k))
        st = ServoStatus(state=ServoStatus.STATE_SERVOING, reason=f"cycle {k}")
        st.joint_velocities = [0.1 * k, -0.2, 0.3, float(k)]
        ps.publish(st)
        time.sleep(0.01)
    time.sleep(2.0)
    """
)


@pytest.mark.ros
def test_messages_cross_processes(tmp_path):
    rclpy.init()
    node = rclpy.create_node("par4_interfaces_test_sub")
    edges: list[LegEdges] = []
    status: list[ServoStatus] = []
    qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(LegEdges, "test_edges", edges.append, qos)
    node.create_subscription(ServoStatus, "test_status", status.append, qos)
    script = tmp_path / "pub.py"
    script.write_text(PUBLISHER)
    pub = NodeProcess("pub", [sys.executable, str(script), str(__file__.rsplit("/", 1)[0])], ros_env(), tmp_path)
    pub.start()
    try:
        def done() -> bool:
            rclpy.spin_once(node, timeout_sec=0.05)
            return len(edges) >= 20 and len(status) >= 20

        assert wait_for(done, timeout=30.0, period=0.0), pub.log_text()
    finally:
        pub.stop()
        node.destroy_node()
        rclpy.try_shutdown()
    assert [m.header.stamp.sec for m in edges] == list(range(20))
    assert edges[5] == make_edges(5)
    assert [e.valid for e in edges[0].edges] == [True, True, True, False, True, True, True, True]
    assert status[19].reason == "cycle 19" and list(status[19].joint_velocities) == [0.1 * 19, -0.2, 0.3, 19.0]
