name: payload-undeclared
description: >
  A payload of three platform masses is hung on the held platform and nobody tells the
  gateway (`payload`): an external load it must not take for its own. Caught as a snag on
  the cable that takes most of it; the robot stops. Declared, the same payload raises
  nothing (tests/test_tour.py).
duration_s: 1.5
start: {state: holding, toward: [0.0, 0.0, 0.0]}
faults:
  - {kind: payload, platform_masses: 3.0, at_s: 0.2}
expect:
  detect:
    - {rule: [snag, over_tension], within_ms: 100}
  reaction: fault
