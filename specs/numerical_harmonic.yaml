# yaml-language-server: $schema=../mmdesign/spec.schema.json
# The numerical example of the paper (specs/numerical.yaml: same partial models, activations, LQ
# weights and supervisor), with an unmeasured sinusoidal input disturbance of period 50 samples.
# Chosen here: its amplitude 0.07 in input units, whose open-loop effect on y is about 0.03
# (|C_i (zI - A_i)^-1 B_i| = 0.43 and 0.42 at z = exp(2 pi i / 50)), 10% of the 0.30 reference.
name: numerical_harmonic
description: Paper section 5 with a harmonic input disturbance of period 50 samples, estimated by the observer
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
# observer.harmonics (docs/method.md, "Harmonic disturbances"): an oscillator of period 50 samples in
# the PI multiobserver, so that the sinusoidal input disturbance of the scenarios is estimated as a
# disturbance and not as a sensor fault (the UIMO cannot take one: its f-hat is all of y's residual)
observer: {decay_rate: max, kind: pimo, harmonics: [50]}
compensation: gated       # the detector is calibrated on this observer, the harmonic in its runs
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
  - name: harmonic_step
    description: reference steps, the period-50 input harmonic throughout, a 0.1 sensor step fault at k = 600
    steps: 1200
    reference: [[0, 0.15], [300, 0.30], [900, 0.20]]
    disturbance: {shape: sine, start: 0, magnitude: 0.07, period: 50}
    fault: {shape: step, start: 600, magnitude: 0.1}
    noise_std: 0.0
    seed: 0
  - name: harmonic_noisy
    description: as harmonic_step with measurement noise (the detector's calibration noise)
    steps: 1200
    reference: [[0, 0.15], [300, 0.30], [900, 0.20]]
    disturbance: {shape: sine, start: 0, magnitude: 0.07, period: 50}
    fault: {shape: step, start: 600, magnitude: 0.1}
    noise_std: 0.002
    seed: 1
