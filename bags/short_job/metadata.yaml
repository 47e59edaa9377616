rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 464100000001
  starting_time:
    nanoseconds_since_epoch: 16380000000
  message_count: 19597
  topics_with_message_count:
  - topic_metadata:
      name: /clock
      type: rosgraph_msgs/msg/Clock
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: best_effort
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564
    message_count: 18776
  - topic_metadata:
      name: /job/status
      type: weld_interfaces/msg/JobStatus
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_c46e81a291fd2059f7d9188457b45f61a4830b735f6fbe544aa938836760871e
    message_count: 811
  - topic_metadata:
      name: /localization/joints
      type: weld_interfaces/msg/JointLocationArray
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_fc4d130e68612493827712ea984f0cf466b7eda9715a2ba450767aa598493617
    message_count: 1
  - topic_metadata:
      name: /job/joint_results
      type: weld_interfaces/msg/JointResult
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_24ad6c2878d3a870524a34066a87ad2cdcd3b2e540e5560f61a1c8931fd084bb
    message_count: 6
  - topic_metadata:
      name: /planner/schedule
      type: weld_interfaces/msg/WeldSchedule
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_aa3e5f078fece7c4bf85f4828ca65114b56f41c0df2a7dc4025733c88f85f3ab
    message_count: 3
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - short_job_0.mcap
  files:
  - path: short_job_0.mcap
    starting_time:
      nanoseconds_since_epoch: 16380000000
    duration:
      nanoseconds: 464100000001
    message_count: 19597
  custom_data:
    weld.state: closed
  ros_distro: jazzy
