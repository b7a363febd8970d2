"""Algorithm 1: monotone histories, feasible plans, and the comparisons of issue 2.

Scenarios keep Table I geometry and powers but use 5 s slots (N = 60) so the suite is fast.
"""
from pathlib import Path

import numpy as np
import pytest

from uavjam_ros import baselines, metrics, models, solver
from uavjam_ros.scenario import Scenario

SC = Scenario(slot_s=5.0, opt_sample_points=80)
CANDIDATES = [tuple(e[:2]) for e in Scenario().eve_candidates_m]


def independent_constraint_check(sc, q, pa, pu):
    """Constraints re-derived here from MODEL.md section 1, not through planfile."""
    h = sc.altitude_m
    pts = np.vstack([[*sc.uav_start_m], q])
    steps = np.hypot(*np.diff(pts, axis=0).T)
    assert steps.max() <= sc.max_speed_mps * sc.slot_s + 1e-6
    assert np.hypot(*(q[-1] - np.array(sc.uav_end_m))) <= 1e-6
    da = np.sqrt((q[:, 0] - sc.alice_m[0]) ** 2 + (q[:, 1] - sc.alice_m[1]) ** 2 + h * h)
    db = np.sqrt((q[:, 0] - sc.bob_m[0]) ** 2 + (q[:, 1] - sc.bob_m[1]) ** 2 + h * h)
    assert (da + db).max() <= 2 * sc.ellipse_a_m + 1e-6
    for p, avg_dbm, peak_dbm in ((pa, sc.source_power_avg_dbm, sc.source_power_peak_dbm),
                                 (pu, sc.uav_power_avg_dbm, sc.uav_power_peak_dbm)):
        assert p.min() >= -1e-9
        assert p.max() <= 10 ** (peak_dbm / 10) / 1000 + 1e-9
        assert p.mean() <= 10 ** (avg_dbm / 10) / 1000 + 1e-9


def brute_secrecy(sc, q, pa, pu, w):
    """S(w) straight from the formulas of MODEL.md section 3, one slot at a time."""
    g0 = 10 ** (sc.beta0_db / 10)
    psi = sc.path_loss_exponent
    wa, wb = np.array(sc.alice_m[:2]), np.array(sc.bob_m[:2])
    tot = 0.0
    for n in range(len(q)):
        db = np.sum((q[n] - wb) ** 2) + sc.altitude_m ** 2
        dw = np.sum((q[n] - w) ** 2) + sc.altitude_m ** 2
        sb = (np.exp(-0.5772156649) * pa[n] * g0 * np.linalg.norm(wb - wa) ** -psi
              / (pu[n] * g0 / db + 1))
        se = pa[n] * g0 * np.linalg.norm(w - wa) ** -psi / (pu[n] * g0 / dw + 1)
        tot += max(0.0, np.log2(1 + sb) - np.log2(1 + se))
    return tot / len(q)


@pytest.fixture(scope="module")
def results():
    out = {"expected": solver.solve(SC, "expected"), "worst": solver.solve(SC, "worst"),
           "paper": solver.solve(SC, "paper")}
    for e in CANDIDATES:
        out[("known", e)] = solver.solve(SC, "known", eve_xy_m=e)
    return out


def test_histories_never_decrease(results):
    for key, r in results.items():
        h = np.array(r.history)
        assert len(h) == r.nit + 1 or (r.nit and len(h) >= 2), key
        assert np.all(np.diff(h) >= -1e-9 * max(1.0, abs(h).max())), (key, h)
        assert r.fun == pytest.approx(h[-1])
        assert r.plan is r.x
        # success is computed: an acceptable stop and a feasible plan (see the tests below)
        assert r.success and r.stop in (solver.StopReason.CONVERGED, solver.StopReason.KEPT_START,
                                        solver.StopReason.MAX_ITERATIONS), (key, r.stop, r.message)


def test_every_plan_satisfies_every_constraint(results):
    for key, r in results.items():
        p = r.plan
        independent_constraint_check(SC, p.q_xy_m, p.source_power_w, p.jam_power_w)


def test_known_objective_value_is_the_secrecy_at_eve(results):
    for e in CANDIDATES:
        p = results[("known", e)].plan
        assert results[("known", e)].fun == pytest.approx(
            brute_secrecy(SC, p.q_xy_m, p.source_power_w, p.jam_power_w, np.array(e)),
            rel=1e-9, abs=1e-12)


def test_known_beats_straight_and_hover_where_secrecy_is_possible(results):
    ev = metrics.SecrecyEvaluator(SC)
    for e in CANDIDATES:
        w = np.array(e)
        known = results[("known", e)].fun
        base = [brute_secrecy(SC, b.q_xy_m, b.source_power_w, b.jam_power_w, w)
                for b in (baselines.straight(SC), baselines.hover(SC, w))]
        c_aw = models.ground_gain(np.linalg.norm(w - ev.alice_xy), SC.gamma0,
                                  SC.path_loss_exponent)
        impossible = models.secrecy_impossible(c_aw, ev.c_ab, np.linalg.norm(w - ev.bob_xy),
                                               SC.altitude_m)
        if impossible:
            # Provably no plan can give this Eve positive secrecy (models.secrecy_impossible):
            # all three are exactly 0.
            assert known == 0.0 and max(base) == 0.0, (e, known, base)
        else:
            assert known > max(base) * (1 + 1e-6) and known > 0, (e, known, base)
    # (300, 20) is the one that cannot be beaten: 20 m from Bob.
    assert [e for e in CANDIDATES if models.secrecy_impossible(
        models.ground_gain(np.hypot(*e), SC.gamma0, SC.path_loss_exponent), ev.c_ab,
        np.hypot(e[0] - 300, e[1]), SC.altitude_m)] == [(300.0, 20.0)]


def test_expected_and_worst_beat_straight_on_evaluation_grid(results):
    straight = metrics.evaluate_plan(baselines.straight(SC), exact=False)
    for name in ("expected", "worst"):
        m = metrics.evaluate_plan(results[name].plan, exact=False)
        assert m.expected_bps_hz > 1.5 * straight.expected_bps_hz, (name, m, straight)
        assert m.worst_bps_hz >= straight.worst_bps_hz


def test_expected_metric_against_brute_force_on_a_few_points(results):
    p = results["expected"].plan
    ev = metrics.SecrecyEvaluator(SC)
    pts = ev.points_xy_m[:: len(ev.points_xy_m) // 7][:7]
    s = ev.secrecy_per_point(p.q_xy_m, p.source_power_w, p.jam_power_w, pts,
                             models.ground_gain(np.linalg.norm(pts - ev.alice_xy, axis=1),
                                                SC.gamma0, 3.4))
    for w, v in zip(pts, s):
        assert v == pytest.approx(
            brute_secrecy(SC, p.q_xy_m, p.source_power_w, p.jam_power_w, w), rel=1e-9, abs=1e-14)


def test_paper_model_optimum_has_no_jamming_and_path_does_not_matter(results):
    r = results["paper"]
    p = r.plan
    assert np.all(p.jam_power_w == 0.0)
    d = solver.ProblemData(SC, "paper", None)
    f0 = d.objective_value(p.q_xy_m, p.source_power_w, p.jam_power_w)
    rng = np.random.default_rng(3)
    # Any other feasible path gives the same objective when P_u = 0 ...
    for q in (baselines.straight_path(SC), baselines.hover_path(SC, np.array([150.0, 250.0])),
              baselines.hover_path(SC, np.array([300.0, 0.0]))):
        assert d.objective_value(q, p.source_power_w, p.jam_power_w) == pytest.approx(
            f0, rel=1e-13)
    # ... and any jamming lowers it, wherever the UAV is.
    for _ in range(5):
        pu = rng.uniform(0, SC.uav_power_peak_w, SC.n_slots)
        pu *= min(1.0, SC.uav_power_avg_w / pu.mean())
        for q in (p.q_xy_m, baselines.hover_path(SC, np.array([300.0, 0.0]))):
            assert d.objective_value(q, p.source_power_w, pu) < f0
    # The power step is the concave optimum: perturbing P_a within the limits loses.
    for _ in range(5):
        pa = np.clip(p.source_power_w + rng.normal(0, 0.05, SC.n_slots), 0, SC.source_power_peak_w)
        pa *= min(1.0, SC.source_power_avg_w / pa.mean())
        assert d.objective_value(p.q_xy_m, pa, p.jam_power_w) <= f0 + 1e-12


def test_worst_reports_the_points_no_plan_can_protect(results):
    info = results["worst"].plan.extra["solver"]["point_set"]
    assert "can never have positive secrecy" in info
    # and metrics on the full grid agree: some points are 0 for this plan
    m = metrics.evaluate_plan(results["worst"].plan, exact=False)
    assert m.worst_bps_hz == 0.0


def test_stop_request_and_bad_objective():
    with pytest.raises(ValueError, match="objective"):
        solver.solve(SC, "best")
    with pytest.raises(ValueError, match="eve"):
        solver.solve(SC, "known")
    calls = []
    r = solver.solve(SC, "expected", init="straight", progress=calls.append,
                     should_stop=lambda: len(calls) >= 2)
    assert r.nit <= 3 and "stopped" in r.message
    assert not r.success and r.stop is solver.StopReason.STOPPED  # a cut-short run is no success
    independent_constraint_check(SC, r.plan.q_xy_m, r.plan.source_power_w, r.plan.jam_power_w)


def test_stop_before_the_first_iteration_still_gives_the_feasible_start():
    r = solver.solve(SC, "expected", should_stop=lambda: True)
    assert not r.success and r.nit == 0 and "stopped" in r.message
    independent_constraint_check(SC, r.plan.q_xy_m, r.plan.source_power_w, r.plan.jam_power_w)


def test_iteration_budget_is_an_acceptable_stop():
    r = solver.solve(SC.replace(max_iterations=2), "expected", init="straight")
    assert r.success and not r.converged and r.nit == 2 and "max_iterations" in r.message


def test_an_infeasible_best_plan_is_not_a_success(monkeypatch):
    """If the best run's plan broke a constraint (the steps never allow it; here we make
    one), solve says so instead of returning success."""
    from uavjam_ros.solver import api

    real = api.multistart

    def jumpy(d, inits, progress, should_stop, **kw):
        runs = real(d, inits, progress, should_stop, **kw)
        runs[0].q = runs[0].q.copy()
        runs[0].q[len(runs[0].q) // 2] += 5 * SC.step_m  # one slot jumps too far
        return runs

    monkeypatch.setattr(api, "multistart", jumpy)
    r = solver.solve(SC.replace(max_iterations=2), "expected", init="straight")
    assert not r.success and "speed" in r.message


# -- issue 17: the worst case moves the path, counts its iterations, no idle jamming -------
SC_ALL = SC.replace(guard_alice_m=400.0)  # every point of E can be protected


def test_worst_moves_the_path_and_beats_the_expected_optimums_worst_case():
    """With all of E protectable the expected optimum has a positive worst case; `worst`
    starts there and must climb it, moving the path (its Q step: on 438f540 the path was
    exactly its start, q_step_worst returned None)."""
    from uavjam_ros.solver.problem import ProblemData

    exp = solver.solve(SC_ALL, "expected")
    wst = solver.solve(SC_ALL, "worst")
    d = ProblemData(SC_ALL, "worst", None)
    ep = exp.plan
    exp_worst = d.objective_value(ep.q_xy_m, ep.source_power_w, ep.jam_power_w)
    assert exp_worst > 0.0
    assert wst.plan.extra["solver"]["init"].startswith("expected optimum")
    assert np.abs(wst.plan.q_xy_m - ep.q_xy_m).max() > 0.1  # metres
    p = wst.plan
    got = d.objective_value(p.q_xy_m, p.source_power_w, p.jam_power_w)
    assert got == pytest.approx(wst.fun, abs=1e-12)
    assert got > exp_worst * 1.01
    # the worst case straight from MODEL.md at the optimizer's points
    brute = min(brute_secrecy(SC_ALL, p.q_xy_m, p.source_power_w, p.jam_power_w, w)
                for w in d.points)
    assert brute == pytest.approx(got, rel=1e-9)
    independent_constraint_check(SC_ALL, p.q_xy_m, p.source_power_w, p.jam_power_w)


def test_worst_reports_the_iterations_it_logged(results):
    """`worst` climbs from the expected optimum; its result counts the iterations that
    climb logged (on 438f540 a kept start reported 0 after logging 40)."""
    calls = []
    r = solver.solve(SC, "worst", progress=calls.append)
    climbed = [c for c in calls if c.start == "worst case from the expected optimum"]
    assert climbed and r.nit == len(climbed) == r.plan.iterations
    assert len(r.history) == r.nit + 1
    assert r.fun == pytest.approx(results["worst"].fun, abs=1e-12)


@pytest.fixture(scope="module")
def sitl_plans():
    from uavjam_ros.scenario import load_scenario

    sc = load_scenario(REPO_SCENARIOS / "sitl_short.yaml")
    out = {o: solver.solve(sc, o) for o in ("expected", "worst", "paper", "cvar", "coverage")}
    out["known"] = solver.solve(sc, "known", eve_xy_m=CANDIDATES[0])
    return sc, out


REPO_SCENARIOS = Path(__file__).resolve().parent.parent / "config" / "scenarios"


def test_no_jamming_where_alice_is_silent(sitl_plans):
    """MODEL.md section 3: with P_a = 0 both SINRs are 0 whatever P_u, so jamming there is
    wasted budget (on 438f540 the expected plan left Alice at 0 W for its last 6 slots and
    jammed ~35 uW). No objective's plan may jam in a silent slot; the budget freed is
    not spent (the average limit holds), and the objective is the one reported."""
    from uavjam_ros.solver.problem import ProblemData

    sc, plans = sitl_plans
    for name, r in plans.items():
        p = r.plan
        d = ProblemData(sc, name, CANDIDATES[0] if name == "known" else None)
        assert d.objective_value(p.q_xy_m, p.source_power_w, p.jam_power_w) == r.fun, name
        silent = p.source_power_w <= 0
        assert not np.any(p.jam_power_w[silent] > 0), (
            name, np.flatnonzero(silent & (p.jam_power_w > 0)))
        assert p.jam_power_w.mean() <= sc.uav_power_avg_w * (1 + 1e-12)
        independent_constraint_check(sc, p.q_xy_m, p.source_power_w, p.jam_power_w)
        assert r.success, (name, r.message)
