rosbag2_bagfile_information:
  storage_identifier: 'mcap'
  compression_mode: NONE
  relative_file_paths: [a/b.mcap, "c\u00e9.mcap", 'it''s.mcap']
