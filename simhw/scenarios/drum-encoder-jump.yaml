name: drum-encoder-jump
description: The drum encoder jumps 0.5 rad at rest; an encoder fault, no tension transient.
duration_s: 1.0
faults:
  - {kind: encoder_jump, cable: "#3", encoder: drum, jump_rad: 0.5, at_s: 0.2}
expect:
  detect:
    - {rule: encoder_disagreement, cable: "#3", within_ms: 30}
  reaction: fault
  max_deviation_m: 0.002
