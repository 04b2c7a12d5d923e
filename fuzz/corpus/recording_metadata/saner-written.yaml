rosbag2_bagfile_information:
  version: 5
  storage_identifier: mcap
  duration:
    nanoseconds: 100000000
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  message_count: 11
  topics_with_message_count:
    - topic_metadata:
        name: "/camera/color/image_raw"
        type: "sensor_msgs/msg/Image"
        serialization_format: cdr
        offered_qos_profiles: ""
      message_count: 2
    - topic_metadata:
        name: "/tf"
        type: "tf2_msgs/msg/TFMessage"
        serialization_format: cdr
        offered_qos_profiles: ""
      message_count: 2
  compression_format: ""
  compression_mode: ""
  relative_file_paths:
    - "rec 'one'_0.mcap"
  files:
    - path: "rec 'one'_0.mcap"
      starting_time:
        nanoseconds_since_epoch: 1700000000000000000
      duration:
        nanoseconds: 100000000
      message_count: 11
