# An identification run of the plant (vabh identify): the VABH off, a multisine with
# lines fine enough for the most lightly damped mode (0.28 % at 79 Hz: a half-power
# bandwidth of 0.44 Hz, here 4 lines of 0.1 Hz), over whole periods, and the plant's
# sensors with noise. Run it with params/identify_schedule.yaml:
#   vabh simulate --params params/identify.yaml --schedule params/identify_schedule.yaml --out out/id
#   vabh identify out/id/bag --params params/identify.yaml --out out/id/identify
# SI units; the unit is in each name where it could be doubted.
/**:
  ros__parameters:
    beam:                     # host cantilever, Table 1
      length_m: 1.0
      width_m: 0.020
      thickness_m: 0.006
      youngs_modulus_pa: 210.0e+9
      density_kg_m3: 7800.0
      damping_ratio: 0.0005
      n_elements: 400
    layer:                    # damping layer on both faces, Table 1 (Section 3 models)
      thickness_m: 0.0008
      youngs_modulus_pa: 5.0e+9
      density_kg_m3: 920.0
      damping_ratio: 0.03
    damping:
      f_max_hz: 5000.0        # modes up to here get the structure's modal damping
    plant:                    # experimental setup, Section 4
      head_mass_kg: 0.060
      attach_offset_m: 0.020
      shaker_mass_kg: 0.150
      k_ground_n_m: 6.5e+3
      k_stinger_n_m: 4.0e+5
      # Identified bending modes, paper Table 2 (experimental modes 1, 2, 4, 5, 7, 9, 11;
      # 3, 6, 8, 10 are stinger coupling and torsion, not in this bending model). The
      # paper withholds the measured f_res: modes 1-9 are placed at this model's own
      # bending frequencies, mode 11 at its reported 458 Hz. Each FE mode takes the xi
      # of the identified mode nearest in frequency, within damping_match_tolerance
      # (relative); the others take modal_damping_rest. Replace both lists with your
      # rig's identification.
      identified_frequencies_hz: [17.0, 30.2, 79.1, 158.9, 265.2, 372.6, 458.0]
      identified_damping: [0.0265, 0.0179, 0.0028, 0.0041, 0.0041, 0.0191, 0.0741]
      damping_match_tolerance: 0.1
      modal_damping_rest: 0.02
      f_max_hz: 20000.0
      force_gain_n_per_v: 160.0
    loop:
      sample_rate_hz: 100000.0
      block_size: 20          # 200 µs loop delay
vabh_controller:
  ros__parameters:
    abh:                      # the virtual wedge, Table 1 with xi_ABH = 5 %
      length_m: 1.0
      exponent: 2.0
      truncation_m: 0.010
      youngs_modulus_pa: 210.0e+9
      density_kg_m3: 7800.0
      damping_ratio: 0.05
      n_elements: 800
    n_cb: 20
    f_lp_hz: 800.0
    gain: 1.0
    enabled: true
    prewarp: false
excitation_generator:
  ros__parameters:
    kind: multisine
    f_min_hz: 1.0             # lines 0.1 Hz apart from 1 Hz to 1.5 kHz (beyond the loop's
    f_max_hz: 1500.0          #   gain crossover near 960 Hz: the margins are in the band)
    amplitude_v: 0.05         # 8 N peak
    period_s: 10.0
    seed: 0
plant_simulator:
  ros__parameters:
    measure_force: true       # the impedance head's force, on topic force
    force_noise_n: 0.002      # RMS noise of the force and acceleration sensors
    sensor_noise_m_s2: 0.05
    noise_seed: 1
