# The risk-aware objectives and priors on Table I (issue 12, MODEL.md section 4.1):
#   uavjam figures --config risk --out docs/figures --report docs/RESULTS.md --workers 2
# risk_alpha: cvar plans at each alpha beside the expected plan (whose metrics are taken at
# the same alpha); risk_coverage: coverage plans at each s_min beside the expected plan;
# prior_eve0/1/3: the expected plan under a Gaussian prior (sigma 30 m) around candidate i,
# beside the known plan at i. Candidate 2, (300, 20), lies inside Bob's guard disc, outside
# E, so no prior can be centred there.
name: risk
description: risk objectives (cvar against alpha, coverage against s_min) and Gaussian priors, Table I
scenario: ../scenarios/table1.yaml
groups:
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
