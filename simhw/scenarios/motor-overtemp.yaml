name: motor-overtemp
description: A winch motor overheats (130 °C); its drive faults with EMCY 0x4310.
duration_s: 1.0
faults:
  - {kind: motor_overtemp, cable: "#4", at_s: 0.2}
expect:
  detect:
    - {rule: emcy, cable: "#4", within_ms: 50}
  reaction: fault
  allow: [drive_fault]
