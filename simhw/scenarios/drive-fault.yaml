name: drive-fault
description: A winch drive faults (EMCY 0x5000) while holding.
duration_s: 1.0
faults:
  - {kind: drive_fault, axis: "#2", at_s: 0.2}
expect:
  detect:
    - {rule: emcy, cable: "#2", within_ms: 50}
  reaction: fault
  allow: [drive_fault]
