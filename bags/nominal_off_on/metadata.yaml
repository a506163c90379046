rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    vabh.schedule: '[{"name": "plant", "from_sample": 0, "settle_s": 0.8, "periods":
      2}, {"name": "nominal VABH", "from_sample": 180000, "settle_s": 0.8, "periods":
      2}]'
  duration:
    nanoseconds: 3600000000
  files:
  - duration:
      nanoseconds: 3600000000
    message_count: 36400
    path: bag.mcap
    starting_time:
      nanoseconds_since_epoch: 0
  message_count: 36400
  relative_file_paths:
  - bag.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 0
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 364
    topic_metadata:
      name: excitation
      offered_qos_profiles: []
      serialization_format: cdr
      type: vabh_msgs/msg/SignalBlock
      type_description_hash: 
        RIHS01_74b7f7073896da65d49eaf936c1da1ec322788ee4c451da52bcb8ea720874784
  - message_count: 2
    topic_metadata:
      name: controller_state
      offered_qos_profiles: []
      serialization_format: cdr
      type: vabh_msgs/msg/ControllerState
      type_description_hash: 
        RIHS01_20d4ebbae5fbd54e0f3a8654971de65fd3131cb94380d6459245ce252f22cf70
  - message_count: 34
    topic_metadata:
      name: /diagnostics
      offered_qos_profiles: []
      serialization_format: cdr
      type: diagnostic_msgs/msg/DiagnosticArray
      type_description_hash: 
        RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e
  - message_count: 18000
    topic_metadata:
      name: acceleration
      offered_qos_profiles: []
      serialization_format: cdr
      type: vabh_msgs/msg/SignalBlock
      type_description_hash: 
        RIHS01_74b7f7073896da65d49eaf936c1da1ec322788ee4c451da52bcb8ea720874784
  - message_count: 18000
    topic_metadata:
      name: control_force
      offered_qos_profiles: []
      serialization_format: cdr
      type: vabh_msgs/msg/SignalBlock
      type_description_hash: 
        RIHS01_74b7f7073896da65d49eaf936c1da1ec322788ee4c451da52bcb8ea720874784
  version: 9
