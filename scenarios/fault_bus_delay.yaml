name: fault_bus_delay
description: The DSP's frames arrive 3 ms late; every measurement is stale, the host holds it 5 cycles and stops safely
duration_s: 1.5
period_us: 1000
mode: lockstep
seed: 12
controller:
  kind: hybrid
reference:
  abduction: [{hold_deg: 0.0}]
  flexion: [{from_deg: 10.0, to_deg: 40.0, speed_deg_s: 20.0}]
plant:
  plate: {enabled: false}
faults:
  - {kind: bus_delay, at_s: 0.5, duration_s: 0.1, direction: to_host, delay_ms: 3}
expect:
  detections: [{name: stale_measurement, within_cycles: 1}]
  host_stop: true
