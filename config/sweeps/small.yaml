# A tiny sweep with every group that `uavjam figures` draws: for tests and smoke runs
# (seconds, not minutes). Long slots (11 s, N = 20), a 40-point optimization sample and at
# most 30 iterations keep every solve short; the numbers are NOT the paper's figures.
# The 300 m altitude puts the UAV's end point outside the coverage ellipse on purpose.
name: small
description: tiny grid over every axis (tests and smoke runs; coarse, not for conclusions)
scenario: ../scenarios/table1.yaml
base: {flight_time_s: 220.0, slot_s: 11.0, opt_sample_points: 40, max_iterations: 30}
groups:
  - name: headline
    about: one flight time, every method
    methods: [expected, worst, known, paper, straight, hover]
    eve: [0, 3]
  - name: flight_time
    about: secrecy versus flight time
    vary: {flight_time_s: [220.0, 264.0]}
    methods: [expected, known, straight]
    eve: [3]
  - name: eve_gain
    about: secrecy versus y_e (only the paper's model uses it)
    vary: {eve_mean_gain_db: [10.0, 30.0]}
    methods: [paper, straight]
  - name: altitude
    about: secrecy versus altitude; 300 m is infeasible by its inputs
    vary: {altitude_m: [100.0, 300.0]}
    methods: [expected, straight]
  - name: speed
    about: secrecy versus speed
    vary: {max_speed_mps: [3.0, 4.0]}
    methods: [straight]
  - name: beta0
    about: secrecy versus beta0 (beta0 = 90 dB is the headline straight point, run once)
    vary: {beta0_db: [80.0, 90.0]}
    methods: [straight]
  - name: risk_alpha
    about: cvar against alpha (one level, and alpha = 1)
    vary: {alpha: [0.7, 1.0]}
    methods: [cvar]
  - name: risk_coverage
    about: coverage against s_min
    vary: {s_min: [0.05]}
    methods: [coverage]
  - name: prior_eve0
    about: expected under a Gaussian prior around Eve candidate 0, beside known
    set: {eve_prior: gaussian, eve_prior_centres_m: [[150.0, 250.0]], eve_prior_sigmas_m: [30.0]}
    methods: [expected, known]
    eve: [0]
  - name: fleet
    about: two jammers at the same total power (K = 1 is the headline known point, run once)
    fleet: {k: [1, 2], power: [same_total]}
    methods: [known]
    eve: [0]
