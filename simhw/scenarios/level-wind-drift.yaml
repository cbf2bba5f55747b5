name: level-wind-drift
description: A level-wind carriage drifts at 2 mm/s; layering once it is half a pitch off.
duration_s: 3.0
faults:
  - {kind: level_wind_drift, cable: "#3", rate_m_s: 0.002, at_s: 0.1}
expect:
  detect:
    - {rule: layering, cable: "#3", within_ms: 2500}
  reaction: fault
  max_deviation_m: 0.002
