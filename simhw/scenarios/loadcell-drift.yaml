name: loadcell-drift
description: A load cell drifting at 40 N/s; swapped for the torque view once it disagrees.
duration_s: 3.0
faults:
  - {kind: loadcell_drift, cable: "#2", rate_N_per_s: 40.0, at_s: 0.2}
expect:
  detect:
    - {rule: loadcell_disagrees, cable: "#2", within_ms: 2000}
  reaction: view_swapped
  # CoGiRo's torque view disagrees after 1.24–1.37 s (50–55 N of drift), and its platform
  # follows the drifting cell by 1.6–2.2 mm until then (seeds 1–4; IPAnema 1.5–1.7 mm)
  max_deviation_m: 0.0025
