name: break-and-dead-loadcell
description: >
  Two faults at once: a cable breaks and, 50 ms later, another cable's load cell dies. The
  break is found, and the dead cell is found as a sensor fault, not hidden as a consequence
  and not taken for a second break.
min_redundancy: 1
duration_s: 1.5
start: {state: holding, toward: [0.1, -0.1, -0.1]}
faults:
  - {kind: cable_break, cable: "#1", at_s: 0.2}
  - {kind: loadcell_dead, cable: "#3", at_s: 0.25}
expect:
  detect:
    - {rule: break, cable: "#1", within_ms: 30}
    - {rule: loadcell_disagrees, cable: "#3", within_ms: 150}
  reaction: load_shed
  max_deviation_m: 0.1
by_profile:
  cogiro: {max_deviation_m: 0.3}
  skycam-4: {max_deviation_m: 3.0}
