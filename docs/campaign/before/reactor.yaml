# reactor as shipped before the switching supervisor (git 95e974c^), the 'before' of docs/campaign.md's
# "Supervisor: before and after" (make campaign, --before docs/campaign/before): its partial models,
# controller and supervisor run on the scenarios of specs/reactor.yaml. The supervisor is written out:
# the paper's (50)-(51) on one shared integrator, the default of that time.
# Transesterification reactor of the paper, section 6.2: three identified
# partial models, T = 120 s, input the heating power Q in W, output the reactor
# temperature. The paper gives A_i, B_i, C_i and T only. Chosen here (not in the
# paper): temperatures in K above a 20 degC ambient; heating power in [0, 250] W;
# activation centers 40 / 125 / 210 W with sigma 60 W (the models' DC gains are
# 0.159, 0.187 and 0.351 K/W); a three-phase reference: heating to a 35 K reaction
# hold, then cooling to 12 K; a +3 K sensor step fault during the hold; the LQ
# weights and the supervisor tuning.
name: reactor
description: Paper section 6.2, jacketed transesterification reactor (3 partial models)
sampling_time: 120.0        # s
units: {u: W, y: K, time: s}   # heating power, temperature above ambient, seconds
partial_models:
  - A: [[0.4581, 0.4871], [0.8951, 0.0680]]
    B: [[0.0008], [0.0210]]
    C: [[1.0, 0.0]]
  - A: [[0.4699, 0.4881], [0.8950, 0.0670]]
    B: [[0.0019], [0.0185]]
    C: [[1.0, 0.0]]
  - A: [[0.9906]]
    B: [[0.0033]]
    C: [[1.0]]
activation:
  variable: u
  centers: [40.0, 125.0, 210.0]   # W
  sigma: 60.0                     # W
fault: {F: 1.0}
observer: {decay_rate: 0.009}     # below the certified bound (1 - 0.9906^2)/2 = 0.00934
controller:
  # LQ weights: K^-2 on the states, (K s)^-2 on the integral state
  Q: [{state: 0.01, integral: 1.0e-6}, {state: 0.01, integral: 1.0e-6}, {state: 0.01, integral: 1.0e-6}]
  R: 0.1                   # W^-2: gentle enough that the activation path u(k-1) -> y(k) stays stable
  u_min: 0.0                # W
  u_max: 250.0              # W
  u_initial: 0.0
  input_limit: 1000.0       # K: a reading beyond +-1000 K is a broken sensor, handled like NaN (u held)
supervisor: {criterion: fictitious_reference, transfer: none, zeta: 1.0, beta: 1.0, delta: 0.1, hysteresis: 0.05, dwell: 3}   # eq. (50); hysteresis and dwell against chattering
scenarios:
  - name: step_fault
    description: heating to 35 K, reaction hold, +3 K sensor step at k = 300 (10 h), cooling to 12 K at k = 600
    steps: 900
    reference: [[0, 35.0], [600, 12.0]]
    fault: {shape: step, start: 300, magnitude: 3.0}
    noise_std: 0.0
    seed: 0
  - name: noisy_mismatch
    description: as step_fault with 0.05 K measurement noise and a reactor that starts 2 K warm
    steps: 900
    reference: [[0, 35.0], [600, 12.0]]
    fault: {shape: step, start: 300, magnitude: 3.0}
    noise_std: 0.05
    seed: 2
    x0: [[2.0, 0.0], [2.0, 0.0], [2.0]]
