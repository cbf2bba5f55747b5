name: slip
description: A capstan slips 5 mm on one cable at rest; a slip fault, hold, mm reported.
duration_s: 1.0
start: {state: holding, toward: [-0.1, 0.1, 0.0]}
faults:
  - {kind: slip, cable: "#3", amount_m: 0.005, at_s: 0.2}
expect:
  detect:
    - {rule: slip, cable: "#3", within_ms: 60}
  reaction: fault
  max_deviation_m: 0.01
by_profile:
  skycam-4: {max_deviation_m: 0.03}  # 100 m cables: 5 mm of one moves the camera more
