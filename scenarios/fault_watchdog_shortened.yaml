name: fault_watchdog_shortened
description: The DSP's command watchdog is cut to 0.5 ms, shorter than the 1 ms cycle; it trips on the next command gap
duration_s: 1.5
period_us: 1000
mode: lockstep
seed: 33
controller:
  kind: hybrid
reference:
  abduction: [{hold_deg: 0.0}]
  flexion: [{from_deg: 10.0, to_deg: 40.0, speed_deg_s: 20.0}]
plant:
  plate: {enabled: false}
faults:
  - {kind: watchdog_shortened, at_s: 0.5, watchdog_ms: 0.5}
expect:
  faults: [watchdog]
  safe_stop_ms: 1
  detections: [{name: dsp.watchdog, within_cycles: 1}]
