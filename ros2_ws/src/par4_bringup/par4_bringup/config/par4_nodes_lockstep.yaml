# Lockstep (deterministic, on the simulator's /clock): added to par4_nodes.yaml (docs/architecture.md,
# "Lockstep and realtime").
sim_node:
  ros__parameters:
    mode: lockstep
    # Frame 0 waits for the vision and the recorder (images) and for the sim itself and the recorder
    # (servo/status), then for every subscriber to match, so the bag holds the whole run.
    min_image_subscribers: 2
    min_status_subscribers: 2
    lockstep_start_delay: 2.0
vision_node:
  ros__parameters:
    use_sim_time: true
    max_image_age: 0.0                      # answer every image
servo_node:
  ros__parameters:
    use_sim_time: true
    # The simulator waits for each answer, so edges may come > 50 ms apart in wall time while the
    # robot is still; the watchdog then only needs to catch a dead vision.
    watchdog_timeout: 0.5
    edge_clock: joints                      # stamps are the sim's clock, behind the wall clock
recorder_node:
  ros__parameters:
    use_sim_time: true
