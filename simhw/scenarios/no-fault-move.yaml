name: no-fault-move
description: A move across the workspace with nothing injected; nothing may be said.
duration_s: 6.0
start: {state: moving, toward: [0.4, -0.3, 0.25], angles_rad: [0.0, 0.0, 0.03]}
expect:
  reaction: none
