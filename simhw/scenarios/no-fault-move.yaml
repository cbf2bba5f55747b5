name: no-fault-move
description: A move across the workspace with nothing injected; nothing may be said.
duration_s: 6.0
start: {state: moving, toward: [0.2, -0.2, -0.3], angles_rad: [0.0, 0.0, 0.01]}
expect:
  reaction: none
