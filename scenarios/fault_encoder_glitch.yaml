name: fault_encoder_glitch
description: Actuator 1's encoder jumps 500 counts (0.5 deg) for one cycle in free space; the host rejects the reading and rides through
duration_s: 1.5
period_us: 1000
mode: lockstep
seed: 21
controller:
  kind: hybrid
reference:
  abduction: [{hold_deg: 0.0}]
  flexion: [{from_deg: 10.0, to_deg: 40.0, speed_deg_s: 20.0}]
plant:
  plate: {enabled: false}
faults:
  - {kind: encoder_glitch, at_cycle: 500, duration_s: 0.001, counts: 500, actuator: 1}
expect:
  # within 2 cycles: the DSP answers with the sample of two periods ago (plant.sensors.delay_cycles)
  detections: [{name: encoder_jump, within_cycles: 2}]
  # Re-derived for the hand-like plant (issue 11): its viscous friction alone lags the
  # 20 deg/s flexion ramp by ≈0.45°, so the bound sits above that lag.
  ride_through: {max_position_error_deg: 0.8}
