"""The certified upper bound (uavjam_ros/bound.py) against independent computations: values of
random states inside a box, of random feasible plans, of a brute-force optimum on a tiny
case, and of the solver's plans."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from uavjam_ros import bound
from uavjam_ros.geometry import scenario_ellipse_slack_m
from uavjam_ros.planfile import check_constraints
from uavjam_ros.region import RegionGeometry
from uavjam_ros.scenario import load_scenario

EVE = np.array([[350.0, 0.0]])


def tiny(n_slots: int):
    """Table I flown in n_slots long slots (so a path has n_slots - 1 free positions)."""
    return load_scenario(None, {"flight_time_s": 300.0, "slot_s": 300.0 / n_slots})


def some_points(sc, m=40, seed=3):
    pts = RegionGeometry.of(sc).optimization_sample(300)
    idx = np.random.default_rng(seed).choice(len(pts), m, replace=False)
    w = np.random.default_rng(seed + 1).uniform(0.5, 1.5, m)
    return pts[idx], w / w.sum()


def plan_value(sc, pts, w, q, pa, pu):
    """(1/N) sum_n sum_w pi_w max(0, R_b - R_e(w)): the objective, from models directly."""
    return float(np.mean(bound.SlotProblem(sc, pts, w).value(q, pa, pu)))


def random_plan(sc, rng):
    """A random feasible plan: positions by rejection inside the reachable sets, powers
    scaled to their average limits."""
    n, step = sc.n_slots, sc.step_m
    for _ in range(1000):  # a path that runs into a dead end is drawn again
        q = [sc.q0_m]
        for i in range(n - 1):
            for _ in range(200):
                r = step * np.sqrt(rng.uniform())
                t = rng.uniform(0, 2 * np.pi)
                c = q[-1] + r * np.array([np.cos(t), np.sin(t)])
                if (np.linalg.norm(c - sc.qf_m) <= step * (n - 1 - i)
                        and scenario_ellipse_slack_m(sc, c[None])[0] >= 0):
                    q.append(c)
                    break
            else:
                break
        if len(q) == n:
            break
    else:
        raise AssertionError("no feasible path found")
    q = np.array(q[1:] + [sc.qf_m])
    pa = rng.uniform(0, 1, n) * sc.source_power_peak_w
    pa *= min(1.0, sc.source_power_avg_w / pa.mean())
    pu = sc.uav_power_peak_w * 10.0 ** rng.uniform(-6, 0, n)
    pu *= min(1.0, sc.uav_power_avg_w / pu.mean())
    assert check_constraints(sc, q, pa, pu).ok
    return q, pa, pu


def test_box_upper_is_above_1000_random_states_in_the_box():
    sc = tiny(3)
    pts, w = some_points(sc)
    sp = bound.SlotProblem(sc, pts, w, lam_a=0.08, lam_u=2.0)
    rng = np.random.default_rng(0)
    for _ in range(6):
        x0, y0 = rng.uniform(-100, 400), rng.uniform(-150, 250)
        size = rng.uniform(1, 80)
        u0 = rng.choice([0.0, 1e-6])
        u1 = u0 + 10 ** rng.uniform(-6, -1.5)
        box = np.array([x0, x0 + size, y0, y0 + size, u0, u1])
        ub = sp.box_upper(box[None])[0]
        q = np.column_stack([rng.uniform(box[0], box[1], 1000), rng.uniform(box[2], box[3], 1000)])
        pa = rng.uniform(0, sc.source_power_peak_w, 1000)
        pu = rng.uniform(u0, u1, 1000)
        v = sp.value(q, pa, pu)
        assert v.max() <= ub
        best, p_best = sp.state_value(q[:50], pu[:50])
        # the P_a maximization from below: a value its P_a reaches, near the best sampled one
        assert np.allclose(best, sp.value(q[:50], p_best, pu[:50]), atol=1e-12)
        assert np.all(best >= sp.value(q[:50], pa[:50], pu[:50]) - 2e-3)


def random_box(rng, sc, small=False):
    """A box [x0, x1, y0, y1, u0, u1] in the ellipse's region: 0.1-100 m and P_u ranges from
    1e-7 W wide to the whole peak, or when small 0.1-1 m and 0.01-1 % of P_u in 1e-6-1e-3."""
    x0, y0 = rng.uniform(-100, 450), rng.uniform(-200, 300)
    if small:
        size, u0 = 10 ** rng.uniform(-1, 0), 10 ** rng.uniform(-6, -3)
        u1 = u0 * (1 + 10 ** rng.uniform(-4, -2))
    else:
        size, u0 = 10 ** rng.uniform(-1, 2), rng.choice([0.0, 1e-6, 1e-5, 1e-4])
        u1 = min(u0 + 10 ** rng.uniform(-7, -1.4), sc.uav_power_peak_w)
    return np.array([x0, x0 + size, y0, y0 + size * rng.uniform(0.3, 2), u0, u1])


def states_in(rng, box, n=1000):
    """n random positions and jamming powers in the box, its corners among them."""
    q = np.column_stack([rng.uniform(box[0], box[1], n), rng.uniform(box[2], box[3], n)])
    q[:4] = [[box[0], box[2]], [box[0], box[3]], [box[1], box[2]], [box[1], box[3]]]
    pu = rng.uniform(box[4], box[5], n)
    pu[:4] = [box[4], box[5], box[4], box[5]]
    return q, pu


@pytest.mark.parametrize("case", ["grid", "known", "near_bob"])
def test_the_quadratic_gap_bound_is_above_1000_random_states_in_random_boxes(case):
    """box_bounds (the least of the monotone and the quadratic-gap bound) against 1,000
    states per box, each at a random P_a and at the best P_a the bisection finds, in 60
    random boxes of which half are small (where the quadratic-gap bound is the lower: on the
    grid's points the test checks it is, in some boxes, so that it is what is tested)."""
    sc = tiny(3)
    rng = np.random.default_rng({"grid": 1, "known": 2, "near_bob": 3}[case])
    pts, w = {"grid": some_points(sc, m=60, seed=7), "known": (EVE, np.ones(1)),
              "near_bob": (np.array([[320.0, 15.0]]), np.ones(1))}[case]
    quad_lower = 0
    for lam_u in (0.0, 3.0):
        sp = bound.SlotProblem(sc, pts, w, lam_a=0.12, lam_u=lam_u)
        for k in range(30):
            box = random_box(rng, sc, small=k % 2 == 1)
            ub, centre, slack, on = sp.box_bounds(box[None])
            quad_lower += int(not np.isnan(slack).any())
            q, pu = states_in(rng, box)
            best, _ = sp.state_value(q, pu)
            v = sp.value(q, rng.uniform(0, sc.source_power_peak_w, len(q)), pu)
            assert max(v.max(), best.max()) <= ub[0]
            assert centre[0] <= ub[0]
    # on the grid's points the quadratic-gap bound is the lower in most small boxes (31 of 60
    # measured); at one Eve most random boxes hold no secrecy and both bounds are equal
    assert quad_lower >= 10 or case != "grid"


def test_the_slope_intervals_hold_the_finite_difference_slopes():
    """_rate_slopes: at random states in random boxes the central differences of
    log2(1 + g P_a) in x, y, P_u and P_a lie in the intervals it gives (and g in its)."""
    from uavjam_ros import models

    sc = tiny(3)
    rng = np.random.default_rng(4)
    g0, h2, c = sc.gamma0, sc.altitude_m ** 2, 3.0e-3
    node = np.array([150.0, 40.0])

    def rate(q, pu, pa):
        d = np.sum((q - node) ** 2, axis=-1) + h2
        g = c * d / (d + g0 * pu)
        return np.log1p(g * pa) / models.LN2, g

    for _ in range(40):
        box = random_box(rng, sc)
        pa = rng.uniform(0.01, sc.source_power_peak_w)
        (g_lo, g_hi), slopes = bound._rate_slopes(
            c, g0, h2, (box[0] - node[0], box[1] - node[0]), (box[2] - node[1], box[3] - node[1]),
            (box[4], box[5]), pa)
        q, pu = states_in(rng, box, 200)
        r, g = rate(q, pu, pa)
        assert np.all((g >= g_lo * (1 - 1e-12)) & (g <= g_hi * (1 + 1e-12)))
        steps = [(np.array([1e-4, 0.0]), 0.0, 0.0), (np.array([0.0, 1e-4]), 0.0, 0.0),
                 (np.zeros(2), max(1e-12, 1e-6 * (box[5] - box[4])), 0.0),
                 (np.zeros(2), 0.0, 1e-6)]
        for (dq, du, dp), (lo, hi) in zip(steps, slopes):
            e = np.linalg.norm(dq) + du + dp
            fd = (rate(q + dq, pu + du, pa + dp)[0] - rate(q - dq, np.maximum(pu - du, 0.0),
                                                           pa - dp)[0]) / (2 * e)
            ok = pu - du >= 0
            tol = 1e-6 * np.abs(fd) + 1e-9
            assert np.all((fd[ok] >= lo - tol[ok]) & (fd[ok] <= hi + tol[ok]))


def test_the_concave_rise_is_the_brute_force_maximum():
    """_concave_rise against a dense grid of t and both end slopes (the maximum of d t over
    an interval of d is at one of its ends)."""
    rng = np.random.default_rng(5)
    d_lo, d_hi = rng.uniform(-1, 0.5, 200), rng.uniform(-0.5, 1, 200)
    d_lo, d_hi = np.minimum(d_lo, d_hi), np.maximum(d_lo, d_hi)
    kappa = np.where(rng.uniform(size=200) < 0.2, 0.0, 10 ** rng.uniform(-3, 1, 200))
    left, right = rng.uniform(0, 4, 200), rng.uniform(0, 4, 200)
    got = bound._concave_rise(d_lo, d_hi, kappa, left, right)
    t = np.linspace(-1, 1, 40001)[None] * np.maximum(left, right)[:, None]
    t = np.where((t >= -left[:, None]) & (t <= right[:, None]), t, 0.0)
    best = np.maximum(d_lo[:, None] * t, d_hi[:, None] * t) - 0.5 * kappa[:, None] * t * t
    assert np.all(got >= best.max(axis=1) - 1e-12)
    assert np.allclose(got, best.max(axis=1), atol=5e-4)  # the grid step is up to 2e-4


def test_a_leaf_on_the_edge_of_a_reachable_set_is_bounded_above_its_states_inside():
    """_Leaves.clipped_upper: a leaf cut by a slot's reachable set, shrunk to its part inside
    both discs, is still above every state of that part (1,000 random ones kept by the
    discs), and is -inf only where no state is inside."""
    sc = tiny(6)
    pts, w = some_points(sc, m=30, seed=8)
    sp = bound.SlotProblem(sc, pts, w, lam_a=0.1)
    leaves = bound._Leaves(sp, 60.0)
    rng = np.random.default_rng(6)
    for r in bound.slot_reaches(sc)[:-1]:
        cut = np.flatnonzero(leaves.meets(r) & ~((leaves._far(sc.q0_m) <= r.r0_m)
                                                 & (leaves._far(sc.qf_m) <= r.rf_m)))
        ub = leaves.clipped_upper(cut, r)
        assert np.all(ub <= leaves.ub[cut])
        for i, u in zip(cut, ub):
            q, pu = states_in(rng, leaves.box[i][:6])
            keep = ((np.linalg.norm(q - sc.q0_m, axis=1) <= r.r0_m)
                    & (np.linalg.norm(q - sc.qf_m, axis=1) <= r.rf_m))
            if keep.any():
                assert sp.state_value(q[keep], pu[keep])[0].max() <= u
            else:
                assert u == -np.inf or u <= leaves.ub[i]


@pytest.mark.parametrize("n_slots", [3, 6])
def test_bound_is_above_200_random_feasible_plans(n_slots):
    sc = tiny(n_slots)
    pts, w = some_points(sc)
    up, _, _ = bound.point_set_bound(sc, pts, w, tol_bps_hz=5e-3, max_boxes=1500)
    rng = np.random.default_rng(n_slots)
    vals = [plan_value(sc, pts, w, *random_plan(sc, rng)) for _ in range(200)]
    assert max(vals) <= up


@pytest.mark.parametrize("all_slots", [False, True])
def test_bound_is_above_the_brute_force_optimum_on_two_slots(all_slots, monkeypatch):
    """N = 2: q[0] free (within V delta of q0 and of qf, in the ellipse), q[1] = qf. Every
    plan on a grid of q[0], of Alice's split and of jamming levels, at one Eve; also with the
    large point sets' search (`_refine_slots`) forced on that one point."""
    if all_slots:
        monkeypatch.setattr(bound, "_FEW_POINTS", 0)
    sc = tiny(2)
    w = np.ones(1)
    up, _, _ = bound.point_set_bound(sc, EVE, w)
    xs = np.arange(-300.0, 620.0, 20.0)
    gx, gy = np.meshgrid(xs, np.arange(-400.0, 420.0, 20.0))
    q0 = np.column_stack([gx.ravel(), gy.ravel()])
    ok = ((np.linalg.norm(q0 - sc.q0_m, axis=1) <= sc.step_m)
          & (np.linalg.norm(q0 - sc.qf_m, axis=1) <= sc.step_m)
          & (scenario_ellipse_slack_m(sc, q0) >= 0))
    q0 = q0[ok]
    sp = bound.SlotProblem(sc, EVE, w)
    pbar, ppk = sc.source_power_avg_w, sc.source_power_peak_w
    best = -np.inf
    for share, pu_a, pu_b in itertools.product(np.linspace(0, 1, 11), [0, 1e-6, 1e-5, 1e-4, 1e-3],
                                               [0, 1e-5, 1e-3]):
        pa0 = min(ppk, 2 * pbar * share)
        pa1 = min(ppk, 2 * pbar - pa0)
        v0 = sp.value(q0, np.full(len(q0), pa0), np.full(len(q0), pu_a))
        v1 = sp.value(sc.qf_m, pa1, pu_b)[0]
        best = max(best, float(np.max(v0 + v1) / 2))
    assert best > 0
    assert best <= up


def test_bound_is_above_the_solvers_plans():
    from uavjam_ros.planning import make_plan

    for eve, slot in (((350.0, 0.0), 10.0), ((150.0, 250.0), 15.0)):
        sc = load_scenario(None, {"slot_s": slot})
        out = make_plan(sc, "known", eve_xy_m=eve)
        m = out.plan.metrics
        b = bound.attach(out.plan, m)
        assert b["objective"] == "known" and b["upper_bps_hz"] >= bound.plan_value(m, "known", eve)
        assert 0 < b["plan_share"] <= 1


def test_bound_is_close_to_the_expected_plan_on_a_table_i_like_scenario():
    """Table I in 15 s slots, the expected plan scored on 60 protectable grid points: the bound
    is above the plan's value there and the plan reaches at least 93 % of it (97.3 % measured:
    the bound's tightness, which a loose bound such as 3x the plan would fail)."""
    from uavjam_ros.metrics import SecrecyEvaluator
    from uavjam_ros.planning import make_plan

    sc = load_scenario(None, {"slot_s": 15.0})
    p = make_plan(sc, "expected").plan
    pts, w, _ = bound._protectable(SecrecyEvaluator(sc))
    idx = np.random.default_rng(0).choice(len(pts), 60, replace=False)
    pts, w = pts[idx], w[idx] / w[idx].sum()
    v = plan_value(sc, pts, w, p.q_xy_m, p.source_power_w, p.jam_power_w)
    up, _, _ = bound.point_set_bound(sc, pts, w)
    assert 0 < v <= up
    assert v >= 0.93 * up


def test_the_lam_estimate_is_below_the_proven_bound_and_the_golden_section_finds_a_least():
    """dual_estimate (which only chooses lam_a) samples states the proven bound covers, so it
    is below dual_bound at the same lam_a; the golden section of log lam finds the least of a
    unimodal function."""
    sc = tiny(6)
    est = bound.dual_estimate(sc, EVE, np.ones(1))
    for lam in (0.02, 0.1, 0.5):
        assert est(lam) <= bound.dual_bound(sc, EVE, np.ones(1), lam, max_boxes=1500)[0]
    assert bound._golden_least(lambda lam: (np.log(lam) - np.log(0.3)) ** 2, 1e-3, 10.0,
                               20) == pytest.approx(0.3, rel=1e-2)


def test_relaxed_bounds_follow_from_the_expected_bound():
    sc = tiny(3)
    e = bound.Bound("expected", 0.3, "x")
    z = 0.2
    cov = bound.relaxed_bound(e, bound.Objective.COVERAGE, sc, z)
    assert cov.upper_bps_hz == pytest.approx(0.8)
    cv = bound.relaxed_bound(e, bound.Objective.CVAR, sc, z)
    # S = 0 on a z share, and the rest at its mean B / (1 - z) is the largest CVaR
    s = np.r_[np.zeros(200), np.full(800, 0.3 / 0.8)]
    from uavjam_ros import risk

    assert cv.upper_bps_hz == pytest.approx(risk.cvar_bits(s, np.full(1000, 1e-3), sc.alpha))
    assert bound.relaxed_bound(e, bound.Objective.WORST, sc, z).upper_bps_hz == 0.0
    with pytest.raises(bound.BoundError):
        bound.certify(sc, "paper")


def test_plan_and_evaluate_print_and_store_the_certificate(tmp_path):
    import json
    import subprocess
    import sys

    scen = tmp_path / "s.yaml"
    scen.write_text("slot_s: 15.0\n")
    out = tmp_path / "p.json"
    r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "plan", "--scenario", str(scen),
                        "--objective", "hover", "--eve", "350,0", "--out", str(out), "--bound",
                        "--quiet"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    b = json.loads(out.read_text())["metrics"]["bound"]
    assert set(b) == {"objective", "upper_bps_hz", "plan_share", "method"}
    assert f"this plan reaches {100 * b['plan_share']:.1f} % of a certified bound" in r.stderr
    r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "evaluate", str(out), "--bound",
                        "--json", "--no-exact"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    e = json.loads(r.stdout)["bound"]
    assert e["upper_bps_hz"] == b["upper_bps_hz"] and e["objective"] == "known"
    assert e["plan_share"] * e["upper_bps_hz"] == pytest.approx(
        json.loads(r.stdout)["at_candidates"][1]["secrecy_bps_hz"])


def test_a_box_on_its_parents_points_is_above_random_states_and_keeps_every_positive_point():
    """box_upper_on (one box, only the points its parent left) against the states inside it:
    its bound is above them, and no point whose term is positive at one of them was dropped."""
    from uavjam_ros import models

    sc = tiny(3)
    pts, w = some_points(sc, m=120, seed=5)
    sp = bound.SlotProblem(sc, pts, w, lam_a=0.1)
    rng = np.random.default_rng(2)
    for _ in range(6):
        x0, y0, size = rng.uniform(0, 350), rng.uniform(-150, 200), rng.uniform(5, 60)
        u0 = rng.choice([0.0, 1e-6])
        parent = np.array([x0, x0 + 2 * size, y0, y0 + size, u0, u0 + 2e-4])
        child = parent.copy()
        child[1] = x0 + size
        _, par_set = sp.box_upper_on(parent, np.arange(len(pts)))
        ub, kid_set = sp.box_upper_on(child, par_set)
        assert set(kid_set) <= set(par_set)
        q = np.column_stack([rng.uniform(child[0], child[1], 1000),
                             rng.uniform(child[2], child[3], 1000)])
        pa = rng.uniform(0, sc.source_power_peak_w, 1000)
        pu = rng.uniform(child[4], child[5], 1000)
        assert sp.value(q, pa, pu).max() <= ub
        a = models.bob_gain_per_w(pu, sp.ch.d_b_m2(q), sp.ch.c_ab, sc.gamma0)
        d_w = models.uav_sq_dist_m2(q[:, None, :], pts[None], sc.altitude_m)
        b = models.eve_gain_per_w(pu[:, None], d_w, sp.c_aw[None], sc.gamma0)
        assert set(np.flatnonzero((b < a[:, None]).any(axis=0))) <= set(kid_set)


def test_the_expected_bound_on_a_grid_of_thousands_of_points_is_above_and_close_to_the_plan():
    """The evaluation grid itself (14,000 points: boxes work on their own point sets), Table I
    in 15 s slots: the certificate is above the plan's value on that grid and the plan reaches
    at least 80 % of it (83.4 % measured with these 3,000 boxes, 7.1 s of CPU)."""
    from uavjam_ros.planning import make_plan

    sc = load_scenario(None, {"slot_s": 15.0})
    p = make_plan(sc, "expected").plan
    b = bound.certify(sc, "expected", max_boxes=3000)
    v = bound.plan_value(p.metrics, "expected")
    assert p.metrics["evaluation_set"]["points"] > bound._FEW_POINTS
    assert 0 < v <= b.upper_bps_hz
    assert v >= 0.80 * b.upper_bps_hz


def test_worst_and_coverage_need_no_branch_and_bound_and_a_fleet_gets_no_bound():
    """With unprotectable grid points (Table I) the worst case is 0 for every plan and the
    coverage at most the protectable share: both come without the expected bound; a fleet's
    constraints are not those relaxed here, so it gets an error, not a wrong bound."""
    from uavjam_ros.metrics import SecrecyEvaluator
    from uavjam_ros.scenario import Scenario

    sc = load_scenario(None, {"slot_s": 15.0})
    z = bound._protectable(SecrecyEvaluator(sc))[2]
    assert z > 0
    w = bound.certify(sc, "worst")
    assert w.upper_bps_hz == 0.0 and w.boxes == 0
    assert bound.certify(sc, "coverage").upper_bps_hz == pytest.approx(1.0 - z)
    two = Scenario().replace(uavs=[{"id": "a"}, {"id": "b", "uav_start_m": [-100.0, 150.0],
                                                 "uav_end_m": [500.0, 150.0]}])
    with pytest.raises(bound.BoundError):
        bound.certify(two, "expected")


def test_the_flat_concave_maximum_is_above_a_dense_grid_of_p_a_and_reaches_its_lower_value():
    """_concave_max_flat on boxes with point sets of different sizes (one empty): its upper
    value is above H on a dense grid of P_a, its lower value is H at the P_a it returns."""
    from uavjam_ros import models

    rng = np.random.default_rng(11)
    sizes = [0, 1, 7, 40, 3100]
    k = len(sizes)
    seg = np.repeat(np.arange(k), sizes)
    a = 10 ** rng.uniform(-1, 2, k)
    b = a[seg] * 10 ** rng.uniform(-2, 0.3, len(seg))
    pi = rng.uniform(0.1, 1, len(seg)) / 100
    lam, pmax = 0.05, 4.0
    up, low, p = bound._concave_max_flat(a, b, pi, seg, k, lam, pmax)
    grid = np.linspace(0, pmax, 20001)

    def h(i, pp):
        s = seg == i
        t = np.log1p(a[i] * pp[:, None]) - np.log1p(b[s][None] * pp[:, None])
        return (np.maximum(t, 0.0) @ pi[s]) / models.LN2 - lam * pp

    for i in range(k):
        assert h(i, grid).max() <= up[i]
        assert h(i, np.array([p[i]]))[0] == pytest.approx(low[i], abs=1e-12)
        assert up[i] - h(i, grid).max() < 1e-3  # and close: the secant tangent


def test_boxes_on_their_own_point_sets_in_one_batch_match_one_at_a_time_and_hold_the_states():
    """box_bounds(sets=...) (the large point sets' batches, each box on its parent's points)
    gives each box the bound it gets alone on its set, above 1,000 random states in it."""
    sc = tiny(3)
    pts, w = some_points(sc, m=150, seed=9)
    sp = bound.SlotProblem(sc, pts, w, lam_a=0.1)
    rng = np.random.default_rng(12)
    boxes = np.array([random_box(rng, sc, small=k % 2 == 1) for k in range(8)])
    sets = [np.sort(rng.choice(len(pts), rng.integers(1, 150), replace=False)) for _ in boxes]
    # the points left out must add 0 in the box: compare against the value on the set only
    for quadratic in (True, False):
        ub, cv, _, kept = sp.box_bounds(boxes, sets=sets, quadratic=quadratic)
        for i, (bx, s) in enumerate(zip(boxes, sets)):
            one = sp.box_bounds(bx, s, quadratic=quadratic)
            assert one[0][0] == pytest.approx(ub[i], rel=1e-9, abs=1e-12)
            assert set(kept[i]) <= set(s)
            sub = bound.SlotProblem(sc, pts[s], w[s], lam_a=0.1)
            q, pu = states_in(rng, bx)
            v = sub.value(q, rng.uniform(0, sc.source_power_peak_w, len(q)), pu)
            assert max(v.max(), sub.state_value(q, pu)[0].max()) <= ub[i]


def test_slot_runs_and_their_least_values_match_brute_force():
    """_reach_range (the slots whose discs reach a box) and _range_min against loops."""
    sc = tiny(20)
    reach = bound.slot_reaches(sc)
    r0 = np.array([r.r0_m for r in reach])
    rf = np.array([r.rf_m for r in reach])
    rng = np.random.default_rng(13)
    d0, df = rng.uniform(0, 700, 300), rng.uniform(0, 700, 300)
    lo, hi = bound._reach_range(r0, rf, d0, df)
    for a, b, x, y in zip(lo, hi, d0, df):
        ok = [n for n in range(len(reach)) if r0[n] >= x and rf[n] >= y]
        assert (a > b and not ok) or (ok == list(range(a, b + 1)))
    v = rng.normal(size=37)
    lo = rng.integers(0, 37, 200)
    hi = np.minimum(lo + rng.integers(0, 37, 200), 36)
    assert np.array_equal(bound._range_min(v, lo, hi),
                          [v[a:b + 1].min() for a, b in zip(lo, hi)])


def test_the_all_slots_refinement_is_above_200_random_feasible_plans(monkeypatch):
    """The large point sets' search (`_refine_slots`, every box on its own point set), forced
    on 40 points: above 200 random feasible plans."""
    monkeypatch.setattr(bound, "_FEW_POINTS", 10)
    sc = tiny(6)
    pts, w = some_points(sc)
    up, _, _ = bound.point_set_bound(sc, pts, w, tol_bps_hz=5e-3, max_boxes=1500)
    rng = np.random.default_rng(14)
    vals = [plan_value(sc, pts, w, *random_plan(sc, rng)) for _ in range(200)]
    assert max(vals) <= up
