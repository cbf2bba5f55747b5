name: snag
description: >
  Something pulls the platform sideways with 1.5 times its weight (a snag on an obstacle):
  caught as a snag on the cable that takes it or, where the cable opposite goes slack
  before the others pass the snag threshold, as that slack; the robot stops.
duration_s: 1.5
start: {state: holding, toward: [0.0, 0.2, -0.2]}
faults:
  - {kind: snag, force_weights: [1.5, 0.0, 0.0], at_s: 0.2}
by_profile:
  # light platforms (5 kg, 3.5 kg): a pull of 1.5 weights slackens one 13-19 N cable and
  # moves the others less than twice that, which reads as a break; pull harder
  room-4x4x3:
    faults: [{kind: snag, force_weights: [3.0, 0.0, 0.0], at_s: 0.2}]
  skycam-4:
    faults: [{kind: snag, force_weights: [5.0, 0.0, 0.0], at_s: 0.2}]
expect:
  detect:  # a snag, or the slack of the cable opposite where it goes first
    - {rule: [snag, slack], within_ms: 100}
  reaction: fault
