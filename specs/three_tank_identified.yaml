# yaml-language-server: $schema=../mmdesign/spec.schema.json
# mmdesign: written by `mmdesign identify three_tank_plant.yaml --excite`; every section but partial_models and name is the source's.
# mmdesign: Source sha256 4aa2630d1a13b064; data: excitation of the plant (seed 1, 2400 samples, 2 inputs about the path through the centers, +-sigma each, within [0, 100], [0, 100], holds of 20-80 samples, noise 0.05).
# mmdesign: Validation NRMSE per output: y_0 0.0759 (training 0.0370, fit 92.4 %), RMSE 0.7767, peak error 2.368 at k = 2335; y_1 0.0729 (training 0.0313, fit 92.7 %), RMSE 0.3654, peak error 1.663 at k = 2323; y_2 0.0880 (training 0.0377, fit 91.2 %), RMSE 0.6603, peak error 2.242 at k = 2341.
# mmdesign: Training input ranges: u_0 [13.0472, 42.1714], u_1 [10.3703, 41.5901].
# The three-tank benchmark from first principles (issue 19): its plant: section is the nonlinear model (two
# inputs, three outputs), its partial_models the Jacobian linearisation of that section at the activation
# centers, written by
#   mmdesign linearize specs/three_tank_plant.yaml --out specs/three_tank_plant.yaml
# (idempotent: only partial_models and the header change; tests/test_mimo_plant.py checks they are current).
#
# Units: levels in cm, flows in ml/s (cm^3/s), time in s. Tanks of section A = 154 cm^2 connected in series
# 1 -> 3 -> 2 -> out by pipes of section S_n = 0.5 cm^2 with outflow coefficients az_13, az_32, az_20
# (Torricelli: q = az S_n sgn(dh) sqrt(2 g |dh|)); pump 1 fills tank 1, pump 2 fills tank 2.
name: three_tank_identified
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
partial_models:   # identified by output error, orders [3, 3, 3]
  # partial model 0 (center [20, 20]): eigenvalues [0.987122, 0.895708, 0.803662], DC gain [[1.45789, 0.519705]; [0.508502, 0.472725]; [1.01526, 0.495967]]
  - A: [[0.9017159739268569, -0.03425802249840652, 0.12306041092466345], [-0.002198354981202258, 0.8726752608851689, 0.06498229012991169], [0.04520481750198168, 0.03629705116603564, 0.9121004778716746]]
    B: [[0.035768332900804174, 0.00623935878094802], [0.0019756026360843813, 0.02910293679454904], [0.0048806529622612916, 0.002943619775182583]]
    C: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    operating_point: {u: [20.0, 20.0], x: [-19.775907787772685, -9.812262222758108, -15.112314397698736], y: [11.907070398188287, 6.428493191823635, 8.90070119939175]}
  # partial model 1 (center [30, 30]): eigenvalues [0.986512, 0.884234, 0.734224], DC gain [[1.41347, 0.417468]; [0.510164, 0.501506]; [0.9469, 0.444076]]
  - A: [[0.9787913301381155, 0.1081857217756538, -0.055880763764598704], [0.021703051006926998, 0.8637516502187406, 0.047511897690557206], [0.10222458324689256, 0.16306541905249708, 0.7624268833007277]]
    B: [[0.027698766944280244, -0.020586576562769784], [-0.006156526827390494, 0.03817018123829473], [-0.002723456908328543, -0.018953301272236975]]
    C: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    operating_point: {u: [30.0, 30.0], x: [0.0, 0.0, 0.0], y: [31.33092018710275, 16.299806195404535, 23.873916481630214]}
  # partial model 2 (center [40, 35]): eigenvalues [0.986631, 0.891161, 0.794818], DC gain [[1.46506, 0.485848]; [0.501906, 0.502925]; [0.955487, 0.491309]]
  - A: [[0.9089639556742697, -0.0185795507231762, 0.1093112706546347], [0.006004310635036804, 0.8783128555456842, 0.05695839180177503], [0.05438533885648235, 0.05454527990340676, 0.8853330774172161]]
    B: [[0.03825264518815011, -0.00013181950599319876], [-0.002144172775162045, 0.03029812672446589], [0.002508560421126778, 0.002481711721425475]]
    C: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    operating_point: {u: [40.0, 35.0], x: [17.07980549178895, 7.533681802993751, 12.011414658357909], y: [48.2669705973794, 23.944626294513366, 35.75380226288368]}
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
