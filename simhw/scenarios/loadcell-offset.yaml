name: loadcell-offset
description: A 60 N offset on one load cell; the torque view replaces it, the robot holds.
duration_s: 1.5
faults:
  - {kind: loadcell_offset, cable: "#4", offset_N: 60.0, at_s: 0.2}
expect:
  detect:
    - {rule: loadcell_disagrees, cable: "#4", within_ms: 100}
  reaction: view_swapped
  max_deviation_m: 0.002
