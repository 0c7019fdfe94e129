# yaml-language-server: $schema=../mmdesign/spec.schema.json
name: three_tank
description: >-
  The three-tank benchmark (two pumps into tanks 1 and 2, Torricelli outflows 1 -> 3 -> 2 -> out,
  three level sensors), linearised at three operating points and discretised (ZOH, T = 5 s); levels h1,
  h2 tracked, a sensor fault per level sensor (issue 19: the first MIMO example, Python only so far).
sampling_time: 5.0
units: {u: ml/s, y: cm, time: s}
partial_models:
  - name: low
    A: [[0.909605883, 0.004216629756, 0.08604474068], [0.004216629758, 0.8308565995, 0.0822023369], [0.08604474068, 0.08220233685, 0.8277777721]]
    B: [[0.03095263405, 4.751894186e-05], [4.751894206e-05, 0.02961264714], [0.001466275749, 0.001422974109]]
    C: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    operating_point: {u: [20, 20], x: [13.68330236, 7.159347213, 10.42132479]}
    initial_state: [27.36660473, 14.31869442, 20.84264958]
  - name: middle
    A: [[0.9378149376, 0.001976577166, 0.06016755446], [0.001976577166, 0.8828274012, 0.05836639852], [0.06016755446, 0.05836639852, 0.8796239604]]
    B: [[0.03143607945, 2.197779421e-05], [2.197779421e-05, 0.03051472538], [0.001009137618, 0.0009891103527]]
    C: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    operating_point: {u: [30, 30], x: [30.78743031, 16.10853123, 23.44798077]}
    initial_state: [30.78743031, 16.10853123, 23.44798077]
  - name: high
    A: [[0.9526108381, 0.001140864723, 0.04622951941], [0.001140864715, 0.9076446952, 0.04512059869], [0.04622951941, 0.045120599, 0.9075221834]]
    B: [[0.03168562565, 1.26034344e-05], [1.260343431e-05, 0.03093766981], [0.0007691489984, 0.0007568984619]]
    C: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    operating_point: {u: [40, 35], x: [51.26540064, 25.16958005, 38.21749034]}
    initial_state: [28.14965842, 15.10174814, 21.62570327]
activation: {variable: u, centers: [[20, 20], [30, 30], [40, 35]], sigma: [6, 6]}
fault: {F: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}   # one additive fault per level sensor: q = 3
observer: {decay_rate: 0.008}
controller:
  tracked: [0, 1]                   # h1 and h2 have integrators; h3 is measured for the observer
  Q: {state: 1.0, integral: 0.001}
  R: 0.05
  u_min: 0.0
  u_max: 100.0
  u_initial: [30, 30]
supervisor: {hysteresis: 0.2, dwell: 5}
compensation: gated                 # per-sensor detectors (one CUSUM per fault estimate), isolation by bit
detector: {settle: 60}
scenarios:
  - name: tracking
    description: h1 and h2 to new levels, the middle, the high and the low zone
    steps: 900
    noise_std: 0.05
    reference: [[0, [30.79, 16.11]], [50, [40.0, 20.0], 100], [300, [48.0, 24.0], 100], [550, [16.0, 8.5], 150]]
  - name: fault_h1
    description: a +2 cm step on the h1 sensor at k = 300
    steps: 600
    noise_std: 0.05
    reference: [[0, [30.79, 16.11]], [50, [36.0, 19.0], 60]]
    fault: {shape: step, start: 300, magnitude: [2.0, 0, 0]}
  - name: fault_h2
    description: a +2 cm step on the h2 sensor at k = 300
    steps: 600
    noise_std: 0.05
    reference: [[0, [30.79, 16.11]], [50, [36.0, 19.0], 60]]
    fault: {shape: step, start: 300, magnitude: [0, 2.0, 0]}
  - name: fault_h3
    description: a -2 cm step on the h3 sensor at k = 300
    steps: 600
    noise_std: 0.05
    reference: [[0, [30.79, 16.11]], [50, [36.0, 19.0], 60]]
    fault: {shape: step, start: 300, magnitude: [0, 0, -2.0]}
