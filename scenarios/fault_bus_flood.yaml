name: fault_bus_flood
description: Unknown id 0x001 at 12 kHz (about 4x the cyclic frame rate) to both nodes during the whole approach and contact; the loop keeps serving commands
duration_s: 3.0
period_us: 1000
mode: lockstep
seed: 18
controller:
  kind: hybrid
  gains: {kp_nmm_per_deg: 150, kd_nmm_s_per_deg: 5, kfi_per_sample: 0.1}
  contact: {torque_dof: flexion, threshold_nmm: 30, target_nmm: 300, ramp_s: 0.05}
reference:
  abduction: [{hold_deg: 0.0}]
  flexion: [{from_deg: 0.0, to_deg: 40.0, speed_deg_s: 20.0}]
plant:
  plate: {flexion_deg: 26.0, stiffness_nmm_per_deg: 500, damping_nmm_s_per_deg: 10}
faults:
  - {kind: bus_flood, at_s: 0.0, rate_hz: 12000, arbitration_id: 0x001}
expect:
  # the same bounds as glass_plate_contact: the flood changes nothing the controller sees
  switch: {count: 1, time_s: [1.2, 1.45], max_jump_nmm: 20, settle_band_pct: 10, settle_time_s: 0.3, max_overshoot_pct: 35}
  tracking: {joint1_position_rmse_deg: 0.05, joint1_position_mae_deg: 0.08,
             joint2_torque_rmse_nmm: 12, joint2_torque_mae_nmm: 35, joint1_torque_variation_nmm: 45}
  detections: [{name: unknown_id, within_cycles: 0}]
  ride_through: {}
