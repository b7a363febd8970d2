"""The fast paths of issue 17 item 2 against slow references written here: exp(z)E1(z) by
table against scipy, the evaluators against a slot-by-slot loop with scipy's E1, the
solver's cached distances and CSR pair sums against dense recomputation."""
import math

import numpy as np
import pytest
from scipy import special

from uavjam_ros import baselines, metrics, models
from uavjam_ros.scenario import Scenario
from uavjam_ros.solver import power
from uavjam_ros.solver.problem import ProblemData


def scipy_scaled_exp1(z):
    """exp(z) E1(z) by scipy below 700 (no overflow there), the asymptotic series above."""
    z = np.asarray(z, float)
    out = np.empty_like(z)
    s = z < 700
    out[s] = np.exp(z[s]) * special.exp1(z[s])
    inv = 1.0 / z[~s]
    out[~s] = inv * sum((-1) ** k * math.factorial(k) * inv ** k for k in range(11))
    return out


def log_uniform_points(n, seed=3):
    """1e5 points over every range: the tiny-z branch, the table, the continued fraction."""
    rng = np.random.default_rng(seed)
    z = np.exp(rng.uniform(-46.0, 12.0, n))
    edges = [math.exp(-40.0), 50.0, 1.0, 700.0, 1e17, 1e300]
    return np.concatenate([z, np.exp(rng.uniform(3.9, 3.92, n // 10)), edges,
                           np.nextafter(edges, 0), np.geomspace(1e-300, 1e300, 1001)])


def test_scaled_exp1_against_scipy_everywhere():
    z = log_uniform_points(100_000)
    got, ref = models.scaled_exp1(z), scipy_scaled_exp1(z)
    assert np.all(np.isfinite(got))
    assert np.max(np.abs(got / ref - 1)) <= 1e-12
    exact = models.scaled_exp1_exact(z)
    assert np.max(np.abs(exact / ref - 1)) <= 1e-14
    # scalars and 0-d arrays take the same path
    assert models.scaled_exp1(2.5) == pytest.approx(float(scipy_scaled_exp1(np.array([2.5]))[0]),
                                                    rel=1e-12)


def test_ergodic_rate_bits_against_scipy():
    rng = np.random.default_rng(5)
    c = np.concatenate([[0.0], np.exp(rng.uniform(-30, 30, 20_000))])
    got = models.ergodic_rate_bits(c)
    ref = np.zeros_like(c)
    ref[1:] = scipy_scaled_exp1(1.0 / c[1:]) / math.log(2)
    assert got[0] == 0.0
    assert np.max(np.abs(got[1:] / ref[1:] - 1)) <= 1e-12


def brute_force_exact(sc, q, pa, pu, pts):
    """Exact-ergodic S(w) and Bob's mean rate, slot by slot with scipy's E1 (no shared code)."""
    g0, h2 = 10 ** (sc.beta0_db / 10), sc.altitude_m ** 2
    psi = sc.path_loss_exponent
    c_ab = g0 * math.dist(sc.alice_m[:2], sc.bob_m[:2]) ** (-psi)
    c_aw = g0 * np.hypot(pts[:, 0] - sc.alice_m[0], pts[:, 1] - sc.alice_m[1]) ** (-psi)

    def rate(c):
        c = np.atleast_1d(np.asarray(c, float))
        out = np.zeros_like(c)
        out[c > 0] = scipy_scaled_exp1(1.0 / c[c > 0]) / math.log(2)
        return out

    acc, rb_sum = np.zeros(len(pts)), 0.0
    for (x, y), a, u in zip(q, pa, pu):
        d_b = (x - sc.bob_m[0]) ** 2 + (y - sc.bob_m[1]) ** 2 + h2
        r_b = rate(a * c_ab / (u * g0 / d_b + 1))[0]
        d_w = (x - pts[:, 0]) ** 2 + (y - pts[:, 1]) ** 2 + h2
        acc += np.maximum(0.0, r_b - rate(a * c_aw / (u * g0 / d_w + 1)))
        rb_sum += r_b
    return acc / len(q), rb_sum / len(q)


def test_exact_evaluation_against_slot_by_slot_scipy():
    """A plan with a hover (repeated states), a moving part and idle slots (P_a = 0)."""
    sc = Scenario().replace(slot_s=5.0, eval_grid_spacing_m=10.0)
    plan = baselines.hover(sc, np.array([150.0, 250.0]))
    k = np.arange(plan.n_slots)
    plan.jam_power_w = np.where(k % 3 == 0, sc.uav_power_avg_w, 0.5 * sc.uav_power_avg_w)
    plan.source_power_w = np.where(k % 7 == 0, 0.0, plan.source_power_w)
    m = metrics.evaluate_plan(plan, exact=True)
    ev = metrics.SecrecyEvaluator(sc)
    s, rb = brute_force_exact(sc, plan.q_xy_m, plan.source_power_w, plan.jam_power_w,
                              ev.points_xy_m)
    x = m.exact_ergodic
    assert x.expected_bps_hz == pytest.approx(float(ev.weights @ s), rel=1e-10)
    assert x.worst_bps_hz == pytest.approx(float(s.min()), rel=1e-10, abs=1e-15)
    assert x.bob_rate_mean_bps_hz == pytest.approx(rb, rel=1e-10)


def test_problem_distances_follow_the_path():
    """The cached distances are those of the path asked for, even after another path."""
    sc = Scenario().replace(slot_s=5.0)
    d = ProblemData(sc, "expected", None)
    q1 = baselines.straight_path(sc)
    q2 = q1 + np.array([3.0, -2.0])
    pa, pu = baselines.constant_powers(sc)
    for q in (q1, q2, q1):
        st = d.rates(q, pa, pu)
        dw = ((q[:, None, :] - d.points[None]) ** 2).sum(-1) + sc.altitude_m ** 2
        db = ((q - d.bob) ** 2).sum(-1) + sc.altitude_m ** 2
        np.testing.assert_allclose(st["d_w"], dw, rtol=1e-14)
        np.testing.assert_allclose(st["d_b"], db, rtol=1e-14)
    q1[0] += 1.0  # a path changed in place is a new path
    np.testing.assert_allclose(d.rates(q1, pa, pu)["d_b"][0],
                               ((q1[0] - d.bob) ** 2).sum() + sc.altitude_m ** 2, rtol=1e-14)


def test_pair_sums_against_dense():
    rng = np.random.default_rng(11)
    n, m = 40, 25
    wmat = rng.uniform(0, 1, (n, m)) * (rng.uniform(0, 1, (n, m)) < 0.4)
    wmat[5] = 0.0  # a slot with no active pair
    u_w = rng.uniform(0.1, 3.0, (n, m))
    sums = power._PairSums(n, wmat, u_w)
    for idx in (np.arange(n), np.sort(rng.choice(n, 13, replace=False)), np.array([5]),
                np.array([], int)):
        x = rng.uniform(0, 2, len(idx))
        r = u_w[idx] / (1.0 + u_w[idx] * x[:, None])
        g, h = sums(x, idx)
        np.testing.assert_allclose(g, (wmat[idx] * r).sum(1), rtol=1e-13, atol=1e-300)
        np.testing.assert_allclose(h, (wmat[idx] * r ** 2).sum(1), rtol=1e-13, atol=1e-300)
        g2, _ = sums(x + 0.5, idx)  # a new point is recomputed, not served from the cache
        r2 = u_w[idx] / (1.0 + u_w[idx] * (x + 0.5)[:, None])
        np.testing.assert_allclose(g2, (wmat[idx] * r2).sum(1), rtol=1e-13, atol=1e-300)


def test_exact_rate_reached_sinr_against_scipy():
    """From the skip SINR on, Eve's exact rate (scipy) is at least Bob's: the terms the
    exact evaluation skips are 0; and the skip is not far from the true crossing."""
    rng = np.random.default_rng(7)
    r_b = np.concatenate([np.exp(rng.uniform(-25, 3.5, 5_000)), [0.0]])
    c = models.exact_rate_reached_sinr(r_b)
    for f in (1.0, 1.0 + 1e-9, 3.0, 1e6):
        cf = c * f
        rate = np.zeros_like(cf)
        rate[cf > 0] = scipy_scaled_exp1(1.0 / cf[cf > 0]) / math.log(2)
        assert np.all(rate >= r_b)
    below = scipy_scaled_exp1(1.0 / (c[:-1] / 2.0)) / math.log(2)
    assert np.mean(below < r_b[:-1]) > 0.5  # a useful skip: half of it is still secure


def test_one_pass_evaluation_against_slot_by_slot(monkeypatch):
    """evaluate_plan's single pass over distances and SINRs (both rates from one block)
    against the slot-by-slot references, over several chunks."""
    monkeypatch.setattr(metrics, "_CHUNK_ELEMS", 5_000)
    sc = Scenario().replace(slot_s=10.0, eval_grid_spacing_m=15.0)
    plan = baselines.hover(sc, np.array([350.0, 0.0]))
    k = np.arange(plan.n_slots)
    plan.jam_power_w = sc.uav_power_avg_w * (1 + np.sin(k)) / 2
    ev = metrics.SecrecyEvaluator(sc)
    q, pa, pu = plan.q_xy_m, plan.source_power_w, plan.jam_power_w
    s_x, rb_x, s_b = ev.both_secrecy_per_point(q, pa, pu)
    ref_x, ref_rb = brute_force_exact(sc, q, pa, pu, ev.points_xy_m)
    np.testing.assert_allclose(s_x, ref_x, rtol=1e-10, atol=1e-14)
    assert rb_x == pytest.approx(ref_rb, rel=1e-10)
    h2, g0, pts = sc.altitude_m ** 2, 10 ** (sc.beta0_db / 10), ev.points_xy_m
    ref_b = np.zeros(len(pts))
    for (x, y), a, u in zip(q, pa, pu):  # Euler's bound for Bob, Jensen's for Eve, by slot
        d_b = (x - sc.bob_m[0]) ** 2 + (y - sc.bob_m[1]) ** 2 + h2
        d_w = (x - pts[:, 0]) ** 2 + (y - pts[:, 1]) ** 2 + h2
        r_b = math.log2(1 + math.exp(-np.euler_gamma) * a * ev.c_ab / (u * g0 / d_b + 1))
        ref_b += np.maximum(0.0, r_b - np.log2(1 + a * ev.c_aw / (u * g0 / d_w + 1)))
    np.testing.assert_allclose(s_b, ref_b / len(q), rtol=1e-12, atol=1e-15)
    m = metrics.evaluate_plan(plan, exact=True)
    assert m.expected_bps_hz == pytest.approx(float(ev.weights @ ref_b / len(q)), rel=1e-12)
    assert m.exact_ergodic.expected_bps_hz == pytest.approx(float(ev.weights @ ref_x), rel=1e-10)


def test_csc_matrix_against_scipy():
    """conic.CscMatrix (no scipy import) stores what scipy's csc_matrix and diags store:
    duplicates summed, explicit zeros of A kept, the zeros of a diagonal dropped."""
    import scipy.sparse as sp

    from uavjam_ros.conic import CscMatrix
    rng = np.random.default_rng(2)
    rows, cols = rng.integers(0, 30, 400), rng.integers(0, 20, 400)  # many duplicates
    vals = rng.normal(size=400) * (rng.uniform(size=400) < 0.8)  # and explicit zeros
    got, ref = CscMatrix.from_coo(rows, cols, vals, (35, 22)), sp.csc_matrix(
        (vals, (rows, cols)), shape=(35, 22))
    assert got.shape == ref.shape and got.nnz == ref.nnz
    np.testing.assert_array_equal(got.indptr, ref.indptr)
    np.testing.assert_array_equal(got.indices, ref.indices)
    np.testing.assert_allclose(got.data, ref.data, rtol=1e-15, atol=1e-15)
    diag = np.where(rng.uniform(size=50) < 0.3, 0.0, rng.uniform(size=50))
    got, ref = CscMatrix.diagonal(diag), sp.diags(diag, format="csc")
    for k in ("indptr", "indices", "data"):
        np.testing.assert_array_equal(getattr(got, k), getattr(ref, k))


def test_screen_drop_keeps_the_lead(monkeypatch):
    """The multistart with hopeless starts dropped early returns the plan of the full
    screen (every start SCREEN_ITERATIONS), to the bit, and did drop starts."""
    from uavjam_ros.solver import ascent, solve
    sc = Scenario().replace(slot_s=15.0)
    fast = solve(sc, "known", eve_xy_m=(350.0, 0.0))
    monkeypatch.setattr(ascent, "SCREEN_DROP_FACTOR", math.inf)
    full = solve(sc, "known", eve_xy_m=(350.0, 0.0))
    for k in ("q_xy_m", "source_power_w", "jam_power_w"):
        np.testing.assert_array_equal(getattr(fast.plan, k), getattr(full.plan, k))
    assert fast.fun == full.fun and fast.history == full.history
    runs = fast.plan.extra["solver"]["starts"]
    full_runs = full.plan.extra["solver"]["starts"]
    assert [r["init"] for r in runs] == [r["init"] for r in full_runs]
    assert all(r["iterations"] == ascent.SCREEN_ITERATIONS for r in full_runs[1:])
    assert all(r["iterations"] < ascent.SCREEN_ITERATIONS for r in runs[1:])
    assert all(r["objective_bps_hz"] < runs[0]["objective_bps_hz"] for r in runs[1:])


def test_hopeless_projection():
    """A start is dropped only when its larger recent gain, doubled, cannot close the gap;
    never during a lower-bound phase (zeros in the last three values)."""
    from uavjam_ros.solver.ascent import SCREEN_DROP_FACTOR, hopeless
    h = [0.10, 0.15, 0.17]  # gains 0.05, 0.02: projection 0.17 + f * left * 0.05
    for left in (1, 4, 10):
        reach = 0.17 + SCREEN_DROP_FACTOR * left * 0.05
        assert hopeless(h, left, reach + 1e-9) and not hopeless(h, left, reach - 1e-9)
    assert not hopeless([0.0, 0.0, 0.01], 1, 1.0)
    assert not hopeless([0.2, 0.2], 1, 1.0)
    assert hopeless([0.3, 0.2, 0.2], 2, 0.2 + 1e-12)  # no gain (a fall is no gain either)


def random_plan_states(sc, n, seed):
    """n slots anywhere over the region, P_a and P_u from 0 to their peaks (zeros included)."""
    rng = np.random.default_rng(seed)
    q = np.column_stack([rng.uniform(-50, 550, n), rng.uniform(-150, 350, n)])
    pa = sc.source_power_peak_w * rng.uniform(0, 1, n) ** 3 * (rng.uniform(size=n) > 0.1)
    pu = sc.uav_power_peak_w * rng.choice([0.0, 1e-6, 1e-3, 0.05, 1.0], n) * rng.uniform(0, 1, n)
    return q, pa, pu


def test_pruned_pairs_against_slot_by_slot(monkeypatch):
    """The pass leaves out the pairs whose terms are provably 0 (a prefix of each slot's
    points by Alice's gain) and masks only where needed: on random plans both sums equal
    the slot-by-slot references over every pair; the left-out share is large (so a wrong
    bound would show); and with the bounds made unsafe the sums do move (the test can fail)."""
    monkeypatch.setattr(metrics, "_CHUNK_ELEMS", 3_000)
    sc = Scenario().replace(eval_grid_spacing_m=20.0)
    ev = metrics.SecrecyEvaluator(sc)
    pts, h2, g0 = ev.points_xy_m, sc.altitude_m ** 2, sc.gamma0
    for seed in (1, 2):
        q, pa, pu = random_plan_states(sc, 90, seed)
        s_x, rb_x, s_b = ev.both_secrecy_per_point(q, pa, pu)
        ref_x, ref_rb = brute_force_exact(sc, q, pa, pu, pts)
        np.testing.assert_allclose(s_x, ref_x, rtol=1e-10, atol=1e-14)
        assert rb_x == pytest.approx(ref_rb, rel=1e-10)
        ref_b, zero = np.zeros(len(pts)), 0
        for (x, y), a, u in zip(q, pa, pu):
            d_b = (x - sc.bob_m[0]) ** 2 + (y - sc.bob_m[1]) ** 2 + h2
            r_b = math.log2(1 + math.exp(-np.euler_gamma) * a * ev.c_ab / (u * g0 / d_b + 1))
            d_w = (x - pts[:, 0]) ** 2 + (y - pts[:, 1]) ** 2 + h2
            ref_b += np.maximum(0.0, r_b - np.log2(1 + a * ev.c_aw / (u * g0 / d_w + 1)))
            # pairs whose SINR at the least distance already reaches Bob's skip SINR
            r_x = rate_exact(a * ev.c_ab / (u * g0 / d_b + 1))
            skip = (2 ** r_x - 1) * math.exp(np.euler_gamma)
            zero += int(np.sum(a * ev.c_aw / (u * g0 / h2 + 1) >= skip * (1 + 1e-9)))
        np.testing.assert_allclose(s_b, ref_b / len(q), rtol=1e-12, atol=1e-15)
        assert zero > 0.15 * len(q) * len(pts)
        np.testing.assert_allclose(ev.secrecy_per_point(q, pa, pu), ref_b / len(q),
                                   rtol=1e-12, atol=1e-15)
    monkeypatch.setattr(metrics, "_BOUND_SLACK", -0.9)  # prunes pairs that do count
    s_bad, _, b_bad = ev.both_secrecy_per_point(q, pa, pu)
    assert np.max(np.abs(s_bad - ref_x)) > 1e-6 and np.max(np.abs(b_bad - ref_b / len(q))) > 1e-6


def rate_exact(c):
    """Exact E[log2(1 + c zeta)] by scipy (c > 0), or 0."""
    return float(scipy_scaled_exp1(np.array([1.0 / c]))[0] / math.log(2)) if c > 0 else 0.0


def test_q_surrogate_and_terms_against_direct_formulas():
    """trajectory.q_surrogate_all (in place, no (N, M, 2) block) against the minorant written
    out per slot and point; q_terms serves one state's terms and recomputes for another."""
    from uavjam_ros.solver import trajectory
    sc = Scenario().replace(slot_s=10.0)
    d = ProblemData(sc, "expected", None)
    q = baselines.straight_path(sc)
    pa, pu = baselines.constant_powers(sc)
    rng = np.random.default_rng(4)
    L = trajectory.LENGTH_SCALE_M
    for pu_k in (pu, pu * rng.uniform(0, 3, len(pu))):
        st = d.state(q, pa, pu_k)
        bob, eve = trajectory.q_terms(d, q, pa, pu_k, st)
        bob2, eve2 = trajectory.q_terms(d, q, pa, pu_k, st)
        assert bob2 is bob and eve2 is eve  # one state: computed once
        ref_e = trajectory.eve_q_terms(d, pa, pu_k, st)
        np.testing.assert_array_equal(eve["kappa"], ref_e["kappa"])
        # kappa = A v / ((D + v)((1 + A) D + v)) in scaled units, by slot and point
        a_w = d.c_aw[None] * pa[:, None]
        v = (pu_k * d.g0 / L ** 2)[:, None]
        d0 = st["d_w"] / L ** 2
        np.testing.assert_allclose(eve["kappa"], a_w * v / ((d0 + v) * ((1 + a_w) * d0 + v)),
                                   rtol=1e-14)
        act = rng.uniform(size=st["f"].shape) < 0.6
        q_new = q + rng.normal(0, 5.0, q.shape)
        got = trajectory.q_surrogate_all(d, q_new, bob, eve, act)
        qs = q_new / L
        ref = np.zeros(len(d.points))
        for n in range(d.n):
            z = bob["z_c"][n] + bob["zg"][n] @ qs[n]
            b = (math.log(z) + bob["lin"][n] @ qs[n] + bob["const"][n]) if bob["jam"][n] \
                else bob["flat"][n]
            dist2 = ((qs[n] - d.points / L) ** 2).sum(axis=1)
            ref += act[n] * (b + eve["const"][n] - eve["kappa"][n] * dist2)
        np.testing.assert_allclose(got, ref / d.n, rtol=1e-11, atol=1e-14)


def _straight_state(objective: str, seed: int):
    """Table I in 10 s slots on the straight path, the jamming scaled at random per slot: the
    problem data, path, powers, state and the generator (seeded) for the rest of a test."""
    sc = Scenario().replace(slot_s=10.0)
    d = ProblemData(sc, objective, None)
    q = baselines.straight_path(sc)
    pa, pu = baselines.constant_powers(sc)
    rng = np.random.default_rng(seed)
    pu = pu * rng.uniform(0, 3, len(pu))
    return d, q, pa, pu, d.state(q, pa, pu), rng


def test_power_minorants_against_direct_formulas():
    """power.pa_minorant and pu_minorant (in place) against their formulas written out:
    Bob's log kept and Eve's by its tangent (P_a); ln(a_b + u_b P), ln(1 + u_w P) kept and
    the other two logs by tangents (P_u); each tight at the current point."""
    d, q, pa, pu, st, rng = _straight_state("expected", 8)
    act = rng.uniform(size=st["f"].shape) < 0.7
    n, g0 = d.n, d.g0
    surr, _ = power.pa_minorant(d, st, pa, pu, act)
    alpha = models.BOB_BOUND_FACTOR * d.c_ab / (pu * g0 / st["d_b"] + 1)
    beta = d.c_aw[None] / (pu[:, None] * g0 / st["d_w"] + 1)
    p = pa * rng.uniform(0, 2, n)
    tangent = np.log1p(beta * pa[:, None]) + beta / (1 + beta * pa[:, None]) * (p - pa)[:, None]
    ref = ((np.log1p(alpha * p)[:, None] - tangent) * act).sum(axis=0) / n
    np.testing.assert_allclose(surr(p), ref, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(surr(pa), (st["f"] * act).sum(axis=0) / n, rtol=1e-12, atol=1e-15)
    surr, _ = power.pu_minorant(d, st, pa, pu, act)
    u_b, u_w = g0 / st["d_b"], g0 / st["d_w"]
    a_b = 1 + models.BOB_BOUND_FACTOR * d.c_ab * pa
    a_w = 1 + d.c_aw[None] * pa[:, None]
    x = pu * rng.uniform(0, 2, n)
    tan_b = np.log1p(u_b * pu) + u_b / (1 + u_b * pu) * (x - pu)
    tan_w = np.log(a_w + u_w * pu[:, None]) + u_w / (a_w + u_w * pu[:, None]) * (x - pu)[:, None]
    ref = ((np.log(a_b + u_b * x) - tan_b)[:, None] + np.log1p(u_w * x[:, None]) - tan_w) * act
    np.testing.assert_allclose(surr(x / d.pu_max), ref.sum(axis=0) / n, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(surr(pu / d.pu_max), (st["f"] * act).sum(axis=0) / n,
                               rtol=1e-10, atol=1e-14)


_FAULTS_CHILD = """
import resource, sys
import numpy as np
from uavjam_ros import cli
if sys.argv[1] == "keep":
    assert cli.keep_freed_memory()
for _ in range(3):  # warm up: the first allocations fault in any case
    np.ones(65536)
f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(200):  # the N x M sums' pattern: chunk-sized temporaries, allocated and freed
    a = np.ones(65536)
    b = a * 2.0
    del a, b
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
"""


def test_keep_freed_memory_stops_the_page_faults():
    """cli.keep_freed_memory (run by every `uavjam` command): a freed 0.5 MB temporary is
    reused, not faulted in again from the system (each of the 400 arrays below is 128
    pages; without it they fault every time)."""
    import subprocess
    import sys

    def faults(mode):
        r = subprocess.run([sys.executable, "-c", _FAULTS_CHILD, mode], capture_output=True,
                           text=True, timeout=120)
        assert r.returncode == 0, r.stderr
        return int(r.stdout.split()[-1])

    default, kept = faults("default"), faults("keep")
    assert default > 200 * 64  # the default really faults (else this test could not fail)
    assert kept < default / 20, (kept, default)


def _cvar_rows_reference(s_rows, w, alpha):
    """The sorted-atom rule row by row as risk.cvar_rows had it before its equal-weight
    path: stable argsort, each row's own cumulative weights."""
    order = np.argsort(s_rows, axis=1, kind="stable")
    ws = w[order] / w.sum()
    before = np.cumsum(ws, axis=1) - ws
    take = np.clip(alpha - before, 0.0, ws)
    return np.sum(take * np.take_along_axis(s_rows, order, axis=1), axis=1) / alpha


def test_cvar_rows_equal_weights_against_the_sorted_atoms():
    """risk.cvar_rows with equal weights (np.sort, one row of atoms) gives the bits of the
    general rule (ties, zeros of both signs and infinities included), and both agree with
    a brute-force CVaR; unequal weights keep the general rule."""
    from uavjam_ros import risk
    rng = np.random.default_rng(11)
    m = 306
    rows = np.round(rng.normal(size=(33, m)), 1)  # many ties
    rows[:, :40] = 0.0
    rows[:5, 40:60] = -0.0
    rows[7, 3] = np.inf
    rows[8, 5] = -np.inf
    for alpha in (0.5, 0.1, 0.97, 1.0):
        w = np.full(m, 1.0 / m)
        with np.errstate(invalid="ignore"):  # inf times a weight of 0: nan in both
            got = risk.cvar_rows(rows, w, alpha)
            np.testing.assert_array_equal(got, _cvar_rows_reference(rows, w, alpha))
        k = alpha * m  # the worst floor(k) points and a share of the next
        j = int(np.floor(k))
        srt = np.sort(rows[9:], axis=1)
        brute = (srt[:, :j].sum(axis=1) + (k - j) * (srt[:, j] if j < m else 0.0)) / k
        np.testing.assert_allclose(got[9:], brute, rtol=1e-12, atol=1e-14)
        w2 = rng.uniform(0.5, 1.5, m)
        with np.errstate(invalid="ignore"):
            np.testing.assert_array_equal(risk.cvar_rows(rows, w2, alpha),
                                          _cvar_rows_reference(rows, w2, alpha))


def test_cvar_minorants_at_live_points_only():
    """The cvar steps' minorants at the live points only (cvar.live_points): the same bits
    there as over every point, 0 elsewhere, where the full minorant of a point with no
    active slot is 0 as well (the unprotectable points' ru_step sets to 0 itself)."""
    from uavjam_ros.solver import cvar, trajectory
    d, q, pa, pu, st, rng = _straight_state("cvar", 12)
    m = len(d.points)
    act = rng.uniform(size=st["f"].shape) < 0.6
    act[:, rng.choice(m, m // 3, replace=False)] = False
    cols = cvar.live_points(d, act)
    np.testing.assert_array_equal(cols, np.flatnonzero(~d.impossible & act.any(axis=0)))
    rest = np.setdiff1d(np.arange(m), cols)
    idle = np.setdiff1d(rest, np.flatnonzero(d.impossible))
    assert len(idle) > 10 and len(cols) > 10
    bob, eve = trajectory.q_terms(d, q, pa, pu, st)
    eve_c = {k: power.at_points(v, cols) for k, v in eve.items()}
    pairs = [
        (power.pa_minorant(d, st, pa, pu, act)[0],
         power.pa_minorant(d, st, pa, pu, act, cols)[0], pa * rng.uniform(0, 2, d.n)),
        (power.pu_minorant(d, st, pa, pu, act)[0],
         power.pu_minorant(d, st, pa, pu, act, cols)[0], rng.uniform(0, 1, d.n)),
        (lambda x: trajectory.q_surrogate_all(d, x, bob, eve, act),
         lambda x: trajectory.q_surrogate_all(d, x, bob, eve_c, power.at_points(act, cols),
                                              cols), q + rng.normal(0, 5.0, q.shape))]
    for full, part, x in pairs:
        a, b = full(x), part(x)
        np.testing.assert_array_equal(a[cols], b[cols])
        assert np.all(b[rest] == 0.0) and np.all(a[idle] == 0.0)
        assert np.any(a[cols] != 0.0)
    one = np.zeros_like(act)
    one[:, cols[0]] = True
    assert cvar.live_points(d, one) is None  # one column: a sum over slots of it may differ


def test_ru_step_asks_the_oracle_once_per_weights():
    """A column whose weights repeat the last one's is that column (the oracle is a function
    of the iterate and the weights): one oracle call fewer, the same step. Here the column
    lifts every point by 1 bit, so the worst points and the duals stay: the second column
    would be the first again."""
    from types import SimpleNamespace

    from uavjam_ros import risk
    from uavjam_ros.solver import cvar
    rng = np.random.default_rng(13)
    m = 50
    w = np.full(m, 1.0 / m)
    d = SimpleNamespace(prior_weights=w, weights=w.copy(), sc=SimpleNamespace(alpha=0.5),
                        impossible=np.zeros(m, bool))
    s0 = rng.normal(size=m)
    calls = []

    def oracle(x_k):
        def call():
            calls.append(d.weights.copy())
            return x_k
        return call

    x, value, s = cvar.ru_step(d, s0, lambda x: x * models.LN2, oracle(s0 + 1.0), columns=2)
    assert len(calls) == 1
    np.testing.assert_array_equal(x, s0 + 1.0)
    assert value == pytest.approx(risk.cvar_bits(s0 + 1.0, w, 0.5), rel=1e-12)
    # A column that reorders the points changes the duals: the oracle is asked again.
    calls.clear()
    flip = s0 + 3.0 * (s0 < np.median(s0))  # the worst half ends up best
    cvar.ru_step(d, s0, lambda x: x * models.LN2, oracle(flip), columns=2)
    assert len(calls) == 2 and not np.array_equal(calls[0], calls[1])


def test_active_is_computed_once_per_state():
    """ProblemData.active memoizes per state and phase, read-only (every step and column of
    one iterate asks for it), and equals a fresh computation."""
    from uavjam_ros.solver.problem import Phase
    sc = Scenario().replace(slot_s=10.0)
    d = ProblemData(sc, "cvar", None)
    q = baselines.straight_path(sc)
    pa, pu = baselines.constant_powers(sc)
    pa = pa.copy()
    pa[::7] = 0.0  # idle slots take the alpha > beta rule
    st = d.state(q, pa, pu)
    for phase in (Phase.TRUE, Phase.LOWER_BOUND):
        a = d.active(st, pa, pu, phase)
        assert d.active(st, pa, pu, phase) is a and not a.flags.writeable
        fresh = d.active(dict(d.rates(q, pa, pu)), pa, pu, phase)
        np.testing.assert_array_equal(a, fresh)
    assert not np.array_equal(d.active(st, pa, pu, Phase.TRUE),
                              d.active(st, pa, pu, Phase.LOWER_BOUND))


def test_eve_denominator_kept_per_jamming():
    """ProblemData.eve_den keeps P_u gamma0 / D_w + 1 of the last path and jamming (the P_a
    step changes neither): Eve's rates and her gain per watt take it, with the bits of the
    formula computed afresh; another jamming or path computes it again."""
    sc = Scenario().replace(slot_s=10.0)
    d = ProblemData(sc, "cvar", None)
    q = baselines.straight_path(sc)
    pa, pu = baselines.constant_powers(sc)
    d_b, d_w = d.distances(q)
    den = d.eve_den(pu, d_w)
    assert d.eve_den(pu.copy(), d_w) is den and not den.flags.writeable
    np.testing.assert_array_equal(den, pu[:, None] * d.g0 / d_w + 1.0)
    st = d.rates(q, pa * 0.5, pu)
    np.testing.assert_array_equal(st["re"], np.log1p(
        (pa * 0.5)[:, None] * d.c_aw[None] / (pu[:, None] * d.g0 / d_w + 1.0)))
    np.testing.assert_array_equal(d.eve_beta(pu, d_w),
                                  d.c_aw[None] / (pu[:, None] * d.g0 / d_w + 1.0))
    pu2 = pu * 1.5
    assert d.eve_den(pu2, d_w) is not den
    np.testing.assert_array_equal(d.rates(q, pa, pu2)["re"], np.log1p(
        pa[:, None] * d.c_aw[None] / (pu2[:, None] * d.g0 / d_w + 1.0)))
    q2 = q + 1.0
    d_w2 = d.distances(q2)[1]
    np.testing.assert_array_equal(d.rates(q2, pa, pu2)["re"], np.log1p(
        pa[:, None] * d.c_aw[None] / (pu2[:, None] * d.g0 / d_w2 + 1.0)))


def _runs_key(runs):
    """Everything a multistart reports, but the clock (step times)."""
    return [(r.q.tobytes(), r.pa.tobytes(), r.pu.tobytes(), r.f, r.history, r.stop, r.message,
             r.nit, r.init, r.tiebreak, r.screened_only, r.moves) for r in runs]


@pytest.mark.parametrize("objective", ["cvar", "expected"])
def test_two_process_multistart_is_the_one_process_one(objective):
    """ascent.multistart with jobs=2 (the later starts screened in a fork while the first is
    continued) gives the one-process runs to the bit, the same Clarabel status counts in the
    same order and the same progress in the same order, whether the first start leads or a
    later one does (its continuation then dropped)."""
    from uavjam_ros.solver import ascent, starts
    sc = Scenario().replace(slot_s=10.0)
    inits = starts.default_inits(ProblemData(sc, objective, None))
    assert len(inits) >= 3
    leads = set()
    for order in (inits, inits[::-1]):
        out = {}
        for jobs in (1, 2):
            d = ProblemData(sc, objective, None)
            seen = []
            runs = ascent.multistart(d, list(order), lambda i: seen.append(
                (i.start, i.iteration, i.objective_bps_hz, i.rel_change)), None, jobs=jobs)
            out[jobs] = (_runs_key(runs), list(d.conic_statuses.items()), seen)
        assert out[1][0] == out[2][0]
        assert out[1][1] == out[2][1] and out[1][1]
        assert out[1][2] == out[2][2]
        leads.add(out[1][0][0][8] == order[0])
    if objective == "cvar":  # the first start led in one order and not in the other
        assert leads == {True, False}
