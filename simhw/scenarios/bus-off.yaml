name: bus-off
description: One bus goes bus-off; a fault of the bus and the nodes on it.
duration_s: 1.0
faults:
  - {kind: bus_off, bus: "bus#1", at_s: 0.2}
expect:
  detect:
    - {rule: bus_off, within_ms: 50}
  reaction: fault
  allow: [feedback_missing, heartbeat_lost]
