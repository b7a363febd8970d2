# The sweep behind docs/figures and docs/RESULTS.md:
#   uavjam figures --config paper --out docs/figures --report docs/RESULTS.md --workers 2
# Group names are what `uavjam figures` looks for (headline, flight_time, eve_gain, altitude,
# speed, beta0; risk_alpha, risk_coverage and prior_eve* for the risk objectives, issue 12). The headline point and the flight-time group are at Table I's slot (0.5 s);
# the groups that vary y_e, altitude, speed and beta0 use 1 s slots (half the slots) to keep
# the whole run to minutes on 2 cores: their absolute values are not Table I's, their trends
# are what they test. Every CSV and rows.csv carry slot_s.
name: paper
description: Section V of the paper (Figures 2-9) and a secrecy map, at Table I and coarser slots
scenario: ../scenarios/table1.yaml
groups:
  - name: headline
    about: Table I (slot 0.5 s, T = 300 s), every method; Figs. 2, 4, 9, 10 and the claims
    methods: [expected, worst, known, paper, straight, hover]
    eve: all
    exact: true
    bound: true  # a certified bound per plan (issue 17): RESULTS.md 'How close ...'
  - name: flight_time
    about: Figs. 2 and 3, secrecy versus flight time, every method (Table I slot 0.5 s)
    vary: {flight_time_s: [210.0, 300.0, 450.0, 600.0]}
    methods: [expected, worst, known, paper, straight, hover]
    eve: all
    exact: true  # as the headline group, so T = 300 s is the headline point (run once)
    bound: true
  - name: eve_gain
    about: Fig. 5, secrecy versus y_e; only the paper's model uses y_e (slot 1 s)
    set: {slot_s: 1.0}
    vary: {eve_mean_gain_db: [0.0, 10.0, 20.0, 30.0, 40.0]}
    methods: [paper, straight]
  - name: altitude
    about: Fig. 6, secrecy versus altitude; from 250 m the end point leaves the ellipse (slot 1 s)
    set: {slot_s: 1.0}
    vary: {altitude_m: [50.0, 100.0, 150.0, 200.0, 250.0, 300.0]}
    methods: [expected, straight]
  - name: speed
    about: Fig. 7, secrecy versus maximum speed (slot 1 s)
    set: {slot_s: 1.0}
    vary: {max_speed_mps: [2.5, 3.0, 4.0, 5.0, 6.0]}
    methods: [expected, straight]
  - name: beta0
    about: Fig. 8, secrecy versus the reference SNR beta0 (slot 1 s)
    set: {slot_s: 1.0}
    vary: {beta0_db: [80.0, 85.0, 90.0, 95.0, 100.0]}
    methods: [expected, straight]
  # Issue 12 (MODEL.md section 4.1), Table I: cvar plans per alpha and coverage plans per
  # s_min beside the expected plan (measured at the same level); the expected plan under a
  # Gaussian prior (sigma 30 m) around candidates 0, 1, 3 beside the known plan. Candidate 2,
  # (300, 20), lies inside Bob's guard disc, outside E: no prior can be centred there.
  - name: risk_alpha
    about: secrecy (CVaR_alpha, expected, worst) against alpha, cvar plans and the expected plan
    vary: {alpha: [0.1, 0.25, 0.5, 0.75, 1.0]}
    methods: [cvar, expected]
  - name: risk_coverage
    about: covered share against s_min, coverage plans and the expected plan
    vary: {s_min: [0.02, 0.05, 0.1]}
    methods: [coverage, expected]
  - name: prior_eve0
    about: expected plan under a Gaussian prior around Eve candidate 0, beside known
    set: {eve_prior: gaussian, eve_prior_centres_m: [[150.0, 250.0]], eve_prior_sigmas_m: [30.0]}
    methods: [expected, known]
    eve: [0]
  - name: prior_eve1
    about: expected plan under a Gaussian prior around Eve candidate 1, beside known
    set: {eve_prior: gaussian, eve_prior_centres_m: [[350.0, 0.0]], eve_prior_sigmas_m: [30.0]}
    methods: [expected, known]
    eve: [1]
  - name: prior_eve3
    about: expected plan under a Gaussian prior around Eve candidate 3, beside known
    set: {eve_prior: gaussian, eve_prior_centres_m: [[300.0, 70.0]], eve_prior_sigmas_m: [30.0]}
    methods: [expected, known]
    eve: [3]
  # Issue 18 (MODEL.md section 8): K = 1, 2, 3 jammers on Table I, vehicle 0 on the UAV's own
  # line, the others on lines 60 m to either side (scenario.fleet_from_base), each at 1/K of
  # the UAV's average and peak jamming power (same_total) or at its power (k_times); K = 1 is
  # Table I itself (one UAV, no uavs:; both rules, one run). RESULTS.md 'When a second and a
  # third UAV help' and Fig. 14.
  - name: fleet
    about: K = 1, 2, 3 jammers at the same total jamming power and at K times it (Table I)
    fleet: {k: [1, 2, 3], power: [same_total, k_times], spacing_m: 60.0}
    methods: [expected, cvar, coverage, known]
    eve: all
