name: motor-encoder-stuck
description: >
  The motor encoder sticks during a move: the drive's loop runs away on a frozen reading,
  the drum encoder sees the cable move that the motor does not report.
duration_s: 3.0
start: {state: moving, toward: [0.2, -0.2, -0.2]}
faults:
  - {kind: encoder_stuck, cable: "#2", encoder: motor, at_s: 0.1}
expect:
  detect:
    - {rule: encoder_disagreement, cable: "#2", within_ms: 2500}
  reaction: fault
