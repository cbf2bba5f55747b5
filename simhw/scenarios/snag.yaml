name: snag
description: >
  Something pulls the platform sideways with 300 N (a snag on an obstacle): a snag on the
  cable that takes it, the move stops.
duration_s: 1.5
start: {state: holding, toward: [0.0, 0.3, 0.0]}
faults:
  - {kind: snag, force_N: [300.0, 0.0, 0.0], at_s: 0.2}
by_profile:
  cogiro:  # 8 stiff 8 mm cables share a pull: 300 N stays inside their tracking band
    faults: [{kind: snag, force_N: [900.0, 0.0, 0.0], at_s: 0.2}]
expect:
  detect:
    - {rule: snag, within_ms: 100}
  reaction: fault
  allow: [slack]  # the pull slackens the cables opposite before the snag is confirmed
