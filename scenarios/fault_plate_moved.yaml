name: fault_plate_moved
description: The plate moves 1 deg away while the finger presses 300 N·mm; the finger loses the plate, catches up with it and hits it again (a transient of about 400 N·mm over the target) before the torque loop settles
duration_s: 2.5
period_us: 1000
mode: lockstep
seed: 42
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
  - {kind: plate_move, at_s: 2.0, by_deg: 1.0}
expect:
  ride_through: {max_torque_error_nmm: 600, max_position_error_deg: 0.1}
