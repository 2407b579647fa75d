"""The names every Par4 node shares: topics, joints, frames (one definition, see README)."""

# Topics (relative names: a node's namespace and remappings apply).
JOINT_STATES = "joint_states"  # sensor_msgs/JointState, par4_sim
IMAGE = "camera/image_raw"  # sensor_msgs/Image mono8, par4_sim
CAMERA_INFO = "camera/camera_info"  # sensor_msgs/CameraInfo, par4_sim
GROUND_TRUTH_POSE = "ground_truth/pose"  # geometry_msgs/PoseStamped of C4, evaluation only
ROBOT_MARKERS = "robot_markers"  # visualization_msgs/MarkerArray, par4_sim
LEG_EDGES = "leg_edges"  # par4_interfaces/LegEdges, par4_vision
EDGE_ANNOTATIONS = "vision/edge_annotations"  # foxglove_msgs/ImageAnnotations, derived by the recorder (bags)
VISION_DEBUG_IMAGE = "vision/debug_image"  # sensor_msgs/Image bgr8, par4_vision (optional)
# std_msgs/Float64MultiArray: data = (qdot_1..qdot_4) [rad/s] in JOINT_NAMES order, one per leg_edges
# message (a ros2_control JointGroupVelocityController's input); a driver stops the motors when
# commands stop (par4_servo README, "Command contract")
SERVO_COMMANDS = "servo/commands"
# sensor_msgs/JointState: the same command stamped with the image it answers (header.stamp), name =
# JOINT_NAMES, velocity [rad/s]; a driver refuses one older than its bound (the sim: max_command_age)
SERVO_COMMANDS_STAMPED = "servo/commands_stamped"
SERVO_STATUS = "servo/status"  # par4_interfaces/ServoStatus, par4_servo
SERVO_GOAL_EDGES = "servo/goal_edges"  # par4_interfaces/LegEdges: desired edges s*
SERVO_GOAL_POSE = "servo/goal_pose"  # geometry_msgs/PoseStamped: desired pose, edges by the model
SERVO_DESIRED_EDGES = "servo/desired_edges"  # par4_interfaces/LegEdges: the s* in use (bags hold the goal)
SERVO_DESIRED_JOINTS = "servo/desired_joints"  # sensor_msgs/JointState: its q*, when known (same stamp)

# Services.
CAPTURE_GOAL = "~/capture_goal"  # std_srvs/Trigger on the servo node: current edges become s*
CAPTURE_REFUSED = "goal refused: "  # how a capture_goal answer starts when the goal check refused the edges

# Joints and frames. Frame names follow REP 103/105: lowercase, a ``par4_`` prefix, the camera's
# optical frame (z forward along the optical axis, x right, y down in the image: the model's F_c)
# suffixed ``_optical_frame``. The tree: par4_base -> par4_camera_optical_frame (/tf_static, the
# camera pose of the parameter file), par4_base -> par4_nacelle and par4_base -> par4_arm_i
# (/tf, the simulator's ground truth). See README "Frames".
JOINT_NAMES = ("q1", "q2", "q3", "q4")
BASE_FRAME = "par4_base"  # F_b: origin at the centre of the motor plane, z up
CAMERA_FRAME = "par4_camera_optical_frame"  # F_c, the fixed camera's optical frame (images, edges)
NACELLE_FRAME = "par4_nacelle"  # origin C4, axes (x_e, y_e, z_e)
ARM_FRAMES = ("par4_arm_1", "par4_arm_2", "par4_arm_3", "par4_arm_4")  # F_pi: origin P_i, axes (x_pi, y_pi, z_pi)

# TF and time (absolute names: tf2 and rclpy's time source use these, whatever the namespace).
TF = "/tf"  # tf2_msgs/TFMessage, par4_sim (ground truth, at the camera rate)
TF_STATIC = "/tf_static"  # tf2_msgs/TFMessage, transient local (par4_sim, or par4_bringup's static_tf_node)
CLOCK = "/clock"  # rosgraph_msgs/Clock, par4_sim in lockstep (the others then run with use_sim_time)
