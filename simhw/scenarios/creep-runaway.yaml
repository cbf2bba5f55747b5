name: creep-runaway
description: A runaway creep of 0.5 m/h on one cable, warned within the trend window.
slow: true
duration_s: 65.0
faults:
  - {kind: creep, cable: "#4", rate_m_per_h: 0.5, at_s: 0.1}
expect:
  detect:
    - {rule: creep, cable: "#4", within_ms: 62000}
  reaction: warn
  allow: [fk_residual]
