name: level-wind-stall
description: >
  A level-wind carriage stalls while its drum winds (a layering error: the cable piles up,
  the drum's radius grows); layering once it is half a pitch behind, the winding stops.
duration_s: 6.0
start: {state: moving, toward: [-0.2, -0.2, -0.3]}
faults:
  - {kind: level_wind_stall, cable: "#2", at_s: 0.05}
expect:
  detect:
    - {rule: layering, cable: "#2", within_ms: 5500}
  reaction: fault
  max_deviation_m: 0.01
