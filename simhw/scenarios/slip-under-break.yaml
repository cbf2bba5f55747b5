name: slip-under-break
description: >
  A cable breaks and the shock makes the next cable's capstan slip 10 mm a tick later.
  Both must be named, the slip as a fault of its own and not as a consequence.
min_redundancy: 1
duration_s: 1.5
start: {state: holding, toward: [0.1, -0.1, -0.1]}
faults:
  - {kind: cable_break, cable: "#1", at_s: 0.2}
  - {kind: slip, cable: "#2", amount_m: 0.01, at_s: 0.21}
expect:
  detect:
    - {rule: break, cable: "#1", within_ms: 30}
    - {rule: slip, cable: "#2", within_ms: 60}
  reaction: load_shed
  max_deviation_m: 0.1
by_profile:
  cogiro: {max_deviation_m: 0.3}
  skycam-4: {max_deviation_m: 3.0}
