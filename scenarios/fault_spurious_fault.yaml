name: fault_spurious_fault
description: A spurious internal fault in the DSP while pressing; motors off at once, the host stops
duration_s: 2.5
period_us: 1000
mode: lockstep
seed: 32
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
  - {kind: spurious_fault, at_s: 2.0, fault: internal}
expect:
  faults: [internal]
  safe_stop_ms: 1
  detections: [{name: dsp.internal, within_cycles: 1}]
