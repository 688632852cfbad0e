name: low_damping_plate
description: A lightly damped plate (D_e 2) at 40 deg/s; the finger bounces off and loses contact, which the bench must detect
duration_s: 2.5
period_us: 1000
mode: lockstep
seed: 6
controller:
  kind: hybrid
  contact: {torque_dof: flexion, threshold_nmm: 30, target_nmm: 300, ramp_s: 0.05}
reference:
  abduction: [{hold_deg: 0.0}]
  flexion: [{from_deg: 0.0, to_deg: 40.0, speed_deg_s: 40.0}]
plant:
  plate: {flexion_deg: 26.0, stiffness_nmm_per_deg: 500, damping_nmm_s_per_deg: 2}
expect:
  # Losing contact is this scenario's expected outcome: without this line the run fails.
  switch: {contact_lost: true}
  faults: []
