name: abduction_during_contact
description: Flexion presses 300 N·mm on the plate while abduction moves ±3 deg (tangential friction couples the joints)
duration_s: 4.0
period_us: 1000
mode: lockstep
seed: 3
controller:
  kind: hybrid
  contact: {torque_dof: flexion, threshold_nmm: 30, target_nmm: 300, ramp_s: 0.05}
reference:
  abduction:
    - {hold_deg: 0.0, duration_s: 2.0}
    - {sine_amplitude_deg: 3.0, sine_frequency_hz: 0.5, offset_deg: 0.0}
  flexion: [{from_deg: 20.0, to_deg: 40.0, speed_deg_s: 20.0}]
plant:
  plate: {flexion_deg: 26.0, stiffness_nmm_per_deg: 500, damping_nmm_s_per_deg: 10}
expect:
  switch: {count: 1, time_s: [0.25, 0.45], max_jump_nmm: 5, settle_time_s: 0.3, max_overshoot_pct: 10}
  tracking: {joint1_position_rmse_deg: 0.5, joint1_position_mae_deg: 1.0, joint2_torque_rmse_nmm: 20}
  faults: []
