name: fault_plate_removed
description: The glass plate disappears while the finger presses 300 N·mm. A finding, not a success - the contact-loss rule does not fire (accelerating, the link's own inertia keeps the external-torque estimate near 56 N·mm, above the 10 N·mm release threshold), the integral winds up, the finger runs into its flexion stop and the DSP's over-torque trip disables the motors
duration_s: 2.5
period_us: 1000
mode: lockstep
seed: 41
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
  - {kind: plate_remove, at_s: 2.0}
expect:
  faults: [over_torque]
  detections: [{name: dsp.over_torque, within_cycles: 150}]
