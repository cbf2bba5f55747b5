name: loadcell-dead
description: A load cell goes dead (reads 0) at rest; not a break, the torque view holds.
duration_s: 1.5
faults:
  - {kind: loadcell_dead, cable: "#4", at_s: 0.2}
expect:
  detect:
    - {rule: loadcell_disagrees, cable: "#4", within_ms: 100}
  reaction: view_swapped
  max_deviation_m: 0.002
