# rosbags
---
rosbag2_bagfile_information:
  version: 8
  storage_identifier: mcap
  relative_file_paths:
  - bag.mcap # the only one
  starting_time:
    nanoseconds_since_epoch: 0
  compression_mode: ''
