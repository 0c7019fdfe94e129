# yaml-language-server: $schema=../mmdesign/spec.schema.json
# mmdesign: written by `mmdesign linearize reactor2_plant.yaml`; every section but partial_models and name is the source's.
# mmdesign: Source sha256 574a1dd550c9b002; each model at its operating point (no offset dropped).
# The jacketed batch reactor of specs/reactor_plant.yaml with a second sensor (issue 19): the jacket
# temperature theta_j is measured too (m = 1 input, p = 2 outputs, q = 2 sensor faults, theta_r tracked).
# Its partial_models are the Jacobian linearisation of the plant: section at the activation centers, written by
#   mmdesign linearize specs/reactor2_plant.yaml --out specs/reactor2_plant.yaml
# Units: temperatures in K above the ambient T_a = 293.15 K (20 degC), heating power Q in W, time in s
# (validity: below theta_r = 44 K, see specs/reactor_plant.yaml).
name: reactor2_plant
description: Jacketed batch reactor with contents and jacket thermometers, T = 120 s
sampling_time: 120.0        # s
units: {u: W, y: K, time: s}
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
  output: [theta_r, theta_j]   # two sensors: the contents' and the jacket's temperature
  integrator: {method: rk, steps: 4}
partial_models:   # Jacobian linearisation at the centers, ZOH, operating points
  # partial model 0 at u = 40: eigenvalues [0.97759, 0.670377], at its operating point
  - A: [[0.8215523664187175, 0.16621580419273013], [0.14191800274861108, 0.8264147717459358]]
    B: [[0.0008545213486986055], [0.008714828462652043]]
    C: [[1.0, 0.0], [0.0, 1.0]]
    operating_point: {u: 40.0, x: [9.847013077780302, 10.29126565603771], y: [9.847013077780302, 10.29126565603771]}
  # partial model 1 at u = 125: eigenvalues [0.972927, 0.645351], at its operating point
  - A: [[0.8082513891564898, 0.17756786830374408], [0.15107326043986616, 0.8100267753053227]]
    B: [[0.0009191451865258411], [0.008626234091579433]]
    C: [[1.0, 0.0], [0.0, 1.0]]
    operating_point: {u: 125.0, x: [26.341361088555864, 27.616267115127545], y: [26.341361088555864, 27.616267115127545]}
  # partial model 2 at u = 210: eigenvalues [0.970071, 0.626764], at its operating point
  - A: [[0.7989243755567401, 0.1862866590565362], [0.15816789187387417, 0.7979104177688654]]
    B: [[0.0009692013322068597], [0.008559906405172905]]
    C: [[1.0, 0.0], [0.0, 1.0]]
    operating_point: {u: 210.0, x: [40.608823239594834, 42.590705751771], y: [40.608823239594834, 42.590705751771]}
activation:
  variable: u
  centers: [40.0, 125.0, 210.0]   # W
  sigma: 60.0                     # W
fault: {F: [[1, 0], [0, 1]]}      # one additive fault per thermometer
# Gated compensation with the isolation gate (docs/method.md, "Leak isolation"): a fault of one thermometer
# steps its own residual alone; a heat loss (a process fault) moves both, gradually, and is left to the
# integrator. The detectors are calibrated on the plant: section, its 8 corners and 4 drawn plants.
compensation: gated
detector: {false_alarm_rate: 1.0e-6, forgetting: 0.02, settle: 200, rearm: 30, noise_std: 0.05, seeds: 3,
           reference_tolerance: 0.01, plants: 4, confirm: 3}
observer: {decay_rate: 0.004}
controller:
  tracked: [0]              # theta_r; theta_j is measured for the observer
  Q: {state: 0.01, integral: 1.0e-6}
  R: 0.1                    # W^-2
  u_min: 0.0                # W
  u_max: 250.0              # W
  u_initial: 0.0
supervisor: {hysteresis: 0.05, dwell: 3}
scenarios:
  - name: no_fault
    description: heating to 35 K and the reaction hold (20 h), fault-free
    steps: 600
    reference: [[0, 35.0]]
    noise_std: 0.05
  - name: step_r
    description: +3 K step on the contents' thermometer at k = 300 (the hold)
    steps: 600
    reference: [[0, 35.0]]
    fault: {shape: step, start: 300, magnitude: [3.0, 0]}
    noise_std: 0.05
  - name: step_j
    description: +3 K step on the jacket's thermometer at k = 300
    steps: 600
    reference: [[0, 35.0]]
    fault: {shape: step, start: 300, magnitude: [0, 3.0]}
    noise_std: 0.05
  - name: heat_loss
    description: unmeasured 30 W heat loss from k = 300 (an input disturbance, not a sensor fault)
    steps: 600
    reference: [[0, 35.0]]
    disturbance: {shape: step, start: 300, magnitude: -30.0}
    noise_std: 0.05
