name: creep-daily
description: >
  Creep at 5 mm/h on one cable at rest (a fibre cable's first days): warned with its rate
  once the trend window has seen it, the robot keeps holding.
slow: true
duration_s: 75.0
faults:
  - {kind: creep, cable: "#2", rate_m_per_h: 0.005, at_s: 0.1}
expect:
  detect:
    - {rule: creep, cable: "#2", within_ms: 70000}
  reaction: warn
  max_deviation_m: 0.001
