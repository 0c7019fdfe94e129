# yaml-language-server: $schema=../mmdesign/spec.schema.json
# mmdesign: written by `mmdesign linearize three_tank_plant.yaml`; every section but partial_models and name is the source's.
# mmdesign: Source sha256 ce7a1b21bc5af79a; each model at its operating point (no offset dropped).
# The three-tank benchmark from first principles (issue 19): its plant: section is the nonlinear model (two
# inputs, three outputs), its partial_models the Jacobian linearisation of that section at the activation
# centers, written by
#   mmdesign linearize specs/three_tank_plant.yaml --out specs/three_tank_plant.yaml
# (idempotent: only partial_models and the header change; tests/test_mimo_plant.py checks they are current).
#
# Units: levels in cm, flows in ml/s (cm^3/s), time in s. Tanks of section A = 154 cm^2 connected in series
# 1 -> 3 -> 2 -> out by pipes of section S_n = 0.5 cm^2 with outflow coefficients az_13, az_32, az_20
# (Torricelli: q = az S_n sgn(dh) sqrt(2 g |dh|)); pump 1 fills tank 1, pump 2 fills tank 2.
name: three_tank_plant
description: >-
  The three-tank benchmark as a nonlinear plant (Torricelli outflows 1 -> 3 -> 2 -> out, two pumps into tanks 1
  and 2, three level sensors), its multimodel linearised at three operating points (ZOH, T = 5 s); levels h1, h2
  tracked, a sensor fault per level sensor, a leak in tank 1 (issue 19)
sampling_time: 5.0
units: {u: ml/s, y: cm, time: s}
plant:
  description: three tanks in series; states the levels in cm, inputs the two pump flows in ml/s
  parameters:
    A_t: 154.0              # cm^2, tank section
    S_n: 0.5                # cm^2, pipe section
    g: 981.0                # cm/s^2
    az_13: 0.5              # outflow coefficient, tank 1 to tank 3
    az_32: 0.5              # tank 3 to tank 2
    az_20: 0.675            # tank 2 to the outlet
    dh_min: 1.0e-6          # cm: below, the Torricelli law is continued linearly (its slope is infinite at 0)
  uncertainty:              # what the calibration and the campaign draw: uniform [low, high], +-5 %
    az_13: [0.475, 0.525]
    az_32: [0.475, 0.525]
    az_20: [0.64125, 0.70875]
  input: [Q1, Q2]           # ml/s, pump 1 into tank 1, pump 2 into tank 2, in [0, 100]
  states:                   # initial values: at rest under Q1 = Q2 = 30 ml/s (u_initial)
    h1: 30.78743031
    h2: 16.10853123
    h3: 23.44798077
  definitions:              # ml/s, q = az S_n sgn(dh) sqrt(2 g |dh|)
    q13: az_13*S_n*(h1 - h3)*sqrt(2*g/fmax(fabs(h1 - h3), dh_min))
    q32: az_32*S_n*(h3 - h2)*sqrt(2*g/fmax(fabs(h3 - h2), dh_min))
    q20: az_20*S_n*h2*sqrt(2*g/fmax(fabs(h2), dh_min))
  derivatives:              # cm/s
    h1: (Q1 - q13)/A_t
    h2: (Q2 + q32 - q20)/A_t
    h3: (q13 - q32)/A_t
  output: [h1, h2, h3]      # the three level sensors
  integrator: {method: rk, steps: 4}
partial_models:   # Jacobian linearisation at the centers, ZOH, operating points
  # partial model 0 at u = [20, 20]: eigenvalues [0.981456, 0.860776, 0.726009], at its operating point
  - A: [[0.9096058829479177, 0.004216629758032774, 0.08604474071648555], [0.004216629758032773, 0.8308565996268233, 0.08220233684947818], [0.08604474071648555, 0.0822023368494782, 0.8277777719894649]]
    B: [[0.03095263401240042, 4.751894200562247e-05], [4.751894200562244e-05, 0.029612647216189097], [0.0014662757487242369, 0.0014229741128216136]]
    C: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    operating_point: {u: [20.0, 20.0], x: [13.683302360766776, 7.159347212958417, 10.421324786862595], y: [13.683302360766776, 7.159347212958417, 10.421324786862595]}
  # partial model 1 at u = [30, 30]: eigenvalues [0.987599, 0.904885, 0.807783], at its operating point
  - A: [[0.9378149376843851, 0.0019765771632666122, 0.060167554429654074], [0.0019765771632666127, 0.8828274011206854, 0.0583663984896274], [0.06016755442965407, 0.0583663984896274, 0.8796239604179976]]
    B: [[0.0314360794218126, 2.1977794158401417e-05], [2.1977794158401424e-05, 0.030514725349438995], [0.0010091376160344015, 0.0009891103511075585]]
    C: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    operating_point: {u: [30.0, 30.0], x: [30.787430311670015, 16.10853122912754, 23.447980770398775], y: [30.787430311670015, 16.10853122912754, 23.447980770398775]}
  # partial model 2 at u = [40, 35]: eigenvalues [0.990342, 0.926237, 0.851199], at its operating point
  - A: [[0.9526108380139773, 0.0011408647239833313, 0.04622951948383301], [0.0011408647239833313, 0.9076446953013639, 0.045120598972121236], [0.04622951948383301, 0.045120598972121236, 0.9075221832541276]]
    B: [[0.03168562573052503, 1.2603434443803102e-05], [1.2603434443803106e-05, 0.030937669885877046], [0.0007691490016215753, 0.0007568984633421989]]
    C: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    operating_point: {u: [40.0, 35.0], x: [51.26540063678994, 25.169580045556927, 38.21749034117343], y: [51.26540063678994, 25.169580045556927, 38.21749034117343]}
activation: {variable: u, centers: [[20, 20], [30, 30], [40, 35]], sigma: [6, 6]}
# mmdesign identify specs/three_tank_plant.yaml --excite (make specs/three_tank_identified.yaml): the
# models at operating points, started from the linearised ones above; the pumps excited about the centers for
# 2400 samples (3.3 h), each level held 20-80 samples, 0.05 cm noise on the levels
identification:
  offsets: true
  initial: spec
  excite: {steps: 2400, hold: [20, 80], noise_std: 0.05, seed: 1}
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
# calibrated on fault-free runs against the plant: section, its 8 corners and 4 plants drawn from its uncertainty
detector: {settle: 60, plants: 4, confirm: 6}   # confirm: the isolation gate (docs/method.md, "Leak isolation")
scenarios:
  - name: fault_h1
    description: a +2 cm step on the h1 sensor at k = 300 (the levels held at 36 and 19 cm)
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
  - name: leak_t1
    description: a leak of 5 ml/s out of tank 1 from k = 300 (a process fault, not a sensor fault)
    steps: 600
    noise_std: 0.05
    reference: [[0, [30.79, 16.11]], [50, [36.0, 19.0], 60]]
    disturbance: {shape: step, start: 300, magnitude: [-5.0, 0]}
