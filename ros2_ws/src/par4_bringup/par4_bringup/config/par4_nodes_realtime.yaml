# Realtime (wall clock, hardware-timed encoders and camera): added to par4_nodes.yaml
# (docs/architecture.md, "Lockstep and realtime").
sim_node:
  ros__parameters:
    mode: realtime
vision_node:
  ros__parameters:
    # Skip images older than this, so a vision behind the camera answers the newest frames. Below
    # the servo's watchdog_timeout (0.05 s by stamp): edges of an image taken at that age would be
    # stale by the time they are tracked and sent, and refused; 20 ms is left for tracking,
    # transport and control.
    max_image_age: 0.03
servo_node:
  ros__parameters:
    watchdog_timeout: 0.05
    edge_clock: ros
recorder_node:
  ros__parameters: {}
