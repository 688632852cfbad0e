name: fault_bus_wrong_dlc
description: Three torque frames with 6 instead of 8 bytes while pressing; rejected by length
duration_s: 2.5
period_us: 1000
mode: lockstep
seed: 17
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
  - {kind: bus_wrong_dlc, at_s: 1.8, duration_s: 0.1, messages: [JOINT_TORQUES], dlc: 6, count: 3}
expect:
  detections: [{name: e2e_dlc, within_cycles: 0}]
  ride_through: {max_torque_error_nmm: 30, max_position_error_deg: 0.1}
