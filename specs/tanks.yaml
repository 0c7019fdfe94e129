# yaml-language-server: $schema=../mmdesign/spec.schema.json
# mmdesign: written by `mmdesign linearize tanks.yaml`; every section but partial_models and name is the source's.
# mmdesign: Source sha256 0d372cdc4334485d; each model at its operating point (no offset dropped).
# Two tanks in cascade (a new user's first plant, issue 14): a pump fills the upper tank, which
# drains through an orifice into the lower one, which drains through its own orifice (Torricelli:
# q = a sqrt(2 g h)). The level of the lower tank is controlled by the pump flow. The local models
# are the Jacobian linearisations of the `plant:` section at the activation centers, each at its
# operating point (u0, x0, y0), written by
#   mmdesign linearize specs/tanks.yaml --out specs/tanks.yaml
# (the source had first-order starting models). The DC gain grows with the level (2.4 to 7.3 m per
# L/s) and the poles slow down (time constants about 50 s at 7 cm, 150 s at 66 cm).
name: tanks
description: Two tanks in cascade, level of the lower one by the pump flow, T = 10 s
sampling_time: 10.0         # s
units: {u: L/s, y: m, time: s}
plant:
  description: two tanks in cascade with orifice outlets; levels in m, pump flow in L/s
  parameters:
    A_1: 0.02               # m^2, cross-section of the upper tank
    A_2: 0.02               # m^2, of the lower tank
    a_1: 5.0e-5             # m^2, outlet orifice of the upper tank
    a_2: 5.0e-5             # m^2, of the lower tank
    g: 9.81                 # m/s^2
  uncertainty:
    a_1: [4.5e-5, 5.5e-5]   # m^2, +-10 %: deposits in the orifices
    a_2: [4.5e-5, 5.5e-5]
  input: q                  # L/s, in [0, 0.25]
  states:
    h_1: 0.05               # m, upper tank (the start of --plant runs, and of the steady-state search)
    h_2: 0.05               # m, lower tank
  definitions:
    q_1: a_1*sqrt(2*g*fmax(h_1, 0))                     # m^3/s, upper outlet
    q_2: a_2*sqrt(2*g*fmax(h_2, 0))                     # m^3/s, lower outlet
  derivatives:
    h_1: (q/1000 - q_1)/A_1                             # m/s
    h_2: (q_1 - q_2)/A_2                                # m/s
  output: h_2
  integrator: {method: cvodes, abstol: 1.0e-12, reltol: 1.0e-12}
partial_models:   # Jacobian linearisation at the centers, ZOH, operating points
  # partial model 0 at u = 0.06: eigenvalues [0.815157, 0.815157], DC gain 2.44648, at its operating point
  - A: [[0.8151566301281289, 0.0], [0.16659763628243637, 0.8151566301281289]]
    B: [[0.45221619540518904], [0.044637880341124696]]
    C: [[0.0, 1.0]]
    operating_point: {u: 0.06, x: [0.07339449541284401, 0.07339449541284401], y: 0.07339449541284401}
  # partial model 1 at u = 0.12: eigenvalues [0.90286, 0.90286], DC gain 4.89297, at its operating point
  - A: [[0.9028602495005131, 0.0], [0.09226103174583372, 0.9028602495005131]]
    B: [[0.4753015314959599], [0.023871406745703334]]
    C: [[0.0, 1.0]]
    operating_point: {u: 0.12, x: [0.29357798165137605, 0.29357798165137605], y: 0.29357798165137605}
  # partial model 2 at u = 0.18: eigenvalues [0.934144, 0.934144], DC gain 7.33945, at its operating point
  - A: [[0.9341436983165651, 0.0], [0.06363853944787311, 0.9341436983165651]]
    B: [[0.4833490031807397], [0.016277154022457125]]
    C: [[0.0, 1.0]]
    operating_point: {u: 0.18, x: [0.6605504587144109, 0.6605504587144109], y: 0.6605504587144109}
activation:
  variable: u
  centers: [0.06, 0.12, 0.18]   # L/s: steady levels 7, 29 and 66 cm
  sigma: 0.03                   # L/s
fault: {F: 1.0}
compensation: gated
detector: {noise_std: 0.002, seeds: 3}
observer: {decay_rate: max}
controller:
  # integral weights grow with each zone's DC gain (2.4, 4.9, 7.3 m per L/s), so that every zone's
  # own loop is as fast as the low zone's: with one weight the switching supervisor tracked 21% worse
  # after the fault than the single low-zone controller it replaced (docs/campaign.md, before/after)
  Q: [{state: 1.0, integral: 1.0e-3}, {state: 1.0, integral: 4.0e-3}, {state: 1.0, integral: 1.5e-2}]
  R: 100.0                  # (L/s)^-2
  u_min: 0.0                # L/s
  u_max: 0.25               # L/s
  u_initial: 0.0
supervisor: {hysteresis: 0.05, dwell: 3}   # default criterion: activation, transfer: bumpless
scenarios:
  - name: step_fault
    description: filling to 30 cm, +2 cm sensor step at k = 300, then up to 60 cm at k = 600 and down to 10 cm at k = 900
    steps: 1200
    reference: [[0, 0.0], [1, 0.3, 60], [600, 0.6, 60], [900, 0.1, 60]]
    fault: {shape: step, start: 300, magnitude: 0.02}
    noise_std: 0.0
  - name: noisy
    description: as step_fault with 2 mm measurement noise
    steps: 1200
    reference: [[0, 0.0], [1, 0.3, 60], [600, 0.6, 60], [900, 0.1, 60]]
    fault: {shape: step, start: 300, magnitude: 0.02}
    noise_std: 0.002
    seed: 1
