"""Every block step of every objective, on its own (issue 17 item 1).

Each (objective, block) step is compared with an independent cvxpy formulation of the same
SCA surrogate (test/blockref.py, written from MODEL.md and docs/SOLVER.md) on a tiny problem:
N = 6 slots of 40 s on the Table I geometry, 8-14 Eve points, at an iterate with uneven
powers, one silent slot (P_a = 0) and a bent path.

Tolerance of the value comparisons: TOL_ABS + TOL_REL |v| with TOL_REL = 1e-7. The
separable P_a / P_u steps solve their optimality conditions to 1e-12 relative, the solver's
conic steps stop at Clarabel gaps of 1e-8, cvxpy's here at 1e-10, and the solver keeps
1e-5 m inside the ellipse and 1e-9 inside the speed limit; the measured differences are
1e-12 (powers) and 2e-10 (paths). A wrong term, sign, weight or a missing constraint moves
these values by 1e-4 or more.
"""
import math

import numpy as np
import pytest

import blockref as br
from uavjam_ros import baselines, risk
from uavjam_ros.objectives import Objective
from uavjam_ros.planfile import check_constraints
from uavjam_ros.scenario import Scenario
from uavjam_ros.solver import ascent, cvar, power, trajectory, worst
from uavjam_ros.solver.problem import Phase, ProblemData

TOL_ABS, TOL_REL = 1e-9, 1e-7
SC = Scenario(flight_time_s=240.0, slot_s=40.0, opt_sample_points=8)
#: Every point of E protectable (the guard around Alice covers where Eve always wins).
SC_ALL = SC.replace(guard_alice_m=400.0, opt_sample_points=14)
EVE = (400.0, 160.0)   # where the iterate gives Eve S > 0


def iterate(sc):
    """A feasible, generic iterate: uneven powers, a silent slot (3), a bent path."""
    n = sc.n_slots
    q = baselines.straight_path(sc)
    q[:-1, 1] += 15.0 * np.sin(np.pi * np.arange(1, n) / n)
    pa = sc.source_power_avg_w * np.array([1.3, 0.6, 1.1, 0.0, 1.4, 1.2])
    pu = np.array([2e-4, 5e-5, 1e-4, 3e-4, 0.0, 1.5e-4])
    assert check_constraints(sc, q, pa, pu).ok
    return q, pa, pu


def setup(objective, sc=SC):
    d = ProblemData(sc, objective, EVE if objective == Objective.KNOWN else None)
    q, pa, pu = iterate(sc)
    return d, (q, pa, pu), br.Case(sc, d.points.copy(), d.prior_weights.copy(), q, pa, pu)


def close(a, b):
    return abs(a - b) <= TOL_ABS + TOL_REL * max(abs(a), abs(b))


#: The block steps the ascent dispatches, by (objective, block).
def _steps(objective):
    if objective == Objective.WORST:
        return {"pa": worst.pa_step_worst, "pu": worst.pu_step_worst,
                "q": lambda d, q, pa, pu, ph: worst.q_step_worst(d, q, pa, pu, br.RHO_Q, ph)}
    return {"pa": power.pa_step, "pu": power.pu_step,
            "q": lambda d, q, pa, pu, ph: trajectory.q_step(d, q, pa, pu, br.RHO_Q, ph)}


def _block_point(blk, x):
    return {"pa": x[1], "pu": x[2], "q": x[0]}[blk]


def test_reference_minorants_are_tight_lower_bounds():
    """The reference itself: every block's surrogate equals S's per-slot terms at the iterate
    (tight) and lies below the true secrecy at random feasible points (a minorant)."""
    d, (q, pa, pu), c = setup(Objective.EXPECTED)
    act = c.active()
    assert np.array_equal(act, d.active(d.state(q, pa, pu), pa, pu, Phase.TRUE))
    s_true = c.secrecy_bits(q, pa, pu) * br.LN2
    assert np.allclose(c.pa_surrogate(pa), s_true, atol=1e-12)
    assert np.allclose(c.pu_surrogate(pu / SC.uav_power_peak_w), s_true, atol=1e-12)
    assert np.allclose(c.q_surrogate(q / br.L_M), s_true, atol=1e-12)
    rng = np.random.default_rng(3)
    for _ in range(30):
        p = rng.uniform(0, SC.source_power_peak_w, SC.n_slots)
        p *= min(1.0, SC.n_slots * SC.source_power_avg_w / p.sum())
        assert np.all(c.pa_surrogate(p) <= c.secrecy_bits(q, p, pu) * br.LN2 + 1e-12)
        j = rng.uniform(0, SC.uav_power_peak_w, SC.n_slots)
        assert np.all(c.pu_surrogate(j / SC.uav_power_peak_w)
                      <= c.secrecy_bits(q, pa, j) * br.LN2 + 1e-12)
        qq = q + np.vstack([rng.uniform(-8, 8, (SC.n_slots - 1, 2)), [[0.0, 0.0]]])
        assert np.all(np.array(c.q_surrogate(qq / br.L_M))
                      <= c.secrecy_bits(qq, pa, pu) * br.LN2 + 1e-12)


CVXPY_CASES = [(Objective.EXPECTED, SC), (Objective.KNOWN, SC), (Objective.WORST, SC_ALL)]


@pytest.mark.parametrize("objective,sc", CVXPY_CASES, ids=lambda v: str(v)[:12])
@pytest.mark.parametrize("blk", ["pa", "pu", "q"])
def test_step_reaches_the_cvxpy_optimum_of_its_surrogate(objective, sc, blk):
    """expected / known: the weighted mean of the per-point surrogates; worst: their minimum
    (the cutting planes must end at the full epigraph's optimum: 14 points, 8 in the first
    round). The step's point, scored by the reference, reaches cvxpy's optimum."""
    d, x, c = setup(objective, sc)
    kind = "min" if objective == Objective.WORST else "mean"
    # The Q steps carry a proximal rho/2 |q - q0|^2 (100 m units) on the objective they
    # minimize: N times the mean for expected / known, the epigraph variable for worst.
    prox = (br.RHO_Q if kind == "min" else br.RHO_Q / c.n) if blk == "q" else 0.0
    new = _steps(objective)[blk](d, *x, Phase.TRUE)
    assert check_constraints(sc, *({"pa": (x[0], new, x[2]), "pu": (x[0], x[1], new),
                                    "q": (new, x[1], x[2])}[blk])).ok
    opt, _ = br.solve_block(c, blk, kind, proximal=prox)
    got = br.block_value(c, blk, kind, new, proximal=prox)
    cur = br.block_value(c, blk, kind, _block_point(blk, x), proximal=prox)
    assert close(got, opt), (got, opt, got - opt)
    assert got > cur + 1e-6  # and it is a real step on this case


def test_power_steps_reach_the_cvxpy_point():
    """P_a and P_u are strictly concave in every slot with an active point: the point too."""
    d, x, c = setup(Objective.EXPECTED)
    act = c.active()
    for blk, step, scale in (("pa", power.pa_step, SC.source_power_peak_w),
                             ("pu", power.pu_step, SC.uav_power_peak_w)):
        _, p_opt = br.solve_block(c, blk, "mean")
        if blk == "pu":
            p_opt = p_opt * SC.uav_power_peak_w
        live = act.any(axis=1) & (x[1] > 0)
        new = step(d, *x, Phase.TRUE)
        assert np.allclose(new[live], p_opt[live], atol=1e-5 * scale), (new, p_opt)


def _coverage_weights(c):
    """Independently: pi times the slope of the logistic sigma((S - s_min) / (s_min / 4)) at
    the iterate, 0 where no plan can protect (S = 0 always), normalized."""
    s = c.secrecy_bits(c.q, c.pa, c.pu)
    z = (s - c.sc.s_min) / (c.sc.s_min / 4)
    g = 1.0 / (1.0 + np.exp(-z))
    return g * (1 - g) / (c.sc.s_min / 4) * c.pi


@pytest.mark.parametrize("blk", ["pa", "pu", "q"])
def test_coverage_step_is_the_weighted_expected_step(blk):
    """coverage's step (before the ascent's halving) maximizes the weighted mean of the
    surrogates with the logistic's slope weights: cvxpy's optimum with weights computed here."""
    d, x, c = setup(Objective.COVERAGE)
    d.set_step_weights(*x, Phase.TRUE)
    w = np.where(d.impossible, 0.0, _coverage_weights(c))
    w = w / w.sum()
    assert np.allclose(d.weights, w, rtol=1e-12, atol=1e-15)
    prox = br.RHO_Q / c.n if blk == "q" else 0.0
    new = _steps(Objective.EXPECTED)[blk](d, *x, Phase.TRUE)
    # Points whose weight is below 1e-7 of the largest (the logistic's tails) make cvxpy's
    # problem badly scaled: they are left out, and the step, optimal for all the points, may
    # then be below cvxpy's optimum by at most their weight times the spread of their values.
    keep = w > 1e-7 * w.max()
    full = c
    c = br.Case(c.sc, c.pts[keep], w[keep], c.q, c.pa, c.pu)
    opt, x_opt = br.solve_block(c, blk, "mean", pi=w[keep], proximal=prox)
    got = br.block_value(c, blk, "mean", new, pi=w[keep], proximal=prox)
    surr = {"pa": full.pa_surrogate, "pu": lambda p: full.pu_surrogate(p / SC.uav_power_peak_w),
            "q": lambda p: np.array(full.q_surrogate(p / br.L_M))}[blk]
    pt_opt = x_opt * {"pa": 1.0, "pu": SC.uav_power_peak_w, "q": br.L_M}[blk]
    slack = float(w[~keep] @ np.abs(surr(new) - surr(pt_opt))[~keep])
    assert got <= opt + TOL_ABS + TOL_REL * abs(opt)
    assert got >= opt - slack - TOL_ABS - TOL_REL * abs(opt), (got, opt, slack)


CVAR_STEPS = {"pa": cvar.pa_step_cvar, "pu": cvar.pu_step_cvar,
              "q": lambda d, q, pa, pu, ph: cvar.q_step_cvar(d, q, pa, pu, br.RHO_Q, ph)}


@pytest.mark.parametrize("sc", [SC.replace(alpha=0.7), SC_ALL.replace(alpha=0.5)],
                         ids=["table1", "all-protectable"])
@pytest.mark.parametrize("blk", ["pa", "pu", "q"])
def test_cvar_step_is_monotone_and_near_the_cvxpy_ru_optimum(sc, blk):
    """cvar's column generation is not an exact step (docs/SOLVER.md): its RU value (CVaR of
    the surrogates) never falls below the current CVaR, never exceeds cvxpy's optimum of the
    RU program, and reaches within CVAR_GAP of it."""
    d, x, c = setup(Objective.CVAR, sc)
    imp = d.impossible
    new = CVAR_STEPS[blk](d, *x, Phase.TRUE)
    got = br.block_value(c, blk, "cvar", new, alpha=sc.alpha, impossible=imp)
    cur = br.block_value(c, blk, "cvar", _block_point(blk, x), alpha=sc.alpha, impossible=imp)
    opt, _ = br.solve_block(c, blk, "cvar", alpha=sc.alpha, impossible=imp)
    assert cur == pytest.approx(d.objective_value(*x), abs=1e-12)  # tight at the iterate
    assert cur - 1e-12 <= got <= opt + TOL_ABS + TOL_REL * abs(opt)
    assert got >= opt - CVAR_GAP * (opt - cur), (got, opt, cur)


#: Share of the possible RU gain (cvxpy optimum minus the current CVaR) that two columns may
#: leave: measured 5.0 % (P_u, Table I, alpha 0.7) and 4.0 % (Q) at most on these six cases;
#: the other four reach the optimum to 3e-8 of the gain.
CVAR_GAP = 0.1


def test_paper_power_steps_are_the_exact_optimum():
    """paper: the P_a step is the exact concave optimum of R_paper (scipy's SLSQP on the rate
    by numerical integration does no better), the P_u step is 0 (jamming only lowers it)."""
    d, (q, pa, pu), c = setup(Objective.PAPER)
    y_e = 10 ** (SC.eve_mean_gain_db / 10)
    d_b = c.d_b(q)
    h_b = c.c_ab / (pu * c.g0 / d_b + 1.0)

    def rate(p):
        return np.mean([br.paper_rate_bits_quad(h_b[n], p[n], y_e) for n in range(c.n)])

    new = power.pa_step(d, q, pa, pu, Phase.TRUE)
    assert rate(new) >= br.paper_pa_best_slsqp(rate, pa, SC, c.n) - 1e-9
    assert rate(new) > rate(pa) + 1e-6
    assert np.all(power.pu_step(d, q, new, pu, Phase.TRUE) == 0.0)


# -- every block of every objective makes a step ---------------------------------------
@pytest.mark.parametrize("objective", list(Objective)[:6])
def test_every_block_makes_a_step(objective):
    """Through the ascent's own dispatch (ascent.BLOCKS), each block, from the same iterate,
    moves the point and raises the true objective on this case (the paper's Q step too:
    the iterate jams, so the path matters)."""
    sc = SC_ALL if objective == Objective.WORST else SC.replace(alpha=0.7)
    d, x, _ = setup(objective, sc)
    f = d.objective_value(*x)
    assert f > 0
    for name, block in ascent.BLOCKS:
        if objective == Objective.COVERAGE:
            d.set_step_weights(*x, Phase.TRUE)
        cand = block(d, *x, Phase.TRUE)
        assert ascent.moved(x, cand), (objective, name)
        if objective == Objective.COVERAGE:
            cand = ascent._backtrack(d, x, cand, f, Phase.TRUE)
        assert check_constraints(sc, *cand).ok
        fc = d.objective_value(*cand)
        assert fc > f + 1e-9, (objective, name, f, fc)


def test_a_step_that_returns_none_is_an_error(monkeypatch):
    """None is "not implemented" (a bug), not "no improvement": the ascent raises."""
    from uavjam_ros.errors import SolveError

    d, x, _ = setup(Objective.WORST, SC_ALL)
    monkeypatch.setattr(ascent, "q_step_worst", lambda *a: None)
    with pytest.raises(ascent.BlockStepError, match="trajectory step of objective worst"):
        ascent.ascent(d, ("test", x), None, None, "test", max_iterations=2)
    assert issubclass(ascent.BlockStepError, SolveError)


def test_a_step_that_cannot_improve_keeps_the_point():
    """paper: once P_u = 0 the path does not matter; its Q step returns the same path, and
    the run records that the trajectory block never moved."""
    d, x, _ = setup(Objective.PAPER)
    q = x[0]
    assert trajectory.q_step_paper(d, q, x[1], np.zeros(SC.n_slots), br.RHO_Q, Phase.TRUE) is q
    run = ascent.ascent(d, ("test", x), None, None, "test", max_iterations=5)
    assert run.moves["jam_power"] >= 1 and run.moves["trajectory"] == 0
    assert math.isfinite(run.f)


def test_cvar_value_matches_risk_module():
    """The reference's CVaR (definition) and risk.cvar_bits agree (the cvar tests' scale)."""
    rng = np.random.default_rng(1)
    s, w = rng.random(9), rng.random(9)
    w /= w.sum()
    for a in (0.3, 0.5, 0.7):
        assert br.cvar_bits_brute(s, w, a) == pytest.approx(risk.cvar_bits(s, w, a), abs=1e-12)
