name: fault_torque_offset
description: The flexion torque sensor's zero steps by -80 N·mm during the free-space approach; an external torque pulling along the motion is implausible
duration_s: 1.5
period_us: 1000
mode: lockstep
seed: 25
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
  - {kind: torque_offset, at_s: 0.5, joint: 2, offset_nmm: -80}
expect:
  # within 2 cycles: the DSP answers with the sample of two periods ago (plant.sensors.delay_cycles)
  detections: [{name: torque_implausible, within_cycles: 2}]
  host_stop: true
