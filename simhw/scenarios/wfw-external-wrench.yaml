name: wfw-external-wrench
description: >
  A steady external pull that no tension distribution inside the limits can balance (a WFW
  violation by an external wrench). The cables that take it rise far above their
  distribution first: a snag, the robot stops; the infeasible distribution and the cables
  it slackens are its consequences.
duration_s: 1.5
faults:
  - {kind: snag, force_weights: [0.0, 0.0, -4.0], at_s: 0.2}
expect:
  detect:
    - {rule: snag, within_ms: 100}
  reaction: fault
  allow: [wfw_exit, slack, loadcell_disagrees]  # the drums are shock-loaded
