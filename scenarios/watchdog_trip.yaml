name: watchdog_trip
description: The host stalls for 50 ms during free-space motion; the DSP watchdog must disable the motors within its 10 ms
duration_s: 2.0
period_us: 1000
mode: lockstep
seed: 7
controller:
  kind: hybrid
reference:
  abduction: [{hold_deg: 0.0}]
  flexion: [{from_deg: 10.0, to_deg: 30.0, speed_deg_s: 20.0}]
plant:
  plate: {enabled: false}
dsp: {watchdog_ms: 10}
faults:
  - {kind: host_stall, at_s: 0.5, duration_s: 0.05}
expect:
  faults: [watchdog]
  safe_stop_ms: 12
