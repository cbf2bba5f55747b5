# CoGiRo-class suspended robot (LIRMM / Tecnalia, Gouttefarde et al. 2015): eight cables
# from four pairs of anchors at the top corners of a 15 × 11 × 6 m frame to a 1 m cube,
# crossed so that gravity's moments balance; about 90 kg moving mass. Base anchors after
# the published frame (Lamaury & Gouttefarde 2013), rounded. Which cube corner each cable
# takes was chosen among all 8! assignments: no two cables within 18 mm (their radii +
# workspace.cable_clearance_m) at home or over the central workspace, a tension margin at
# home above 150 N, then the least sag of the platform to its rest on the seven cables
# left after any one breaks (≤ 20 mm, static, lengths held). It is the assignment before
# with each pair's two corners passed on to the next pair (c1, c2 take what c3, c4 had ...
# c7, c8 what c1, c2 had): that one ran c1 and c8 0.05 mm apart at home (152 N of margin,
# now 241 N), and 2 of 3 accepted targets had two cables touching.
name: cogiro
description: CoGiRo-class suspended 8-cable 6-DOF robot, 15x11x6 m, ~90 kg.
platform:
  motion_pattern: 3R3T
  mass_kg: 90.0
  com_m: [0.0, 0.0, 0.0]
  inertia_kg_m2: [15.0, 15.0, 15.0]
tension_limits_N: [20.0, 3000.0]
winch_defaults:
  drum_radius_m: 0.1
  groove_pitch_m: 0.0085
  gear_ratio: 20.0
  motor_encoder_bits: 20
  drum_encoder_bits: 22
  level_wind_pitch_m: 0.0085
  load_cell_range_N: 5000.0
  material: {kind: hmpe, diameter_m: 0.008, youngs_modulus_Pa: 40.0e9, density_kg_m3: 720.0,
             breaking_load_N: 52000.0}
  routing: [{wrap_angle_rad: 1.57, friction_coefficient: 0.02},
            {wrap_angle_rad: 0.8, friction_coefficient: 0.02}]
  limits: {velocity_m_s: 1.5, acceleration_m_s2: 3.0, jerk_m_s3: 30.0}
cables:
  - {name: c1, base_anchor_m: [-7.175, -5.244, 5.462], platform_anchor_m: [0.5, -0.5, -0.5]}
  - {name: c2, base_anchor_m: [-7.316, -5.112, 5.463], platform_anchor_m: [-0.5, 0.5, 0.5]}
  - {name: c3, base_anchor_m: [-7.315, 5.123, 5.478], platform_anchor_m: [0.5, 0.5, 0.5]}
  - {name: c4, base_anchor_m: [-7.174, 5.247, 5.472], platform_anchor_m: [-0.5, -0.5, -0.5]}
  - {name: c5, base_anchor_m: [7.182, 5.275, 5.476], platform_anchor_m: [0.5, 0.5, -0.5],
     can: {bus: can1}}
  - {name: c6, base_anchor_m: [7.323, 5.141, 5.481], platform_anchor_m: [-0.5, -0.5, 0.5],
     can: {bus: can1}}
  - {name: c7, base_anchor_m: [7.305, -5.099, 5.467], platform_anchor_m: [0.5, -0.5, 0.5],
     can: {bus: can1}}
  - {name: c8, base_anchor_m: [7.163, -5.228, 5.453], platform_anchor_m: [-0.5, 0.5, -0.5],
     can: {bus: can1}}
can:
  cycle_rate_hz: 200
  buses:
    - {name: can0, url: "virtual:cogiro0"}
    - {name: can1, url: "virtual:cogiro1"}
workspace:
  home_pose: [0.0, 0.0, 2.0, 0.0, 0.0, 0.0]
  bounds_m: [[-5.0, 5.0], [-3.5, 3.5], [0.8, 4.0]]
  # cables touch from ±0.76 rad about x and z (±1.05 about y) at home: the default angle
  # bounds (±0.5 rad) stay inside, and the clearance check refuses what comes nearer
control:
  # ±3 mm of anchor error on these ~200 kN/m cables is ±600 N off plan: the tension loop
  # pays each cable out or in by up to 2 cm (time constant ~ 1/(gain·k) ≈ 50 ms)
  tension_feedback: {gain_m_per_N_s: 1.0e-4, limit_m: 0.02}
  # the capstan band of the routing (e^{±μθ}, μθ = 0.047) is ±5 %: ±25 N at 500 N
  pretension_tolerance_N: 30.0
  tension_headroom_N: 15.0
commissioning:
  # a 15 m frame whose anchors all sit at the top: the lengths' curvature (≈ Δ²/2L) tells
  # the pose from the offsets. ±3 cm excursions fix the pose to only ~1.3 mm (σ of the
  # homing fit); ±10 cm / ±0.05 rad to 0.35–1.23 mm, ±15 cm to 0.20–0.90 mm (20 seeds)
  excursion_m: 0.15
  excursion_rad: 0.05
