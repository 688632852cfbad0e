name: fault_bus_silence
description: The bus goes silent for 50 ms (bus-off as seen from the host) in free space; the host stops after 5 held cycles, the DSP watchdog disables the motors
duration_s: 1.5
period_us: 1000
mode: lockstep
seed: 19
controller:
  kind: hybrid
reference:
  abduction: [{hold_deg: 0.0}]
  flexion: [{from_deg: 10.0, to_deg: 40.0, speed_deg_s: 20.0}]
plant:
  plate: {enabled: false}
faults:
  - {kind: bus_silence, at_s: 0.5, duration_s: 0.05}
expect:
  faults: [watchdog]
  detections: [{name: stale_measurement, within_cycles: 1}]
  host_stop: true
