# Par4 robot and camera: the project's one parameter file.
# Geometry and conventions: docs/model.md ("Frames and nominal geometry").
# Every value may be overridden with a dotted key, e.g. camera.fx (par4_description.params.load_params).
robot:
  motor_radius: 0.25             # Rb [m], P_i = Rb (cos alpha_i, sin alpha_i, 0)
  motor_angle_offset_deg: 45.0   # alpha_1 [deg]; alpha_i = alpha_1 + (i-1)*90
  arm_length: 0.30               # l [m], A_i = P_i + l x_pi
  forearm_length: 0.80           # L [m], |A_i1 B_i1| = L
  parallelogram_width: 0.10      # H [m], A_i1 = A_i - (H/2) z_pi
  leg_radius: 0.010              # R [m], cylinder radius of the observed legs
  nacelle_rod: 0.10              # h [m], C1 = C4 + h y_e
  nacelle_half_width: 0.05       # w [m], b_1 = (w, e, 0)
  nacelle_half_depth: 0.05       # e [m]
  kappa: 4.0                     # end-effector rotation beta = kappa theta (display only)
  # legs:                        # optional, 4 entries (legs 1..4); each key overrides the symmetric value:
  # - {motor_point: [x, y, z], motor_axis_angle_deg: a, arm_length: l, forearm_length: L,
  #    parallelogram_width: H, nacelle_point: [x, y, z]}   # P_i, alpha_i, l_i, L_i, H_i, b_i [m, deg]
joint_limits_deg: [-20.0, 90.0]  # [min, max] of every q_i [deg]; the workspace box needs [-6.1, 77.6]
joint_offsets_deg: [0.0, 0.0, 0.0, 0.0]  # encoder offsets dq_i [deg]: true q_i = reading + dq_i; optional
camera:
  width: 640                     # [px]
  height: 480                    # [px]
  fx: 1000.0                     # [px]
  fy: 1000.0                     # [px]
  cx: 320.0                      # [px]
  cy: 240.0                      # [px]
  position: [0.0, 0.0, -2.5]     # origin of F_c in F_b (btc) [m]
  rpy_deg: [0.0, 0.0, 0.0]       # orientation of F_c in F_b (bRc = Rz(yaw) Ry(pitch) Rx(roll)) [deg]
  distortion: [0.0, 0.0, 0.0, 0.0, 0.0]  # plumb_bob k1 k2 p1 p2 k3 (CameraInfo D); optional, zeros = pinhole
workspace:                       # box of poses of C4 used for sampling and checks
  x: [-0.15, 0.15]               # [m]
  y: [-0.15, 0.15]               # [m]
  z: [-0.95, -0.75]              # [m]
  theta_deg: [-30.0, 30.0]       # [deg]
start_pose: [0.0, 0.0, -0.9, 0.0]    # x y z [m] theta [deg] (seed Sec. V)
scenarios:                           # desired poses, x y z [m] theta [deg] (seed Sec. V)
  rotation: [0.0, 0.0, -0.9, 20.0]
  general: [0.1, -0.1, -0.85, 20.0]
hardware_limits:                     # what the robot can take: safety parameters beyond these are refused
  max_joint_velocity: 2.0            # [rad/s] motors' top speed (servo max_joint_velocity, sim velocity_limit)
  max_command_timeout: 0.5           # [s] longest on one command or frame (servo watchdog_timeout, sim command_timeout)
  max_unit_tolerance: 1.0e-3         # largest | |n| - 1 | accepted (servo unit_tolerance, spaces_tolerance)
  max_closure_error: 0.1             # [m] largest ball-joint mismatch accepted (servo max_closure_error)
