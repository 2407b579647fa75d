# Node parameters of the closed loop, for `ros2 launch par4_bringup par4_demo.launch.py` and for
# `par4 demo` (par4_bringup.node_config: this file, then par4_nodes_<mode>.yaml, then the demo's
# command-line options). Every parameter, its default and meaning: README, "Parameters". The robot
# and camera come from par4_description/config/par4.yaml (params_file '' = that one); any of its
# keys can be set here too.
sim_node:
  ros__parameters:
    camera_rate: 250.0
    initial_pose: [0.0, 0.0, -0.9, 0.0]     # x, y, z [m], theta [deg]
vision_node:
  ros__parameters:
    debug_image: false
servo_node:
  ros__parameters:
    goal_pose: [0.1, -0.1, -0.85, 20.0]     # the seed's general scenario; rotation: [0.0, 0.0, -0.9, 20.0]
    feature_space: camera
    interaction: mean
recorder_node:
  ros__parameters:
    compression: zstd
