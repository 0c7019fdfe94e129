# yaml-language-server: $schema=../mmdesign/spec.schema.json
# mmdesign: written by `mmdesign linearize reactor_plant.yaml`; every section but partial_models and name is the source's.
# mmdesign: Source sha256 59a8a4c88f036c07; each model at its operating point (no offset dropped).
# The jacketed batch reactor from first principles, the plant of which the paper's section 6.2
# identifies a multimodel (docs/identification.md). specs/reactor_plant.yaml is the source: its
# `plant:` section is the nonlinear model, `identification:` says how `mmdesign identify` fits a
# multimodel to it, and its partial_models are a starting multimodel (the paper's, as in
# specs/reactor.yaml) so that the file is a complete spec that `mmdesign check` validates.
# specs/reactor_identified.yaml is written from it by `make generate`, i.e.
#   mmdesign identify specs/reactor_plant.yaml --excite --out specs/reactor_identified.yaml
# and differs from it in its name, its partial_models and the controller and supervisor that
# identification.spec gives it. `make generate` generates C from both: the identified controller is
# the one to use; the source keeps the paper's models.
#
# Units: temperatures in K above the ambient T_a = 293.15 K (20 degC), heating power Q in W,
# time in s. Validity: the contents are methanol-like and boil at 64.7 degC, theta_r = 44.5 K,
# which the steady state reaches at Q = 235 W (at 250 W it would be 67 degC). The model has no
# boiling (no latent heat, no reflux), so above that it is wrong: keep the reactor below
# theta_r = 44 K, i.e. steady inputs below about 230 W (the excitation below stays there).
name: reactor_linearized
description: Jacketed batch reactor (first-principles plant) and its multimodel, T = 120 s
sampling_time: 120.0        # s
units: {u: W, y: K, time: s}   # heating power, temperature above ambient, seconds
plant:
  description: jacketed batch reactor; states in K above ambient, input the heating power in W
  parameters:
    T_a: 293.15             # K, ambient
    C_r: 10.7e3             # J/K, heat capacity of the contents
    C_j: 12.5e3             # J/K, jacket and heating loop
    hA_i0: 30.0             # W/K, inner film conductance at T_a
    R_wj: 1/40              # K/W, wall resistance
    B_mu: 2900.0            # K, viscosity: mu(T)/mu(T_a) = exp(B_mu (1/T - 1/T_a))
    UA_lid: 0.6             # W/K, loss through the lid
    A_o: 0.35               # m^2, outer jacket surface
    L: 0.3                  # m, its height (natural convection)
    eps: 0.9                # emissivity of the jacket
    k_ev: 0.06              # W/mmHg, evaporation loss through the condenser vent
    Qr_ref: 15.0            # W, reaction heat at T_ref
    Ea: 60.0e3              # J/mol, activation energy
    T_ref: 333.15           # K
    R: 8.314                # J/(mol K)
    sigma_SB: 5.670374419e-8  # W/(m^2 K^4)
    Psat_a: 10**(8.08097 - 1582.271/(239.726 + T_a - 273.15))   # mmHg, methanol at T_a (Antoine)
  uncertainty:              # what the campaign draws (mmdesign campaign --runs N): uniform [low, high]
    hA_i0: [24.0, 36.0]     # W/K, +-20 %: fouling and the stirrer speed
    A_o: [0.28, 0.42]       # m^2, +-20 %: the jacket's effective outer surface
    Qr_ref: [10.0, 25.0]    # W, the reaction heat at T_ref: the batch's composition
  input: Q                  # W, in [0, 250]
  states:                   # initial values: at ambient
    theta_r: 0.0            # K, contents
    theta_j: 0.0            # K, jacket
  definitions:              # evaluated in order
    T_r: T_a + theta_r
    T_j: T_a + theta_j
    mu_ratio: exp(B_mu*(1/T_r - 1/T_a))
    UA_rj: 1/(1/(hA_i0*mu_ratio**(-1/3)) + R_wj)                   # W/K, jacket to contents
    h_nc: 1.42*(sqrt(theta_j**2 + 1)/L)**0.25                      # W/(m^2 K), natural convection
    Q_out: A_o*(h_nc*theta_j + eps*sigma_SB*(T_j**4 - T_a**4))     # W, jacket to room
    Psat_r: 10**(8.08097 - 1582.271/(239.726 + T_r - 273.15))      # mmHg, valid below boiling
    Q_ev: k_ev*(Psat_r - Psat_a)                                   # W, evaporation
    Q_rxn: Qr_ref*exp(-Ea/R*(1/T_r - 1/T_ref))                     # W, reaction (Arrhenius)
  derivatives:              # d/dt, in K/s
    theta_r: (UA_rj*(theta_j - theta_r) + Q_rxn - UA_lid*theta_r - Q_ev)/C_r
    theta_j: (Q - UA_rj*(theta_j - theta_r) - Q_out)/C_j
  output: theta_r           # the measured reactor temperature
  integrator: {method: cvodes, abstol: 1.0e-12, reltol: 1.0e-12}   # or {method: rk, steps: 4}
identification:
  orders: [2, 2, 2]         # per partial model (the paper's third is first order: docs/identification.md)
  offsets: true             # fit each model's operating point (u0 = its center, y0): the f-hat bias at a hold
  nrmse_max: 0.08           # refuse a model whose validation NRMSE is above
  fit_centers: false        # keep the centers and sigma below
  validation_fraction: 0.3  # the last 30 % of the record validates
  max_pole: 0.9995          # every partial model's poles inside |z| <= 0.9995
  excite:                   # `identify --excite`: 60 h of multi-level steps
    steps: 1800             # samples (T = 120 s)
    hold: [30, 120]         # each level is held 1 h to 4 h
    levels: [0.0, 230.0]    # W: below boiling (see the top)
    noise_std: 0.05         # K, measurement noise
    seed: 1
  # The identified spec's own sections (docs/spec.md, "The identification section"): the one shared
  # integral weight and hysteresis 0.05. This spec's faster zone weights and larger hysteresis (below)
  # would worsen the identified spec's fault compensation in its campaign (docs/method.md).
  spec:
    controller:
      # LQ weights: K^-2 on the states, (K s)^-2 on the integral state
      Q: {state: 0.01, integral: 1.0e-6}
      R: 0.1                    # W^-2
      u_min: 0.0                # W
      u_max: 250.0              # W
      u_initial: 0.0
    supervisor: {hysteresis: 0.05, dwell: 3}   # default criterion: activation, transfer: bumpless
partial_models:   # Jacobian linearisation at the centers, ZOH, operating points
  # partial model 0 at u = 40: eigenvalues [0.97759, 0.670377], DC gain 0.216178, at its operating point
  - A: [[0.8215523664187175, 0.16621580419273013], [0.14191800274861108, 0.8264147717459358]]
    B: [[0.0008545213486986055], [0.008714828462652043]]
    C: [[1.0, 0.0]]
    operating_point: {u: 40.0, x: [9.847013077780302, 10.29126565603771], y: 9.847013077780302}
  # partial model 1 at u = 125: eigenvalues [0.972927, 0.645351], DC gain 0.17772, at its operating point
  - A: [[0.8082513891564898, 0.17756786830374408], [0.15107326043986616, 0.8100267753053227]]
    B: [[0.0009191451865258411], [0.008626234091579433]]
    C: [[1.0, 0.0]]
    operating_point: {u: 125.0, x: [26.341361088555864, 27.616267115127545], y: 26.341361088555864}
  # partial model 2 at u = 210: eigenvalues [0.970071, 0.626764], DC gain 0.160282, at its operating point
  - A: [[0.7989243755567401, 0.1862866590565362], [0.15816789187387417, 0.7979104177688654]]
    B: [[0.0009692013322068597], [0.008559906405172905]]
    C: [[1.0, 0.0]]
    operating_point: {u: 210.0, x: [40.608823239594834, 42.590705751771], y: 40.608823239594834}
activation:
  variable: u
  centers: [40.0, 125.0, 210.0]   # W
  sigma: 60.0                     # W
fault: {F: 1.0}
# Gated compensation (docs/method.md): the identified model's error (about 0.3 K at the hold) would
# otherwise be compensated as if it were a sensor fault. The detector's drift and threshold are
# calibrated on fault-free runs against the plant: section above and 16 plants drawn from its
# uncertainty, at 0.05 K noise; it arms on evidence: after each reference change, once the fault
# estimate and the measurement have been settled for 20 samples in a row (docs/method.md). Its drift is
# adaptive: set at each arming from the residual's own creep there (nu + kappa |m_r|), so the spec's own
# plant keeps a tight drift and a plant far from the model a larger one (docs/method.md, "Adaptive threshold").
# A detection is confirmed over its first 70 minutes: a residual that follows the plant's free response (a heat
# loss, an input disturbance) rather than a sensor fault's step or ramp is withdrawn and left to the
# integrator (docs/method.md, "Disturbance test").
compensation: gated
detector: {false_alarm_rate: 1.0e-6, forgetting: 0.02, settle: 20, rearm: 30, noise_std: 0.05, seeds: 3,
           reference_tolerance: 0.01,   # K: a reference that moves less per sample is not a new reference
           arming: evidence, plants: 16, threshold: adaptive,
           disturbance_window: 35}      # samples (70 min): the disturbance test's window
observer: {decay_rate: max}       # the largest certified: it depends on the identified poles
controller:
  # LQ weights: K^-2 on the states, (K s)^-2 on the integral state. The zones' integral weights grow with
  # the input: with one weight the loops of controllers 1 and 2, applied on the ramp and the hold, are
  # slower than controller 0, which the locked-in supervisor kept (docs/campaign.md, "Supervisor: before
  # and after")
  Q: [{state: 0.01, integral: 1.0e-6}, {state: 0.01, integral: 2.5e-6}, {state: 0.01, integral: 4.0e-6}]
  R: 0.1                    # W^-2
  u_min: 0.0                # W
  u_max: 250.0              # W
  u_initial: 0.0
supervisor:                 # default criterion: activation, transfer: bumpless
  # the hold (about 172 W on the plant) is 5 W above the zone 1|2 boundary, where hysteresis 0.05
  # cycles between controllers 1 and 2 (model 2's gain is about twice the plant's)
  hysteresis: 0.5
  dwell: 3
scenarios:
  - name: step_fault
    description: heating to 35 K, reaction hold, +3 K sensor step at k = 300 (10 h), cooling to 12 K at k = 600
    steps: 900
    reference: [[0, 35.0], [600, 12.0]]
    fault: {shape: step, start: 300, magnitude: 3.0}
    noise_std: 0.0
    seed: 0
  - name: noisy
    description: as step_fault with 0.05 K measurement noise
    steps: 900
    reference: [[0, 35.0], [600, 12.0]]
    fault: {shape: step, start: 300, magnitude: 3.0}
    noise_std: 0.05
    seed: 2

# `mmdesign campaign` (docs/campaign.md): off / always / gated compensation against the plant: section,
# over its uncertainty. Reference: heating to 35 K, a hold, cooling along a ramp of 1 K per 30 samples
# (1 K/h) to 25 K; faults and the disturbance start at k = 300 (10 h, during the hold).
campaign:
  phases: {heating: 0, hold: 150, cooling: 600}
  tolerances: {rms_settled: 0.5, peak: 1.5, detection_delay: 60, false_alarm: 0}   # K, K, samples, onsets
  settle: 150               # samples after k = 0 and each reference change left out of rms_settled and peak
  window: 120               # samples (4 h) of rms_after from the fault's start
  scenarios:
    - name: no_fault
      description: no fault
      steps: 1000
      reference: [[0, 35.0], [630, 34.0], [660, 33.0], [690, 32.0], [720, 31.0], [750, 30.0], [780, 29.0], [810, 28.0], [840, 27.0], [870, 26.0], [900, 25.0]]
      noise_std: 0.05
    - name: sensor_step
      description: +3 K sensor step at k = 300 (hold)
      steps: 1000
      reference: [[0, 35.0], [630, 34.0], [660, 33.0], [690, 32.0], [720, 31.0], [750, 30.0], [780, 29.0], [810, 28.0], [840, 27.0], [870, 26.0], [900, 25.0]]
      fault: {shape: step, start: 300, magnitude: 3.0}
      noise_std: 0.05
    - name: sensor_drift
      description: sensor drift to +3 K over 4 h from k = 300
      steps: 1000
      reference: [[0, 35.0], [630, 34.0], [660, 33.0], [690, 32.0], [720, 31.0], [750, 30.0], [780, 29.0], [810, 28.0], [840, 27.0], [870, 26.0], [900, 25.0]]
      fault: {shape: ramp, start: 300, magnitude: 3.0, duration: 120}
      noise_std: 0.05
    - name: slow_drift
      description: sensor drift of 1 K/h from k = 300 (to +3 K in 3 h)
      steps: 1000
      reference: [[0, 35.0], [630, 34.0], [660, 33.0], [690, 32.0], [720, 31.0], [750, 30.0], [780, 29.0], [810, 28.0], [840, 27.0], [870, 26.0], [900, 25.0]]
      fault: {shape: ramp, start: 300, magnitude: 3.0, duration: 90}
      noise_std: 0.05
    - name: intermittent
      description: +3 K sensor fault, 1 h on / 1 h off, k = 300 to 600
      steps: 1000
      reference: [[0, 35.0], [630, 34.0], [660, 33.0], [690, 32.0], [720, 31.0], [750, 30.0], [780, 29.0], [810, 28.0], [840, 27.0], [870, 26.0], [900, 25.0]]
      fault: {shape: intermittent, start: 300, magnitude: 3.0, stop: 600, period: 60, duty: 0.5}
      noise_std: 0.05
    - name: heat_loss
      description: unmeasured 30 W heat loss from k = 300 (an input disturbance, not a sensor fault)
      steps: 1000
      reference: [[0, 35.0], [630, 34.0], [660, 33.0], [690, 32.0], [720, 31.0], [750, 30.0], [780, 29.0], [810, 28.0], [840, 27.0], [870, 26.0], [900, 25.0]]
      disturbance: {shape: step, start: 300, magnitude: -30.0}
      noise_std: 0.05
