name: identification_contact
description: "Identification: a slow approach until the plate is found (anywhere from 15 to 60 deg of flexion), a slow torque ramp and a hold at 200 N·mm, for the plate's position and stiffness, then abduction moving under that load, for the load-dependent friction"
# The plate's position is not known before it is identified: flexion approaches from 15 to 60 deg
# (8 deg/s, gentle on a real hand) and the hybrid controller switches to torque control wherever
# the plate is, as it does in any contact run; after the switch the flexion reference no longer
# matters. Abduction holds until the approach has certainly ended (6 s) and only then moves under
# the load. A low integral gain and a 1 s ramp of the desired torque keep the torque loop far from
# its stability limit on an unidentified plate; the ramp sweeps the penetration, which is what
# makes the contact stiffness identifiable.
duration_s: 17.0
period_us: 1000
mode: lockstep
seed: 13
controller:
  kind: hybrid
  gains: {kfi_per_sample: 0.05}
  contact:
    torque_dof: flexion
    threshold_nmm: 30
    target_nmm: 200
    ramp_s: 1.0
    then:
      # A hold for the static series stiffness, then a small torque chirp against the plate
      # for its damping and its stiffness apart from the transmission's.
      - {offset_nmm: 0.0, duration_s: 1.0}
      - {chirp_amplitude_nmm: 50.0, chirp_from_hz: 1.0, chirp_to_hz: 40.0, duration_s: 6.0}
reference:
  abduction:
    - {hold_deg: 0.0, duration_s: 14.0}
    # Sliding under load, for the load-dependent friction: abduction moves while flexion presses.
    - {sine_amplitude_deg: 3.0, sine_frequency_hz: 0.5, duration_s: 3.0}
  flexion: [{from_deg: 15.0, to_deg: 60.0, speed_deg_s: 8.0}]
plant:
  plate: {flexion_deg: 26.0}
expect:
  switch: {count: 1}
  faults: []
