name: glass_plate_contact
description: Free-space flexion at 20 deg/s into a glass plate, then 300 N·mm (the paper's experiment)
duration_s: 3.0
period_us: 1000
mode: lockstep
seed: 1
controller:
  kind: hybrid
  gains: {kp_nmm_per_deg: 150, kd_nmm_s_per_deg: 5, kfi_per_sample: 0.1}
  contact: {torque_dof: flexion, threshold_nmm: 30, target_nmm: 300, ramp_s: 0.05}
reference:
  abduction: [{hold_deg: 0.0}]
  flexion: [{from_deg: 0.0, to_deg: 40.0, speed_deg_s: 20.0}]
plant:
  plate: {flexion_deg: 26.0, stiffness_nmm_per_deg: 500, damping_nmm_s_per_deg: 10}
expect:
  # Re-derived for the hand-like plant (issue 11): torque chain noise σ≈4.3 N·mm after its
  # 50 Hz low-pass and stick-slip hunting through the compliant transmission. The jump
  # includes K_d·Δθ̇ of the impact itself (the motor side stops within a cycle): 5.6-12 N·mm.
  # The overshoot was 23-31 % over seeds 1-20 with the 2-cycle DSP delay (16-21 % with 1).
  switch: {count: 1, time_s: [1.2, 1.45], max_jump_nmm: 20, settle_band_pct: 10, settle_time_s: 0.3, max_overshoot_pct: 35}
  tracking: {joint1_position_rmse_deg: 0.05, joint1_position_mae_deg: 0.08,
             joint2_torque_rmse_nmm: 12, joint2_torque_mae_nmm: 35, joint1_torque_variation_nmm: 45}
  timing: {p99_lateness_us: 250, max_lateness_us: 2000, max_missed_deadlines: 0}
  faults: []
