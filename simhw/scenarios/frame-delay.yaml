name: frame-delay
description: >
  One bus delivers every frame 3 ms late for half a second (a slow link, not a dead drive):
  the drives' extrapolation and the feedback timeout ride it out, nothing is said.
duration_s: 1.5
faults:
  - {kind: frame_delay, bus: "bus#1", delay_s: 0.003, at_s: 0.2, duration_s: 0.5}
expect:
  reaction: none
  max_deviation_m: 0.002
