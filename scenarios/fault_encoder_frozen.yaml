name: fault_encoder_frozen
description: Actuator 2's encoder freezes in free space; the host sees it unchanged while the reference moves, holds and stops
duration_s: 1.5
period_us: 1000
mode: lockstep
seed: 22
controller:
  kind: hybrid
reference:
  abduction: [{hold_deg: 0.0}]
  flexion: [{from_deg: 10.0, to_deg: 40.0, speed_deg_s: 20.0}]
plant:
  plate: {enabled: false}
faults:
  - {kind: encoder_frozen, at_s: 0.5, actuator: 2}
expect:
  detections: [{name: encoder_frozen, within_cycles: 30}]
  host_stop: true
