name: fault_bus_drop_commands
description: Two actuator commands lost on the way to the DSP while pressing 300 N·mm; the DSP also rejects the next one (skipped counter), flags E2E and the host rides through three unanswered cycles
duration_s: 2.5
period_us: 1000
mode: lockstep
seed: 10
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
  - {kind: bus_drop, at_s: 2.0, duration_s: 0.1, direction: to_dsp, messages: [ACTUATOR_CMD], count: 2}
expect:
  faults: [e2e]
  detections:
    - {name: stale_measurement, within_cycles: 1}
    - {name: dsp.e2e, within_cycles: 10}
  ride_through: {max_torque_error_nmm: 30, max_position_error_deg: 0.1}
