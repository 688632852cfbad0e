name: fault_dsp_reset
description: The DSP resets (back to BOOT, motors off) during free-space motion; its status restarts the alive counter (rejected), its commands go unanswered; the host holds 5 cycles and stops
duration_s: 1.5
period_us: 1000
mode: lockstep
seed: 31
controller:
  kind: hybrid
reference:
  abduction: [{hold_deg: 0.0}]
  flexion: [{from_deg: 10.0, to_deg: 40.0, speed_deg_s: 20.0}]
plant:
  plate: {enabled: false}
faults:
  - {kind: dsp_reset, at_s: 0.8}
expect:
  detections: [{name: stale_measurement, within_cycles: 1}]
  host_stop: true
