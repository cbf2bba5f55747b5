name: cable-break
description: >
  One cable breaks while the robot holds near home. The break monitor must name it within
  two ticks' worth of time; the cycle drops it and holds on the rest where they balance the
  platform (8 → 7), else stops under control. Redistribution transients on the others are
  its consequences.
for_each_cable: true
min_redundancy: 1
duration_s: 1.5
start: {state: holding, toward: [0.1, -0.1, -0.1]}
faults:
  - {kind: cable_break, cable: $cable, at_s: 0.2}
expect:
  detect:
    - {rule: break, cable: $cable, within_ms: 30}
  reaction: load_shed
  max_deviation_m: 0.1
by_profile:
  cogiro: {max_deviation_m: 0.3}  # suspended: a break the rest cannot hold swings it
  skycam-4: {max_deviation_m: 3.0}  # 3 of 4 cables 100 m long: the camera swings down
