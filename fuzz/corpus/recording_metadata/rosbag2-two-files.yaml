rosbag2_bagfile_information:
  version: 5
  storage_identifier: mcap
  duration:
    nanoseconds: 1
  topics_with_message_count:
    - topic_metadata:
        name: /tf
      message_count: 1
  compression_format: ""
  compression_mode: ""
  relative_file_paths:
    - rosbag2_2024_01_01-00_00_00_0.mcap
    - rosbag2_2024_01_01-00_00_00_1.mcap
  files:
    - path: x.mcap
