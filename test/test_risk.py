"""Priors over Eve's position and the risk measures (MODEL.md section 4.1), checked against
independent computations: the LP and Rockafellar-Uryasev definitions of CVaR written out here,
and the solver's own `known` objective for a prior concentrated at one point."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

from uavjam_ros import models, prior, risk
from uavjam_ros.metrics import SecrecyEvaluator, evaluate_plan
from uavjam_ros.planning import make_plan
from uavjam_ros.scenario import Scenario, ScenarioError, scenario_from_mapping
from uavjam_ros.solver.problem import ProblemData

SHORT = {"flight_time_s": 220.0, "slot_s": 2.0}


def cvar_lp(s, w, alpha):
    """min sum nu s  s.t. 0 <= nu <= w / alpha, sum nu = 1 (the dual form)."""
    res = linprog(s, A_eq=np.ones((1, len(s))), b_eq=[1.0],
                  bounds=[(0.0, wi / alpha) for wi in w], method="highs")
    assert res.status == 0
    return res.fun


def cvar_ru(s, w, alpha):
    """max_t t - (1/alpha) sum w (t - s)^+, concave piecewise linear: a kink is optimal."""
    return max(t - (w @ np.maximum(0.0, t - s)) / alpha for t in s)


@pytest.mark.parametrize("seed", range(6))
def test_cvar_matches_lp_and_ru_definitions(seed):
    rng = np.random.default_rng(seed)
    m = int(rng.integers(1, 9))
    s = rng.choice([0.0, 0.1, 0.3, 0.7, 1.2], m) if seed % 2 else rng.random(m)
    w = rng.random(m) + (0.0 if seed % 3 else 0.5)
    w /= w.sum()
    for alpha in (1.0, 0.7, 0.5, 0.31, 0.1, 0.01):
        got = risk.cvar_bits(s, w, alpha)
        assert got == pytest.approx(cvar_lp(s, w, alpha), abs=1e-9)
        assert got == pytest.approx(cvar_ru(s, w, alpha), abs=1e-9)


@pytest.mark.parametrize("m", [1, 2, 5, 8, 40])
def test_cvar_with_equal_weights_matches_lp_ru_and_the_dual_weights(m):
    """Equal weights take the selection path: the LP, the RU maximum and nu @ s agree."""
    rng = np.random.default_rng(m)
    s = np.round(rng.random(m), 1)  # ties
    w = np.full(m, 1.0 / m)
    for alpha in (0.999, 0.75, 0.5, 0.25, 1.0 / m, 0.5 / m, 1e-3):
        got = risk.cvar_bits(s, w, alpha)
        assert got == pytest.approx(cvar_lp(s, w, alpha), abs=1e-9)
        assert got == pytest.approx(cvar_ru(s, w, alpha), abs=1e-9)
        assert got == pytest.approx(float(risk.cvar_weights(s, w, alpha) @ s), abs=1e-12)


def test_cvar_limits_and_monotone_in_alpha():
    rng = np.random.default_rng(3)
    s, w = rng.random(40), rng.random(40)
    w /= w.sum()
    assert risk.cvar_bits(s, w, 1.0) == pytest.approx(float(w @ s), rel=1e-12)
    alphas = np.linspace(1.0, 1e-4, 200)
    vals = [risk.cvar_bits(s, w, a) for a in alphas]
    assert np.all(np.diff(vals) <= 1e-12)
    assert vals[-1] == pytest.approx(s.min(), abs=1e-12)  # alpha below the min's weight


def test_coverage_share_counts_weight_at_or_above():
    s = np.array([0.0, 0.05, 0.2, 0.04])
    w = np.array([0.1, 0.2, 0.3, 0.4])
    assert risk.coverage_share(s, w, 0.05) == pytest.approx(0.5)


@pytest.fixture(scope="module")
def straight():
    sc = scenario_from_mapping(SHORT)
    return make_plan(sc, "straight").plan


def test_plan_metrics_report_cvar_coverage_and_unprotectable(straight):
    m = evaluate_plan(straight, exact=False)
    assert m.worst_bps_hz - 1e-12 <= m.cvar_bps_hz <= m.expected_bps_hz + 1e-12
    assert m.coverage <= m.positive_share + 1e-12
    assert 0.0 < m.unprotectable_share <= 1.0 - m.positive_share + 1e-12
    assert m.alpha == 0.5 and m.s_min == 0.05
    assert m.evaluation_set.prior == "uniform over E"
    # At alpha = 1 the CVaR is the expected secrecy.
    p1 = type(straight)(straight.scenario.replace(alpha=1.0), straight.objective, straight.q_xy_m,
                        straight.source_power_w, straight.jam_power_w)
    m1 = evaluate_plan(p1, exact=False)
    assert m1.cvar_bps_hz == pytest.approx(m1.expected_bps_hz, rel=1e-12)


def test_unprotectable_share_is_the_share_of_points_always_zero(straight):
    """Points flagged unprotectable have S = 0 under this plan (and any plan)."""
    ev = SecrecyEvaluator(straight.scenario)
    s = ev.secrecy_per_point(straight.q_xy_m, straight.source_power_w, straight.jam_power_w)
    imp = ev.impossible()
    assert imp.any() and np.all(s[imp] == 0.0)


def _with(sc: Scenario, **kw) -> Scenario:
    return sc.replace(**kw)


def test_gaussian_prior_with_small_sigma_gives_known(straight):
    sc = straight.scenario
    ev = SecrecyEvaluator(sc)
    pt = ev.points_xy_m[len(ev.points_xy_m) // 3]  # a grid point, so sigma -> 0 picks it
    known = ProblemData(sc, "known", pt).objective_value(
        straight.q_xy_m, straight.source_power_w, straight.jam_power_w)
    errs = []
    for sigma in (80.0, 20.0, 0.5):
        p = type(straight)(_with(sc, eve_prior="gaussian", eve_prior_centres_m=[list(pt)],
                                 eve_prior_sigmas_m=[sigma]),
                           "straight", straight.q_xy_m, straight.source_power_w,
                           straight.jam_power_w)
        m = evaluate_plan(p, exact=False)
        errs.append(abs(m.expected_bps_hz - known))
        assert m.evaluation_set.prior.startswith("gaussian at")
    assert errs[-1] <= 1e-9 * max(1.0, known)
    assert errs[0] >= errs[-1]


def test_mixture_and_grid_priors_weight_points(tmp_path):
    sc = scenario_from_mapping(SHORT)
    pts = np.array([[150.0, 250.0], [150.0, -250.0], [400.0, 0.0]])
    mix = _with(sc, eve_prior="mixture", eve_prior_centres_m=[[150, 250], [150, -250]],
                eve_prior_sigmas_m=[30, 30], eve_prior_weights=[3, 1])
    w = prior.weights(mix, pts)
    assert w.sum() == pytest.approx(1.0)
    assert w[0] / w[1] == pytest.approx(3.0, rel=1e-9) and w[2] < 1e-6
    f = tmp_path / "prior.csv"
    f.write_text("x_m,y_m,weight\n150,250,2\n150,-250,0\n400,0,1\n")
    g = _with(sc, eve_prior="grid", eve_prior_file=str(f))
    assert prior.weights(g, pts + 1.0) == pytest.approx([2 / 3, 0.0, 1 / 3])
    d = ProblemData(g, "expected", None)
    assert d.weights.sum() == pytest.approx(1.0) and d.weights.min() == 0.0
    assert d.point_set.endswith(f"weighted by the prior: weight grid {f}, truncated to E")


@pytest.mark.parametrize("changes, key", [
    ({"eve_prior": "gaussian", "eve_prior_centres_m": [[150, 250]], "eve_prior_sigmas_m": [0]},
     "eve_prior_sigmas_m[0]"),
    ({"eve_prior": "gaussian", "eve_prior_centres_m": [[0, 0]], "eve_prior_sigmas_m": [10]},
     "eve_prior_centres_m[0]"),
    ({"eve_prior": "gaussian", "eve_prior_centres_m": [[150, 250], [150, -250]],
      "eve_prior_sigmas_m": [10, 10]}, "eve_prior_centres_m"),
    ({"eve_prior": "mixture", "eve_prior_centres_m": [[150, 250], [150, -250]],
      "eve_prior_sigmas_m": [10, 10], "eve_prior_weights": [1, -1]}, "eve_prior_weights[1]"),
    ({"eve_prior": "mixture", "eve_prior_centres_m": [[150, 250], [150, -250]],
      "eve_prior_sigmas_m": [10, 10], "eve_prior_weights": [0, 0]}, "eve_prior_weights"),
    ({"eve_prior": "beta"}, "eve_prior"),
    ({"eve_prior": "grid"}, "eve_prior_file"),
    ({"eve_prior": "grid", "eve_prior_file": "/nonexistent/p.csv"}, "eve_prior_file"),
    ({"alpha": 0.0}, "alpha"), ({"alpha": 1.5}, "alpha"), ({"s_min": 0.0}, "s_min"),
])
def test_bad_prior_inputs_give_one_line_errors(changes, key):
    with pytest.raises(ScenarioError) as e:
        scenario_from_mapping(changes)
    msg = str(e.value)
    assert msg.startswith(key + ":") and "\n" not in msg


@pytest.mark.parametrize("body, what", [
    ("x_m,y_m,weight\n150,250,-1\n", "weight must be >= 0"),
    ("x_m,y_m,weight\n150,250,0\n400,0,0\n", "all weights are 0"),
    ("x_m,y_m,weight\n150,250\n", "needs 3 columns"),
    ("x_m,y_m,weight\n150,abc,1\n", "not numbers"),
])
def test_bad_weight_grid_files(tmp_path, body, what):
    f = tmp_path / "p.csv"
    f.write_text(body)
    with pytest.raises(ScenarioError) as e:
        scenario_from_mapping({"eve_prior": "grid", "eve_prior_file": str(f)})
    assert what in str(e.value) and str(e.value).startswith("eve_prior_file:")


# ---- the cvar and coverage objectives ---------------------------------------------------
SOLVE = Scenario(slot_s=5.0, opt_sample_points=80)


@pytest.fixture(scope="module")
def solved():
    from uavjam_ros.solver import solve

    return {obj: solve(SOLVE, obj) for obj in ("expected", "cvar", "coverage")}


@pytest.mark.parametrize("obj", ["cvar", "coverage"])
def test_risk_history_never_decreases(solved, obj):
    h = np.array(solved[obj].history)
    assert len(h) >= 2 and np.all(np.diff(h) >= -1e-12 * np.maximum(1.0, np.abs(h[:-1])))


def _on_sample(res, obj):
    d = ProblemData(SOLVE, obj, None)
    p = res.plan
    return d.objective_value(p.q_xy_m, p.source_power_w, p.jam_power_w)


def test_cvar_plan_lifts_the_worst_share_above_the_expected_plan(solved):
    """The objective value is the CVaR of the sample, recomputed here by the LP definition."""
    res = solved["cvar"]
    d = ProblemData(SOLVE, "expected", None)
    p = res.plan
    s = (np.maximum(0.0, d.rates(p.q_xy_m, p.source_power_w, p.jam_power_w)["f"]).mean(0)
         / np.log(2))
    assert res.fun == pytest.approx(cvar_lp(s, d.weights, SOLVE.alpha), abs=1e-9)
    assert res.fun >= _on_sample(solved["expected"], "cvar") - 1e-12
    assert res.success


def test_coverage_plan_reports_the_true_share(solved):
    res = solved["coverage"]
    assert res.fun >= _on_sample(solved["expected"], "coverage") - 1e-12
    m = evaluate_plan(res.plan, exact=False)
    ev = SecrecyEvaluator(SOLVE)
    s = ev.secrecy_per_point(res.plan.q_xy_m, res.plan.source_power_w, res.plan.jam_power_w)
    assert m.coverage == pytest.approx(np.count_nonzero(s >= SOLVE.s_min) / len(s), abs=1e-12)


# ---- the CLI, as a user runs it -----------------------------------------------------------
def _cli(*args):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "uavjam_ros.cli", *args], capture_output=True,
                          text=True, timeout=600)


def test_cli_cvar_plan_with_alpha_and_gaussian_prior(tmp_path):
    import json

    import yaml

    scf = tmp_path / "sc.yaml"
    scf.write_text(yaml.safe_dump({"slot_s": 5.0, "opt_sample_points": 60,
                                   "eval_grid_spacing_m": 10.0, "eve_prior": "gaussian",
                                   "eve_prior_centres_m": [[150.0, 250.0]],
                                   "eve_prior_sigmas_m": [60.0]}))
    out = tmp_path / "p.json"
    r = _cli("plan", "--scenario", str(scf), "--objective", "cvar", "--alpha", "0.3",
             "--s-min", "0.1", "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    d = json.loads(out.read_text())
    m = d["metrics"]
    assert d["objective"] == "cvar" and d["scenario"]["alpha"] == 0.3 and m["s_min"] == 0.1
    assert m["evaluation_set"]["prior"].startswith("gaussian at (150, 250) m sigma 60 m")
    assert m["worst_bps_hz"] - 1e-12 <= m["cvar_bps_hz"] <= m["expected_bps_hz"] + 1e-12
    r = _cli("evaluate", str(out), "--no-exact")
    assert r.returncode == 0, r.stderr
    assert "CVaR (mean over the worst 30 %)" in r.stdout and "gaussian at" in r.stdout
    assert "coverage (share with secrecy >= 0.1)" in r.stdout
    r = _cli("evaluate", str(out), "--no-exact", "--json")
    j = json.loads(r.stdout)
    assert j["cvar_bps_hz"] == pytest.approx(m["cvar_bps_hz"], rel=1e-12)


@pytest.mark.parametrize("args, key", [(["--alpha", "0"], "alpha"), (["--s-min", "-1"], "s_min")])
def test_cli_bad_levels_are_one_line(tmp_path, args, key):
    r = _cli("plan", "--objective", "cvar", *args, "--out", str(tmp_path / "x.json"))
    assert r.returncode == 2 and key in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


# ---- the cvar block steps in the Rockafellar-Uryasev form (solver/cvar.py) ---------------
TINY = Scenario(flight_time_s=220.0, slot_s=11.0, opt_sample_points=12, max_iterations=30)


def ru_lp(s, w, alpha):
    """max t - (1/alpha) w.u  s.t. u >= t - s, u >= 0: the RU primal with t and u written out."""
    m = len(s)
    c = np.concatenate([[-1.0], w / alpha])
    a_ub = np.hstack([np.ones((m, 1)), -np.eye(m)])
    res = linprog(c, A_ub=a_ub, b_ub=s, bounds=[(None, None)] + [(0, None)] * m, method="highs")
    assert res.status == 0
    return -res.fun


def test_cvar_rows_is_cvar_of_each_row():
    rng = np.random.default_rng(7)
    s, w = rng.random((5, 30)), rng.random(30)
    for alpha in (1.0, 0.5, 0.13):
        assert risk.cvar_rows(s, w, alpha) == pytest.approx(
            [cvar_lp(r, w / w.sum(), alpha) for r in s], abs=1e-12)


def _tiny_iterate(alpha=0.5):
    from uavjam_ros.solver.starts import initial_point

    sc = TINY.replace(alpha=alpha)
    d = ProblemData(sc, "cvar", None)
    q, pa, pu = initial_point(d, "straight/jam=0.001")
    return sc, d, q, pa, pu


def _pa_minorant_cvxpy(d, q, pa, pu, alpha):
    """The P_a step's RU program written out in cvxpy (a second implementation): Bob's
    ln(1 + a_n P_n) kept, Eve's ln(1 + b_nw P_n) replaced by its tangent at pa."""
    import cvxpy as cp

    from uavjam_ros import models
    from uavjam_ros.solver.problem import Phase

    st = d.state(q, pa, pu)
    act = d.active(st, pa, pu, Phase.TRUE) & ~d.impossible[None]
    a = models.bob_gain_per_w(pu, st["d_b"], d.c_ab, d.g0)
    b = models.eve_gain_per_w(pu[:, None], st["d_w"], d.c_aw[None], d.g0)
    p = cp.Variable(d.n, nonneg=True)
    t, u = cp.Variable(), cp.Variable(d.n_sample, nonneg=True)
    bob = cp.log(1 + cp.multiply(a, p))
    cons = [p <= d.pa_max, cp.sum(p) <= d.n * d.pa_avg]
    for i in range(d.n_sample):
        sl = np.flatnonzero(act[:, i])
        eve = np.log1p(b[sl, i] * pa[sl]) + cp.multiply(b[sl, i] / (1 + b[sl, i] * pa[sl]),
                                                        p[sl] - pa[sl])
        s_i = (cp.sum(bob[sl]) - cp.sum(eve)) / (d.n * np.log(2)) if len(sl) else 0.0
        cons.append(u[i] >= t - s_i)
    w = d.prior_weights / d.prior_weights.sum()
    prob = cp.Problem(cp.Maximize(t - (w @ u) / alpha), cons)
    prob.solve(solver=cp.CLARABEL)
    return prob.value, p.value


@pytest.mark.parametrize("alpha", [0.7, 0.9])
def test_cvar_power_step_is_the_ru_optimum_of_its_minorant(alpha):
    """The P_a step's RU value: (a) what it reports equals the RU LP (t, u written out) on its
    own per-point minorant values, (b) those values are the minorant recomputed in cvxpy's
    terms, (c) with enough columns it comes within 0.5 % of the cvxpy optimum of the same RU
    program, and with the default two it never falls below the current CVaR."""
    from uavjam_ros.solver import cvar
    from uavjam_ros.solver.power import pa_minorant, pa_step
    from uavjam_ros.solver.problem import Phase

    sc, d, q, pa, pu = _tiny_iterate(alpha)
    st = d.state(q, pa, pu)
    surr, _ = pa_minorant(d, st, pa, pu, d.active(st, pa, pu, Phase.TRUE))
    w = d.prior_weights / d.prior_weights.sum()
    f0 = d.objective_value(q, pa, pu)
    best, p_best = _pa_minorant_cvxpy(d, q, pa, pu, alpha)
    for cols in (cvar.RU_COLUMNS, 80):
        x, value, s = cvar.ru_step(d, pa, surr, lambda: pa_step(d, q, pa, pu, Phase.TRUE), cols)
        assert x is not None
        assert value == pytest.approx(ru_lp(s, w, alpha), abs=1e-10)
        # s is the minorant at the returned x (reused from its column when th = 1)
        np.testing.assert_array_equal(s, np.where(d.impossible, 0.0, surr(x) / models.LN2))
        s_true = np.maximum(0.0, d.rates(q, x, pu)["f"]).mean(0) / np.log(2)
        assert np.all(s <= s_true + 1e-12)           # a minorant of the clipped secrecy
        assert f0 - 1e-12 <= value <= best + 1e-7     # monotone, and feasible for cvxpy's program
        assert np.all(x >= 0) and x.max() <= d.pa_max and x.sum() <= d.n * d.pa_avg * (1 + 1e-12)
    # the segment-wise column generation stops within 0.5 % of the exact step optimum here
    # (0.28 % measured: 0.0049734 against cvxpy's 0.0049872 at alpha 0.7)
    assert value >= best * (1 - 5e-3)
    # at the iterate the minorant is tight: its CVaR is the objective
    assert risk.cvar_bits(np.where(d.impossible, 0, surr(pa) / np.log(2)), w,
                          alpha) == pytest.approx(f0, abs=1e-12)


def test_power_steps_under_new_weights_match_a_fresh_problem():
    """The P_a and P_u steps keep their weight-independent terms with the iterate's state
    (ProblemData.state_terms): a step under other weights after one that filled them gives
    the same powers as the step on a fresh ProblemData, and the steps' own closed forms
    (Alice: k / (s + lam) - 1 / alpha, clipped; the P_u gradient's terms written out)."""
    from uavjam_ros.solver.power import pa_step, pu_step
    from uavjam_ros.solver.problem import Phase

    sc, d, q, pa, pu = _tiny_iterate(0.5)
    rng = np.random.default_rng(3)
    w2 = rng.uniform(0.0, 1.0, d.prior_weights.size)
    for step in (pa_step, pu_step):
        d.weights = d.prior_weights.copy()
        step(d, q, pa, pu, Phase.TRUE)  # fills the state's terms
        d.weights = w2
        got = step(d, q, pa, pu, Phase.TRUE)
        fresh = ProblemData(sc, "cvar", None)
        fresh.weights = w2
        np.testing.assert_array_equal(got, step(fresh, q, pa, pu, Phase.TRUE))
    # the P_u step's KKT conditions from the scenario's formulas: at the returned powers the
    # minorant's slope is one multiplier on the slots strictly inside (0, peak)
    st = d.state(q, pa, pu)
    act = d.active(st, pa, pu, Phase.TRUE)
    wmat = w2[None] * act
    u_b, u_w = d.g0 / st["d_b"], d.g0 / st["d_w"]
    a_b = 1.0 + models.BOB_BOUND_FACTOR * d.c_ab * pa
    a_w = 1.0 + d.c_aw[None] * pa[:, None]
    k = wmat.sum(axis=1)
    s = k * u_b / (1.0 + u_b * pu) + (wmat * u_w / (a_w + u_w * pu[:, None])).sum(axis=1)
    x = got
    slope = k * u_b / (a_b + u_b * x) + (wmat * u_w / (1.0 + u_w * x[:, None])).sum(1) - s
    inside = (x > 1e-9 * d.pu_max) & (x < d.pu_max * (1 - 1e-9))
    assert inside.sum() >= 2
    np.testing.assert_allclose(slope[inside], np.median(slope[inside]), rtol=1e-6, atol=1e-12)


def test_cvar_at_alpha_one_is_the_expected_plan():
    from uavjam_ros.solver import solve

    one = solve(TINY.replace(alpha=1.0), "cvar")
    exp = solve(TINY, "expected")
    assert one.fun == pytest.approx(exp.fun, rel=1e-9)
    assert np.all(np.diff(one.history) >= -1e-12)


def test_cvar_plan_metric_is_the_lp_cvar_on_the_grid(solved):
    """The plan's cvar_bps_hz (evaluation grid, prior weights) against the LP definition."""
    res = solved["cvar"]
    ev = SecrecyEvaluator(SOLVE)
    s = ev.secrecy_per_point(res.plan.q_xy_m, res.plan.source_power_w, res.plan.jam_power_w)
    w = np.asarray(ev.weights, float)
    m = evaluate_plan(res.plan, exact=False)
    assert m.cvar_bps_hz == pytest.approx(cvar_lp(s, w / w.sum(), SOLVE.alpha), abs=1e-9)
