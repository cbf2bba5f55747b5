name: motor-encoder-jump
description: >
  The motor encoder jumps 2 rad at rest: the drive moves the cable by the jump — a real
  length step the drum encoder sees and the motor encoder does not (an encoder disagreement;
  a slip when the tension transient is large).
duration_s: 1.0
faults:
  - {kind: encoder_jump, cable: "#2", encoder: motor, jump_rad: 2.0, at_s: 0.2}
expect:
  detect:
    - {rule: encoder_disagreement, cable: "#2", within_ms: 60}
  reaction: fault
  allow: [slip]
