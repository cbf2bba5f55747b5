name: node-silent
description: A winch node falls silent (no PDOs, no heartbeat); found within the feedback timeout.
duration_s: 1.0
faults:
  - {kind: node_silent, axis: "#3", at_s: 0.2}
expect:
  detect:
    - {rule: feedback_missing, within_ms: 100}
  reaction: fault
  allow: [heartbeat_lost]
