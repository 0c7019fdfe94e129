# reactor_filtered as shipped before its controller 1 was retuned (git 375982b), with the locked-in
# supervisor written out (the paper's (50)-(51) on one shared integrator, LOCKED_IN of
# mmdesign/campaign_baseline.py): the 'before' of docs/campaign.md's "Supervisor: before and after"
# (make campaign, --before docs/campaign/before), run on the scenarios of specs/reactor_filtered.yaml.
# specs/reactor.yaml with observer.kind: filtered and gated compensation (issue 18).
# Transesterification reactor of the paper, section 6.2: three identified
# partial models, T = 120 s, input the heating power Q in W, output the reactor
# temperature. The paper gives A_i, B_i, C_i and T only. Chosen here (not in the
# paper): temperatures in K above a 20 degC ambient; heating power in [0, 250] W;
# activation centers 40 / 125 / 210 W with sigma 60 W (the models' DC gains are
# 0.159, 0.187 and 0.351 K/W); a three-phase reference: heating along a ramp (28 K
# in 4 h, then 7 K more in 4.3 h, so the heater does not saturate and the heating
# overshoot stays below 0.5 K), a 35 K reaction hold, then cooling to 12 K; a +3 K
# sensor step fault during the hold; the LQ
# weights and the supervisor tuning.
name: reactor_filtered
description: The paper's reactor (section 6.2) with the noise-filtering PI multiobserver and gated compensation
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
# observer.kind filtered: f-hat predicted by a PI multiobserver whose gain minimises the certified RMS gain
# from sensor noise to f-hat (0.29 here, the UIMO's is 1); fault_variation trades that against speed
# (docs/method.md, "Observer kinds"; docs/observers.md for other settings)
observer: {decay_rate: 0.009, kind: filtered, fault_variation: 0.15}
controller:
  # LQ weights: K^-2 on the states, (K s)^-2 on the integral state
  Q: [{state: 0.01, integral: 1.0e-6}, {state: 0.01, integral: 1.0e-6}, {state: 0.01, integral: 1.0e-6}]
  R: 0.1                   # W^-2: gentle enough that the activation path u(k-1) -> y(k) stays stable
  u_min: 0.0                # W
  u_max: 250.0              # W
  u_initial: 0.0
  input_limit: 1000.0       # K: a reading beyond +-1000 K is a broken sensor, handled like NaN (u held)
compensation: gated          # the detector is calibrated on the filtered f-hat
supervisor: {criterion: fictitious_reference, transfer: none, zeta: 1.0, beta: 1.0, delta: 0.1}   # eq. (50) on one shared integrator: the locked-in supervisor
scenarios:
  - name: step_fault
    description: heating ramp to 35 K (k = 0-250), reaction hold, +3 K sensor step at k = 300 (10 h), cooling to 12 K at k = 600
    steps: 900
    reference: [[0, 0.0], [1, 28.0, 120], [121, 35.0, 130], [600, 12.0]]   # heating ramp (slower at its end), reaction hold, cooling
    fault: {shape: step, start: 300, magnitude: 3.0}
    noise_std: 0.0
    seed: 0
  - name: noisy_mismatch
    description: as step_fault with 0.05 K measurement noise and a reactor that starts 2 K warm
    steps: 900
    reference: [[0, 0.0], [1, 28.0, 120], [121, 35.0, 130], [600, 12.0]]   # heating ramp (slower at its end), reaction hold, cooling
    fault: {shape: step, start: 300, magnitude: 3.0}
    noise_std: 0.05
    seed: 2
    x0: [[2.0, 0.0], [2.0, 0.0], [2.0]]
  - name: noisy_no_fault
    description: 0.05 K measurement noise and no fault (the noise that reaches f-hat, and no false alarm)
    steps: 900
    reference: [[0, 0.0], [1, 28.0, 120], [121, 35.0, 130], [600, 12.0]]
    noise_std: 0.05
    seed: 3
