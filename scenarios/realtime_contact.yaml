name: realtime_contact
description: The paper's glass-plate experiment in real time, judged against the concurrent reference floor
duration_s: 3.0
period_us: 1000
mode: realtime
seed: 1
controller:
  kind: hybrid
  gains: {kp_nmm_per_deg: 150, kd_nmm_s_per_deg: 5, kfi_per_sample: 0.1}
  contact: {torque_dof: flexion, threshold_nmm: 30, target_nmm: 300, ramp_s: 0.05}
reference:
  abduction: [{hold_deg: 0.0}]
  flexion: [{from_deg: 0.0, to_deg: 40.0, speed_deg_s: 20.0}]
plant:
  plate: {flexion_deg: 26.0, stiffness_nmm_per_deg: 500, damping_nmm_s_per_deg: 10}
dsp:
  # above this shared VM's own pauses (cyclictest max 22-41 ms), so a stall of the machine
  # is judged by the timing checks against the floor, not as a DSP fault
  watchdog_ms: 60
host:
  max_missing_cycles: 60  # as long as the watchdog: the host holds, then stops safely
  # --rt try|require turns this on: SCHED_FIFO 80 for the loop (last CPU) and the DSP (another)
  realtime: {request: off, policy: fifo, priority: 80, mlock: true}
expect:
  # glass_plate_contact's experiment in real time. The switch's jump and overshoot are
  # judged there, in lock-step, where they are repeatable: over 25 real-time runs here
  # (--rt try, 2026-12-21) the jump spread 0.3-90 N·mm (5 runs above 25; three of those
  # with the host stalled 0.8-1.6 ms just before the contact) and the overshoot 26-38 %,
  # where a switch with no torque ramp gives 38 N·mm and 45 % in lock-step: in real time
  # they do not tell a bumpless switch from one that is not. Settling into the 10 % band
  # took 0.10-0.39 s over 37 real-time runs (0.08-0.21 s in lock-step, seeds 1-20).
  switch: {count: 1, time_s: [1.2, 1.45], settle_band_pct: 10, settle_time_s: 0.5}
  # relative to a bare sleep loop that runs beside the bench with the same policy: a loaded
  # machine moves both; only jitter of the bench's own fails these
  timing: {p99_lateness_vs_floor: 1.5, max_lateness_vs_floor: 3.0, floor_resolution_us: 50}
  faults: []
