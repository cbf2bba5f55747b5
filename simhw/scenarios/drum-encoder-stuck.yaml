name: drum-encoder-stuck
description: The drum encoder sticks during a move; an encoder fault, not a slip.
duration_s: 3.0
start: {state: moving, toward: [-0.2, 0.2, -0.3]}
faults:
  - {kind: encoder_stuck, cable: "#3", encoder: drum, at_s: 0.1}
expect:
  detect:
    - {rule: encoder_disagreement, cable: "#3", within_ms: 2500}
  reaction: fault
  max_deviation_m: 0.01
