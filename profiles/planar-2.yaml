# Example A of the seed: a 1 kg point mass hanging from two ceiling anchors in a vertical
# plane. Hand-solvable statics: at (0, 0) both cables carry 9.81/√2 = 6.94 N.
name: planar-2
description: Planar 2-cable point mass (seed example A), 5 N tension floor.
platform:
  motion_pattern: 2T
  mass_kg: 1.0
tension_limits_N: [5.0, 100.0]
winch_defaults:
  drum_radius_m: 0.02
  groove_pitch_m: 0.002
  gear_ratio: 5.0
  level_wind_pitch_m: 0.002
  load_cell_range_N: 200.0
  material: {kind: hmpe, diameter_m: 0.001, youngs_modulus_Pa: 50.0e9, density_kg_m3: 720.0,
             breaking_load_N: 1000.0}
  limits: {velocity_m_s: 0.5, acceleration_m_s2: 2.0, jerk_m_s3: 20.0}
cables:
  - {name: left, base_anchor_m: [-1.0, 1.0], platform_anchor_m: [0.0, 0.0]}
  - {name: right, base_anchor_m: [1.0, 1.0], platform_anchor_m: [0.0, 0.0]}
can:
  cycle_rate_hz: 250
  buses: [{name: can0, url: "virtual:can0"}]
workspace:
  home_pose: [0.0, 0.0]
  bounds_m: [[-0.9, 0.9], [-1.0, 0.8]]
