# Example B of the seed: a 4 × 4 × 3 m room with eight cables in the cuboid layout (each
# frame corner to the matching corner of a 0.3 × 0.2 × 0.2 m platform), 5 kg platform and up to 10 kg payload,
# tensions kept in 10–300 N.
name: room-4x4x3
description: Cuboid 8-cable robot in a 4x4x3 m room (seed example B).
platform:
  motion_pattern: 3R3T
  mass_kg: 5.0
  com_m: [0.0, 0.0, 0.0]
  inertia_kg_m2: [0.05, 0.05, 0.08]
tension_limits_N: [10.0, 300.0]
winch_defaults:
  drum_radius_m: 0.04
  groove_pitch_m: 0.004
  gear_ratio: 8.0
  motor_encoder_bits: 20
  drum_encoder_bits: 20
  level_wind_pitch_m: 0.004
  load_cell_range_N: 500.0
  material: {kind: hmpe, diameter_m: 0.003, youngs_modulus_Pa: 45.0e9, density_kg_m3: 720.0,
             breaking_load_N: 8000.0}
  routing: [{wrap_angle_rad: 1.57, friction_coefficient: 0.02}]
  limits: {velocity_m_s: 1.0, acceleration_m_s2: 4.0, jerk_m_s3: 50.0}
cables:
  - {name: c1, base_anchor_m: [-2.0, -2.0, 3.0], platform_anchor_m: [-0.15, -0.1, 0.1]}
  - {name: c2, base_anchor_m: [2.0, -2.0, 3.0], platform_anchor_m: [0.15, -0.1, 0.1]}
  - {name: c3, base_anchor_m: [2.0, 2.0, 3.0], platform_anchor_m: [0.15, 0.1, 0.1]}
  - {name: c4, base_anchor_m: [-2.0, 2.0, 3.0], platform_anchor_m: [-0.15, 0.1, 0.1]}
  - {name: c5, base_anchor_m: [-2.0, -2.0, 0.0], platform_anchor_m: [-0.15, -0.1, -0.1], can: {bus: can1}}
  - {name: c6, base_anchor_m: [2.0, -2.0, 0.0], platform_anchor_m: [0.15, -0.1, -0.1], can: {bus: can1}}
  - {name: c7, base_anchor_m: [2.0, 2.0, 0.0], platform_anchor_m: [0.15, 0.1, -0.1], can: {bus: can1}}
  - {name: c8, base_anchor_m: [-2.0, 2.0, 0.0], platform_anchor_m: [-0.15, 0.1, -0.1], can: {bus: can1}}
can:
  cycle_rate_hz: 200
  buses:
    - {name: can0, url: "virtual:room0"}
    - {name: can1, url: "virtual:room1"}
workspace:
  home_pose: [0.0, 0.0, 1.5, 0.0, 0.0, 0.0]
  payload_kg: 10.0
  bounds_m: [[-1.8, 1.8], [-1.8, 1.8], [0.2, 2.8]]
control:
  # cm-level anchor errors make MN/m-class cables pull 100s of N off plan: the tension loop
  # pays each cable out or in by up to 2 cm (time constant ~ 1/(gain·k) ≈ 40 ms)
  tension_feedback: {gain_m_per_N_s: 2.0e-4, limit_m: 0.02}
