# The run keys for the four nodes started by hand (no `vabh bench`), given after
# a setup file; every node takes the same two files:
#   NODE --ros-args --params-file params/nominal.yaml --params-file params/by_hand.yaml
# Each loop publisher holds its first block until its peer and the recorder
# listen, so the start order does not matter and no block goes unrecorded.
vabh_controller:
  ros__parameters:
    use_sim_time: true
    wait_for_subscribers: 2   # the plant and the recorder
excitation_generator:
  ros__parameters:
    use_sim_time: true
    wait_for_subscribers: 2   # the plant and the recorder
plant_simulator:
  ros__parameters:            # owns /clock: no use_sim_time here
    wait_for_subscribers: 2   # the controller and the recorder
    duration_s: 12.0          # 1 s settling + one 10 s period + 1 s; then it exits
    exit_at_end: true
bag_recorder:
  ros__parameters:
    use_sim_time: true        # log time = simulated time
    bag_path: out/by_hand/bag # must not exist yet
