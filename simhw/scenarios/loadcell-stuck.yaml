name: loadcell-stuck
description: >
  A load cell sticks as the robot sets off: its reading repeats to the count while its
  noise says it cannot, so it is swapped for the torque view within a few ticks, before its
  frozen value misleads the tension loop for the rest of the move.
duration_s: 4.0
start: {state: moving, toward: [-0.2, 0.2, -0.3]}
faults:
  - {kind: loadcell_stuck, cable: "#1", at_s: 0.1}
expect:
  detect:
    - {rule: loadcell_disagrees, cable: "#1", within_ms: 100}
  reaction: view_swapped
