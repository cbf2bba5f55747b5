name: no-fault
description: Nothing is injected while the robot holds after a move; nothing may be said.
duration_s: 2.0
start: {state: holding, toward: [0.2, 0.2, -0.3], angles_rad: [0.0, 0.0, 0.01]}
expect:
  reaction: none
  max_deviation_m: 0.001
