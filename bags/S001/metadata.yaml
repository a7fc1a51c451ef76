rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 15000000000
  files:
  - duration:
      nanoseconds: 15000000000
    message_count: 151
    path: S001.mcap
    starting_time:
      nanoseconds_since_epoch: 1118847015400000000
  message_count: 151
  relative_file_paths:
  - S001.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1118847015400000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 151
    topic_metadata:
      name: /scene_state
      offered_qos_profiles: []
      serialization_format: cdr
      type: comm_planner_msgs/msg/SceneState
      type_description_hash: 
        RIHS01_159bc9c246042c07af22a5800aa0198a23fcbfb041a6fa1721558da0ef5f8c62
  version: 9
