name: thermal-drift
description: >
  The sun warms the cables from 20 to 40 °C while the robot holds after a move (HMPE loses
  ~0.6 %/K of modulus: −12 % here, −20 % between 0 and 40 °C). The cables stretch under the
  same tension; the tension loop compensates it. It is weather, not a fault: nothing may be
  said, and the platform must not sag more than the loop allows.
duration_s: 4.0
start: {state: holding, toward: [0.1, 0.1, -0.1]}
faults:
  - {kind: cable_temperature, temperature_C: 40.0, at_s: 0.2}
expect:
  reaction: none
  max_deviation_m: 0.003
by_profile:
  skycam-4: {max_deviation_m: 0.006}  # 100 m cables stretch 12 % more before the loop catches up
