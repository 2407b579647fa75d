"""The names every Par4 node shares: topics, joints, frames (one definition, see README)."""

# Topics (relative names: a node's namespace and remappings apply).
JOINT_STATES = "joint_states"  # sensor_msgs/JointState, par4_sim
IMAGE = "camera/image_raw"  # sensor_msgs/Image mono8, par4_sim
CAMERA_INFO = "camera/camera_info"  # sensor_msgs/CameraInfo, par4_sim
GROUND_TRUTH_POSE = "ground_truth/pose"  # geometry_msgs/PoseStamped of C4, evaluation only
ROBOT_MARKERS = "robot_markers"  # visualization_msgs/MarkerArray, par4_sim
LEG_EDGES = "leg_edges"  # par4_interfaces/LegEdges, par4_vision
VISION_DEBUG_IMAGE = "vision/debug_image"  # sensor_msgs/Image bgr8, par4_vision (optional)
SERVO_COMMANDS = "servo/commands"  # std_msgs/Float64MultiArray, 4 joint velocities [rad/s]
SERVO_STATUS = "servo/status"  # par4_interfaces/ServoStatus, par4_servo
SERVO_GOAL_EDGES = "servo/goal_edges"  # par4_interfaces/LegEdges: desired edges s*
SERVO_GOAL_POSE = "servo/goal_pose"  # geometry_msgs/PoseStamped: desired pose, edges by the model
SERVO_DESIRED_EDGES = "servo/desired_edges"  # par4_interfaces/LegEdges: the s* in use (bags hold the goal)
SERVO_DESIRED_JOINTS = "servo/desired_joints"  # sensor_msgs/JointState: its q*, when known (same stamp)

# Services.
CAPTURE_GOAL = "~/capture_goal"  # std_srvs/Trigger on the servo node: current edges become s*

# Joints and frames.
JOINT_NAMES = ("q1", "q2", "q3", "q4")
BASE_FRAME = "par4_base"
CAMERA_FRAME = "par4_camera"  # optical frame of the fixed camera
