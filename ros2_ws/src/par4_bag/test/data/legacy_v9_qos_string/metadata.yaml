rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 290000001
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  message_count: 60
  topics_with_message_count:
  - topic_metadata:
      name: /leg_edges
      type: par4_interfaces/msg/LegEdges
      serialization_format: cdr
      offered_qos_profiles: "- history: keep_last\n  depth: 10\n  reliability: reliable\n\
        \  durability: volatile\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n\
        \  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: automatic\n\
        \  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n\
        \  avoid_ros_namespace_conventions: false\n"
      type_description_hash: RIHS01_ae1a416b1ede465d928a0d6ba7ffa371695cfdc23a8a03c27f5863107e716134
    message_count: 30
  - topic_metadata:
      name: /joint_states
      type: sensor_msgs/msg/JointState
      serialization_format: cdr
      offered_qos_profiles: "- history: keep_last\n  depth: 10\n  reliability: reliable\n\
        \  durability: volatile\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n\
        \  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: automatic\n\
        \  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n\
        \  avoid_ros_namespace_conventions: false\n"
      type_description_hash: RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
    message_count: 30
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - legacy_v9_qos_string_0.mcap
  files:
  - path: legacy_v9_qos_string_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1700000000000000000
    duration:
      nanoseconds: 290000001
    message_count: 60
  custom_data:
    goal: 0 0 -0.85 20
    note: written by par4_bag before the version-9 QoS layout
  ros_distro: jazzy
