# yaml-language-server: $schema=../mmdesign/spec.schema.json
# Numerical example of the paper, section 5 (two heterogeneous partial models,
# Orjuela et al. 2009). The paper gives A_i, B_i, C_i, the centers and sigma.
# Not given by the paper and chosen here: the reference trajectory, the fault
# (shape, size; it starts at k = 600 as in the paper), the LQ weights, the
# supervisor tuning and the decay rate ('max': the largest certified one).
name: numerical
description: Paper section 5, two partial models of orders 2 and 3
sampling_time: 1.0
partial_models:
  - A: [[-0.5, -0.7], [0.4, 0.1]]
    B: [[1.0], [-0.8]]
    C: [[0.7, 0.4]]
  - A: [[-0.7, 0.2, 0.5], [0.3, -0.4, -0.1], [-0.2, -0.3, 0.6]]
    B: [[0.2], [0.3], [0.4]]
    C: [[0.3, 0.0, 0.5]]
activation:
  variable: u            # the applied input: mu_i(u(k-1)) weights y(k)
  centers: [0.25, 0.75]
  sigma: 0.4
fault: {F: 1.0}
observer: {decay_rate: max}   # certified bound (1 - rho^2)/2 = 0.148 (rho = 0.8388)
controller:
  # one weight per augmented model [x_i; e_i]: states and integral state. Controller 0's integral
  # weight is twice controller 1's: its zone's loop is then as fast as controller 1's, which the
  # locked-in supervisor applied everywhere (docs/campaign.md, "Supervisor: before and after")
  Q: [{state: 1.0, integral: 0.1}, {state: 1.0, integral: 0.05}]
  R: 1.0
  u_min: 0.0
  u_max: 1.0               # the paper's input range u in [0, 1]
  u_initial: 0.0
supervisor: {hysteresis: 0.05, dwell: 3}   # default criterion: activation, transfer: bumpless
scenarios:
  - name: step_fault
    description: reference steps, a 0.1 sensor step fault at k = 600
    steps: 1200
    reference: [[0, 0.15], [300, 0.30], [900, 0.20]]
    fault: {shape: step, start: 600, magnitude: 0.1}
    noise_std: 0.0
    seed: 0
  - name: noisy_mismatch
    description: as step_fault, with measurement noise and a plant that starts away from the observer
    steps: 1200
    reference: [[0, 0.15], [300, 0.30], [900, 0.20]]
    fault: {shape: step, start: 600, magnitude: 0.1}
    noise_std: 0.002
    seed: 1
    x0: [[0.2, -0.1], [0.1, 0.05, -0.1]]
  - name: ramp_fault
    description: a slowly growing sensor fault
    steps: 1200
    reference: [[0, 0.15], [300, 0.30], [900, 0.20]]
    fault: {shape: ramp, start: 500, magnitude: 0.1, duration: 200}
    noise_std: 0.0
    seed: 0
