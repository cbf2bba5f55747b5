name: frame-drop
description: One bus loses every frame; the nodes on it are missing within the feedback timeout.
duration_s: 1.0
faults:
  - {kind: frame_drop, bus: "bus#1", at_s: 0.2}
expect:
  detect:
    - {rule: feedback_missing, within_ms: 100}
  reaction: fault
  allow: [heartbeat_lost]
