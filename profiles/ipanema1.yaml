# IPAnema 1-class robot (Fraunhofer IPA, Pott et al. 2013): eight cables in a cuboid
# layout spanning a frame of about 4 × 3 × 2 m, a 0.24 × 0.36 × 0.2 m platform, 25 kg class
# (15 kg platform + 10 kg payload). Geometry rounded from the published dimensions; the
# platform's aspect differs from the frame's so that the platform has torque about z.
# CAN: four CAN FD buses (1 / 5 Mbit/s with bit-rate switch), two winches and their
# level-winds each, at 1 kHz: 12 frames take at most 655 µs of the 1000 µs period.
name: ipanema1
description: IPAnema 1-class 8-cable 6-DOF robot, 4x3x2 m frame, 25 kg class.
platform:
  motion_pattern: 3R3T
  mass_kg: 15.0
  com_m: [0.0, 0.0, -0.02]
  inertia_kg_m2: [0.25, 0.18, 0.3]
tension_limits_N: [30.0, 1500.0]
winch_defaults:
  drum_radius_m: 0.05
  groove_pitch_m: 0.005
  gear_ratio: 10.0
  motor_encoder_bits: 20
  drum_encoder_bits: 21
  level_wind_pitch_m: 0.005
  load_cell_range_N: 3000.0
  material: {kind: hmpe, diameter_m: 0.004, youngs_modulus_Pa: 45.0e9, density_kg_m3: 720.0,
             breaking_load_N: 15700.0, reference_temperature_C: 20.0, dE_dT_Pa_per_K: -0.2e9}
  routing: [{wrap_angle_rad: 1.57, friction_coefficient: 0.02}]
  limits: {velocity_m_s: 2.0, acceleration_m_s2: 10.0, jerk_m_s3: 200.0}
cables:
  - {name: w1, base_anchor_m: [-2.0, -1.5, 2.0], platform_anchor_m: [-0.12, -0.18, 0.1],
     can: {bus: fd0}}
  - {name: w2, base_anchor_m: [2.0, -1.5, 2.0], platform_anchor_m: [0.12, -0.18, 0.1],
     can: {bus: fd0}}
  - {name: w3, base_anchor_m: [2.0, 1.5, 2.0], platform_anchor_m: [0.12, 0.18, 0.1],
     can: {bus: fd1}}
  - {name: w4, base_anchor_m: [-2.0, 1.5, 2.0], platform_anchor_m: [-0.12, 0.18, 0.1],
     can: {bus: fd1}}
  - {name: w5, base_anchor_m: [-2.0, -1.5, 0.0], platform_anchor_m: [-0.12, -0.18, -0.1],
     can: {bus: fd2}}
  - {name: w6, base_anchor_m: [2.0, -1.5, 0.0], platform_anchor_m: [0.12, -0.18, -0.1],
     can: {bus: fd2}}
  - {name: w7, base_anchor_m: [2.0, 1.5, 0.0], platform_anchor_m: [0.12, 0.18, -0.1],
     can: {bus: fd3}}
  - {name: w8, base_anchor_m: [-2.0, 1.5, 0.0], platform_anchor_m: [-0.12, 0.18, -0.1],
     can: {bus: fd3}}
can:
  cycle_rate_hz: 1000
  buses:
    - {name: fd0, url: "virtual:ipanema-fd0", bitrate: 1000000, data_bitrate: 5000000}
    - {name: fd1, url: "virtual:ipanema-fd1", bitrate: 1000000, data_bitrate: 5000000}
    - {name: fd2, url: "virtual:ipanema-fd2", bitrate: 1000000, data_bitrate: 5000000}
    - {name: fd3, url: "virtual:ipanema-fd3", bitrate: 1000000, data_bitrate: 5000000}
workspace:
  home_pose: [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
  payload_kg: 10.0
  force_range_N: [20.0, 20.0, 20.0]
  moment_range_Nm: [2.0, 2.0, 2.0]
  bounds_m: [[-1.8, 1.8], [-1.3, 1.3], [0.2, 1.8]]
control:
  # the capstan band of the routing (e^{±μθ} ≈ ±3 %) is ~6 N at 200 N: pretension to ±15 N
  pretension_tolerance_N: 15.0
  tension_feedback: {gain_m_per_N_s: 1.0e-4, limit_m: 0.02}
  # in motion at the 0.5 m/s move limit the lowest cable dips ~7 N below its distribution
  # (tests/test_cycle_moves.py): 15 N headroom keeps it > 8 N above t_min
  tension_headroom_N: 15.0
