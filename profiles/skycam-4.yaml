# SkyCam-class cable camera: a 3.5 kg point mass on four 5 mm Dyneema cables from 40 m
# masts at the corners of a 120 × 80 m stadium field. The cables weigh about as much as the
# camera, so sag matters: `profile check` warns about it.
name: skycam-4
description: SkyCam-class 4-cable point mass over a 120x80 m field, 3.5 kg camera.
platform:
  motion_pattern: 3T
  mass_kg: 3.5
tension_limits_N: [10.0, 2500.0]
winch_defaults:
  drum_radius_m: 0.15
  groove_pitch_m: 0.006
  gear_ratio: 15.0
  motor_encoder_bits: 20
  drum_encoder_bits: 22
  level_wind_pitch_m: 0.006
  load_cell_range_N: 5000.0
  material: {kind: hmpe, diameter_m: 0.005, youngs_modulus_Pa: 50.0e9, density_kg_m3: 720.0,
             breaking_load_N: 24000.0}
  routing: [{wrap_angle_rad: 1.2, friction_coefficient: 0.02},
            {wrap_angle_rad: 1.57, friction_coefficient: 0.02}]
  limits: {velocity_m_s: 8.0, acceleration_m_s2: 4.0, jerk_m_s3: 20.0}
  monitors: {snag_margin_N: 50.0}
cables:
  - {name: sw, base_anchor_m: [-60.0, -40.0, 40.0], platform_anchor_m: [0.0, 0.0, 0.0]}
  - {name: se, base_anchor_m: [60.0, -40.0, 40.0], platform_anchor_m: [0.0, 0.0, 0.0]}
  - {name: ne, base_anchor_m: [60.0, 40.0, 40.0], platform_anchor_m: [0.0, 0.0, 0.0]}
  - {name: nw, base_anchor_m: [-60.0, 40.0, 40.0], platform_anchor_m: [0.0, 0.0, 0.0]}
can:
  cycle_rate_hz: 200
  buses: [{name: can0, url: "virtual:skycam0"}]
workspace:
  home_pose: [0.0, 0.0, 25.0]
  bounds_m: [[-50.0, 50.0], [-32.0, 32.0], [3.0, 35.0]]
