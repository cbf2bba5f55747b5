name: loadcell-drift
description: A load cell drifting at 40 N/s; swapped for the torque view once it disagrees.
duration_s: 3.0
faults:
  - {kind: loadcell_drift, cable: "#2", rate_N_per_s: 40.0, at_s: 0.2}
expect:
  detect:
    - {rule: loadcell_disagrees, cable: "#2", within_ms: 2000}
  reaction: view_swapped
  max_deviation_m: 0.002
