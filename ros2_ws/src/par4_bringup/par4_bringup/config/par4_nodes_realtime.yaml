# Realtime (wall clock, hardware-timed encoders and camera): added to par4_nodes.yaml
# (docs/architecture.md, "Lockstep and realtime").
sim_node:
  ros__parameters:
    mode: realtime
    # a command whose image is older than the servo's watchdog_timeout is refused, and one accepted
    # acts at most until then (par4_servo README, "Command contract")
    max_command_age: 0.05
vision_node:
  ros__parameters:
    # Skip images older than this, so a vision behind the camera answers the newest frames. Below
    # the servo's watchdog_timeout (0.05 s by stamp): edges of an image taken at that age would be
    # stale by the time they are tracked and sent, and refused; 20 ms is left for tracking,
    # transport and control.
    max_image_age: 0.03
    # A vision behind the camera answers the newest image waiting (the others counted as skipped),
    # and skips one more than 2 camera periods older than the freshest images it gets: its answers
    # stay within about 3 periods of the best the camera and transport allow (tracking and control
    # take the third) whatever the backlog.
    queue_policy: newest
    max_image_age_periods: 2.0
servo_node:
  ros__parameters:
    queue_policy: newest  # a servo behind the vision answers the newest edges waiting
    watchdog_timeout: 0.05
    edge_clock: ros
recorder_node:
  ros__parameters: {}
