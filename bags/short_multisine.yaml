# The shipped bag's params: the paper's nominal setup (params/nominal.yaml)
# with a 0.5 s multisine period (2 Hz lines, 2-500 Hz) instead of the demo's 10 s.
vabh_controller:
  ros__parameters:
    enabled: false
excitation_generator:
  ros__parameters:
    kind: multisine
    f_min_hz: 2.0
    f_max_hz: 500.0
    amplitude_v: 0.01
    period_s: 0.5
    seed: 0
