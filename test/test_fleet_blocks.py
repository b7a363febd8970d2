"""The fleet's block steps of `cvar`, `worst` and `paper` (issue 18 item 2), each on its own.

Each (objective, block) step of a fleet (K = 2) is compared with an independent cvxpy
formulation of the same SCA surrogate (test/fleetref.py, written from MODEL.md section 8 and
docs/SOLVER.md) on a tiny problem: N = 6 slots of 40 s on the Table I geometry, two vehicles
60 m apart, 8-14 Eve points, at an iterate with uneven powers, one silent slot (P_a = 0) and
bent paths. Tolerances as in test_block_steps.py (TOL_ABS + TOL_REL |v|).
"""
from __future__ import annotations

import numpy as np
import pytest

import blockref as br
import fleetref as fr
from uavjam_ros import baselines
from uavjam_ros.objectives import Objective
from uavjam_ros.planfile import check_fleet_constraints
from uavjam_ros.scenario import Scenario
from uavjam_ros.solver import ascent, cvar, fleet, power, worst
from uavjam_ros.solver.fleet import FleetData
from uavjam_ros.solver.problem import Phase

TOL_ABS, TOL_REL = 1e-9, 1e-7
UAVS = [{"uav_start_m": [-100.0, 100.0], "uav_end_m": [500.0, 100.0]},
        {"uav_start_m": [-100.0, 160.0], "uav_end_m": [500.0, 160.0]}]
SC = Scenario(flight_time_s=240.0, slot_s=40.0, opt_sample_points=8).replace(uavs=UAVS)
#: Every point of E protectable (the guard around Alice covers where Eve always wins).
SC_ALL = SC.replace(guard_alice_m=400.0, opt_sample_points=14)


def iterate(sc):
    """A feasible, generic fleet iterate: uneven powers, a silent slot (3), bent paths."""
    n = sc.n_slots
    q = np.stack([baselines.straight_path(sc.vehicle(k)) for k in range(sc.k)])
    bend = np.sin(np.pi * np.arange(1, n) / n)
    q[0, :-1, 1] += 15.0 * bend
    q[1, :-1, 1] -= 10.0 * bend
    q[1, :-1, 0] += 12.0 * bend
    pa = sc.source_power_avg_w * np.array([1.3, 0.6, 1.1, 0.0, 1.4, 1.2])
    pu = np.array([[2e-4, 5e-5, 1e-4, 3e-4, 0.0, 1.5e-4],
                   [1e-4, 2.5e-4, 0.0, 1e-4, 6e-5, 3e-4]])
    assert check_fleet_constraints(sc, q, pa, pu).ok
    return q, pa, pu


def setup(objective, sc=SC):
    d = FleetData(sc, objective, None)
    q, pa, pu = iterate(sc)
    return d, (q, pa, pu), fr.FleetCase(sc, d.points.copy(), d.prior_weights.copy(), q, pa, pu)


def close(a, b):
    return abs(a - b) <= TOL_ABS + TOL_REL * max(abs(a), abs(b))


def _block_point(blk, x):
    return {"pa": x[1], "pu": x[2], "q": x[0]}[blk]


def _with(blk, x, new):
    return {"pa": (x[0], new, x[2]), "pu": (x[0], x[1], new), "q": (new, x[1], x[2])}[blk]


def test_fleet_reference_minorants_are_tight_lower_bounds_and_the_solvers():
    """The reference: every block's surrogate equals the fleet's S per-slot terms at the
    iterate and lies below the true secrecy at random feasible points; the solver's per-point
    minorants (power.pa_minorant, power.pu_minorant, fleet.q_surrogate_all) give the same
    values as the reference's at those points."""
    d, (q, pa, pu), c = setup(Objective.EXPECTED)
    st = d.state(q, pa, pu)
    act = c.active()
    assert np.array_equal(act, d.active(st, pa, pu, Phase.TRUE))
    s_true = c.secrecy_bits(q, pa, pu) * br.LN2
    pk = c.peaks()[:, None]
    assert np.allclose(c.pa_surrogate(pa), s_true, atol=1e-12)
    assert np.allclose(c.pu_surrogate(pu / pk), s_true, atol=1e-12)
    assert np.allclose(c.q_surrogate(q / br.L_M), s_true, atol=1e-12)
    s_pa = power.pa_minorant(d, st, pa, pu, act)[0]
    s_pu = power.pu_minorant(d, st, pa, pu, act)[0]
    terms = fleet.q_terms(d, q, pa, pu, st)
    rng = np.random.default_rng(5)
    for _ in range(20):
        p = rng.uniform(0, SC.source_power_peak_w, SC.n_slots)
        p *= min(1.0, SC.n_slots * SC.source_power_avg_w / p.sum())
        assert np.all(c.pa_surrogate(p) <= c.secrecy_bits(q, p, pu) * br.LN2 + 1e-12)
        assert np.allclose(s_pa(p), c.pa_surrogate(p), rtol=1e-10, atol=1e-13)
        j = rng.uniform(0, 1, (2, SC.n_slots)) * pk
        assert np.all(c.pu_surrogate(j / pk) <= c.secrecy_bits(q, pa, j) * br.LN2 + 1e-12)
        assert np.allclose(s_pu(j / pk), c.pu_surrogate(j / pk), rtol=1e-10, atol=1e-13)
        qq = q + np.concatenate([rng.uniform(-8, 8, (2, SC.n_slots - 1, 2)),
                                 np.zeros((2, 1, 2))], axis=1)
        ref = np.array(c.q_surrogate(qq / br.L_M))
        assert np.all(ref <= c.secrecy_bits(qq, pa, pu) * br.LN2 + 1e-12)
        assert np.allclose(fleet.q_surrogate_all(d, qq, terms, act), ref, rtol=1e-10,
                           atol=1e-13)


# -- cvar ------------------------------------------------------------------------------------
CVAR_STEPS = {"pa": cvar.pa_step_cvar, "pu": cvar.pu_step_cvar,
              "q": lambda d, q, pa, pu, ph: cvar.q_step_cvar(d, q, pa, pu, br.RHO_Q, ph)}
#: As test_block_steps.CVAR_GAP: the share of the possible RU gain two columns may leave.
CVAR_GAP = 0.1


@pytest.mark.parametrize("sc", [SC.replace(alpha=0.7), SC_ALL.replace(alpha=0.5)],
                         ids=["table1", "all-protectable"])
@pytest.mark.parametrize("blk", ["pa", "pu", "q"])
def test_fleet_cvar_step_is_monotone_and_near_the_cvxpy_ru_optimum(sc, blk):
    """The fleet's cvar column generation (the RU form over the fleet's minorant, the fleet's
    `expected` block step as the oracle): its RU value never falls below the current CVaR,
    never exceeds cvxpy's optimum of the RU program, reaches within CVAR_GAP of it, and is
    a real step."""
    d, x, c = setup(Objective.CVAR, sc)
    imp = d.impossible
    new = CVAR_STEPS[blk](d, *x, Phase.TRUE)
    assert check_fleet_constraints(sc, *_with(blk, x, new)).ok
    got = fr.block_value(c, blk, "cvar", new, alpha=sc.alpha, impossible=imp)
    cur = fr.block_value(c, blk, "cvar", _block_point(blk, x), alpha=sc.alpha, impossible=imp)
    opt, _ = fr.solve_block(c, blk, "cvar", alpha=sc.alpha, impossible=imp)
    assert cur == pytest.approx(d.objective_value(*x), abs=1e-12)  # tight at the iterate
    assert cur - 1e-12 <= got <= opt + TOL_ABS + TOL_REL * abs(opt), (cur, got, opt)
    assert got >= opt - CVAR_GAP * (opt - cur), (got, opt, cur)
    assert got > cur + 1e-6


# -- every block of every new objective makes a step -------------------------------------------
@pytest.mark.parametrize("objective", [Objective.CVAR, Objective.WORST, Objective.PAPER])
def test_every_fleet_block_makes_a_step(objective):
    """Through the ascent's own dispatch (ascent.BLOCKS), each block, from the same fleet
    iterate, moves the point, keeps every constraint and raises the true objective."""
    sc = SC_ALL if objective == Objective.WORST else SC.replace(alpha=0.7)
    d, x, _ = setup(objective, sc)
    f = d.objective_value(*x)
    assert f > 0
    for name, block in ascent.BLOCKS:
        cand = block(d, *x, Phase.TRUE)
        assert ascent.moved(x, cand), (objective, name)
        assert check_fleet_constraints(sc, *cand).ok
        fc = d.objective_value(*cand)
        assert fc > f + 1e-9, (objective, name, f, fc)


# -- worst -----------------------------------------------------------------------------------
WORST_STEPS = {"pa": worst.pa_step_worst, "pu": worst.pu_step_worst,
               "q": lambda d, q, pa, pu, ph: worst.q_step_worst_fleet(d, q, pa, pu, br.RHO_Q,
                                                                      ph)}


@pytest.mark.parametrize("blk", ["pa", "pu", "q"])
def test_fleet_worst_step_reaches_the_cvxpy_optimum_of_its_surrogate(blk):
    """The minimum of the per-point surrogates over all 14 points (the cutting planes start
    with 8): the step's point, scored by the reference, reaches cvxpy's optimum of the full
    epigraph (all K x N powers in one, all paths in one with the tangent separation)."""
    d, x, c = setup(Objective.WORST, SC_ALL)
    assert d.n_impossible == 0 and len(d.points) == 14
    prox = br.RHO_Q if blk == "q" else 0.0
    new = WORST_STEPS[blk](d, *x, Phase.TRUE)
    assert check_fleet_constraints(SC_ALL, *_with(blk, x, new)).ok
    opt, _ = fr.solve_block(c, blk, "min", proximal=prox)
    got = fr.block_value(c, blk, "min", new, proximal=prox)
    cur = fr.block_value(c, blk, "min", _block_point(blk, x), proximal=prox)
    assert close(got, opt), (got, opt, got - opt)
    assert got > cur + 1e-6


# -- paper -----------------------------------------------------------------------------------
def test_fleet_paper_power_steps_are_the_exact_optimum():
    """paper with the fleet's summed jamming at Bob: the P_a step is the exact concave
    optimum (scipy's SLSQP on the rate by numerical integration does no better), the P_u
    step of all vehicles is 0 (jamming only lowers R_paper)."""
    d, (q, pa, pu), c = setup(Objective.PAPER)
    y_e = 10 ** (SC.eve_mean_gain_db / 10)
    h_b = c.c_ab / (c.j_b(q, pu) + 1.0)

    def rate(p):
        return np.mean([br.paper_rate_bits_quad(h_b[n], p[n], y_e) for n in range(c.n)])

    assert d.objective_value(q, pa, pu) == pytest.approx(rate(pa), abs=1e-10)
    new = power.pa_step(d, q, pa, pu, Phase.TRUE)
    assert rate(new) >= br.paper_pa_best_slsqp(rate, pa, SC, c.n) - 1e-9
    assert rate(new) > rate(pa) + 1e-6
    jam = fleet.pu_step_fleet(d, q, new, pu, Phase.TRUE)
    assert jam.shape == pu.shape and np.all(jam == 0.0)


def test_fleet_paper_path_step_ascends_the_cvxpy_tangent_optimum():
    """paper's path step: max over all paths (the tangent separation included) of the
    tangent of R_paper in each vehicle's D_lin,k (dR/dD_k from MODEL.md section 5 through
    h_b = c_ab / (J_b + 1)), with the proximal term, then the halving line search on the
    segment to it (the true objective must rise)."""
    d, (q, pa, pu), c = setup(Objective.PAPER)
    y_e = 10 ** (SC.eve_mean_gain_db / 10)
    jb = c.j_b(q, pu)
    h_b = c.c_ab / (jb + 1.0)
    dr_dh = pa * (1 - np.exp(-h_b / y_e)) / ((1 + h_b * pa) * br.LN2)
    d0 = c.d_b(q) / br.L_M ** 2
    dr_dd = dr_dh * c.c_ab / (jb + 1.0) ** 2 * pu * c.g0 / (d0 * br.L_M ** 2) ** 2 * br.L_M ** 2
    qs0, bob = q / br.L_M, c.bob / br.L_M

    def value(qs, lib):
        tot = 0
        for k in range(c.k):
            dlin = lib.sum1(lib.mul(2 * (qs0[k] - bob), qs[k] - qs0[k]))
            tot = tot + dr_dd[k] @ dlin
        return tot

    import cvxpy as cp

    x = [cp.Variable((c.n, 2)) for _ in range(c.k)]
    obj = value(x, br.CP) - br.RHO_Q / 2 * sum(cp.sum_squares(x[k] - qs0[k]) for k in range(2))
    prob = cp.Problem(cp.Maximize(obj), c.q_limits(x))
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    new = fleet.q_step_paper_fleet(d, q, pa, pu, br.RHO_Q, Phase.TRUE)
    x_opt = np.stack([v.value for v in x])
    # The line search halves the step until the paths pass the constraint check (the
    # conic point sits on the speed limit, within round-off of it) and the true objective
    # rises: the point is q + 2^-j (x_opt - q).
    gaps = [np.abs(new / br.L_M - (qs0 + 0.5 ** j * (x_opt - qs0)))[:, :-1].max()
            for j in range(20)]
    j = int(np.argmin(gaps))
    print("paper path step: 2^-%d of the cvxpy step, %.3g m off" % (j, gaps[j] * br.L_M))
    # (the proximal weight is tiny, so the optimum's position is known only to ~1 cm from
    # either solver's 1e-8..1e-10 gaps; its value, and which halving it is, precisely)
    assert gaps[j] * br.L_M < 0.05 and sorted(gaps)[1] * br.L_M > 10.0, gaps
    qn = new / br.L_M
    at_j = qs0 + 0.5 ** j * (x_opt - qs0)
    assert close(value(qn, br.NP) - br.RHO_Q / 2 * float(np.sum((qn - qs0) ** 2)),
                 value(at_j, br.NP) - br.RHO_Q / 2 * float(np.sum((at_j - qs0) ** 2)))
    assert check_fleet_constraints(SC, new, pa, pu).ok
    assert d.objective_value(new, pa, pu) > d.objective_value(q, pa, pu) + 1e-9
