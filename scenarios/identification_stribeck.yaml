name: identification_stribeck
description: "Identification: abduction ramps from rest at constant speeds from 0.1 to 2.5 deg/s, up then down, for the breakaway (static friction) and the friction-velocity (Stribeck) curve of both actuators"
# Abduction alone moves both actuators at the joint's speed (theta_a1 = theta1 - theta2,
# theta_a2 = theta1 + theta2), each in its own friction equation, without changing the gravity
# load. Each ramp starts from rest: the position loop's command then rises at Kp times the speed
# (tens of N·mm/s at 0.1-0.5 deg/s), a breakaway at a known low torque rate; four 0.1 deg/s
# creeps per direction repeat it. The constant-speed parts (0.25 to 2.5 deg/s, 0.5-5x a typical
# Stribeck velocity) give the friction-velocity curve where the actuator slides steadily. Free
# space, abduction 0 to 4.65 deg, flexion held at 30 deg: far inside the joint ranges, and the
# commands stay below 100 N·mm.
duration_s: 22.9
period_us: 1000
mode: lockstep
seed: 14
controller:
  kind: hybrid
  contact: {threshold_nmm: 1000}
reference:
  abduction:
    - {hold_deg: 0.0, duration_s: 0.5}
    - {to_deg: 0.10, speed_deg_s: 0.1, duration_s: 1.4}
    - {to_deg: 0.20, speed_deg_s: 0.1, duration_s: 1.4}
    - {to_deg: 0.30, speed_deg_s: 0.1, duration_s: 1.4}
    - {to_deg: 0.40, speed_deg_s: 0.1, duration_s: 1.4}
    - {to_deg: 0.65, speed_deg_s: 0.25, duration_s: 1.4}
    - {to_deg: 1.15, speed_deg_s: 0.5, duration_s: 1.4}
    - {to_deg: 2.15, speed_deg_s: 1.0, duration_s: 1.4}
    - {to_deg: 4.65, speed_deg_s: 2.5, duration_s: 1.4}
    - {to_deg: 4.55, speed_deg_s: 0.1, duration_s: 1.4}
    - {to_deg: 4.45, speed_deg_s: 0.1, duration_s: 1.4}
    - {to_deg: 4.35, speed_deg_s: 0.1, duration_s: 1.4}
    - {to_deg: 4.25, speed_deg_s: 0.1, duration_s: 1.4}
    - {to_deg: 4.00, speed_deg_s: 0.25, duration_s: 1.4}
    - {to_deg: 3.50, speed_deg_s: 0.5, duration_s: 1.4}
    - {to_deg: 2.50, speed_deg_s: 1.0, duration_s: 1.4}
    - {to_deg: 0.00, speed_deg_s: 2.5}
  flexion: [{hold_deg: 30.0}]
plant:
  plate: {enabled: false}
expect:
  switch: {count: 0}
  faults: []
