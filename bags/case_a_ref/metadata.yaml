rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 1200000000000
  starting_time:
    nanoseconds_since_epoch: 1717417176677079296
  message_count: 24002
  topics_with_message_count:
    - topic_metadata:
        name: /unit1/plant/inputs
        type: sensor_msgs/msg/JointState
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 100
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
        type_description_hash: RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
      message_count: 12001
    - topic_metadata:
        name: /unit1/plant/measurements
        type: sensor_msgs/msg/JointState
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 100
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
        type_description_hash: RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
      message_count: 12001
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
    - case_a_ref_0.mcap
  files:
    - path: case_a_ref_0.mcap
      starting_time:
        nanoseconds_since_epoch: 1717417176677079296
      duration:
        nanoseconds: 1200000000000
      message_count: 24002
  custom_data: ~
  ros_distro: jazzy
