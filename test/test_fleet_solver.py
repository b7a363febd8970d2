"""Issue 18 items 2 and 8: the fleet solver (K = 2) against brute force on a tiny case, every
iterate separated, the history monotone, and never below the single-UAV plan it emulates."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from uavjam_ros import baselines, metrics
from uavjam_ros.planfile import check_fleet_constraints, check_plan
from uavjam_ros.scenario import Scenario, load_scenario
from uavjam_ros.solver import ascent as ascent_mod, solve
from uavjam_ros.solver.fleet import FleetData

import fleet_reference
from test_fleet_metrics import independent_secrecy

#: N = 2 slots of 20 s at 3 m/s (60 m a slot), two vehicles 60 m apart around a known Eve
#: at (150, 250), where jamming helps.
EVE = (150.0, 250.0)
TINY = dict(flight_time_s=40.0, slot_s=20.0, opt_sample_points=3, max_iterations=60,
            uavs=[{"uav_start_m": [110.0, 220.0], "uav_end_m": [190.0, 220.0],
                   "altitude_m": 60.0},
                  {"uav_start_m": [110.0, 280.0], "uav_end_m": [190.0, 280.0]}])


def tiny() -> Scenario:
    return Scenario().replace(**TINY)


def slot_secrecy(sc: Scenario, uav_xyz, pa, pu, pts) -> np.ndarray:
    """max(0, R_b - R_e(w)) of one slot for C states at once (MODEL.md sections 3 and 8):
    uav_xyz (K, C, 3), pa (C,), pu (K, C), pts (M, 2) -> (C, M)."""
    g0 = 10.0 ** (sc.beta0_db / 10.0)
    alice, bob = np.array(sc.alice_m, float), np.array(sc.bob_m, float)
    w = np.column_stack([pts, np.zeros(len(pts))])
    j_b = sum(pu[k] * g0 / ((uav_xyz[k] - bob) ** 2).sum(-1) for k in range(len(pu)))
    j_w = sum(pu[k][:, None] * g0 / ((uav_xyz[k][:, None] - w[None]) ** 2).sum(-1)
              for k in range(len(pu)))
    c_ab = g0 * np.linalg.norm(bob - alice) ** -sc.path_loss_exponent
    c_aw = g0 * np.linalg.norm(w - alice, axis=1) ** -sc.path_loss_exponent
    r_b = np.log2(1.0 + np.exp(-np.euler_gamma) * pa * c_ab / (j_b + 1.0))
    r_e = np.log2(1.0 + pa[:, None] * c_aw[None] / (j_w + 1.0))
    return np.maximum(0.0, r_b[:, None] - r_e)


def grid_best(sc: Scenario, points, weights) -> float:
    """The best weighted secrecy over a grid of feasible plans of N = 2 slots: q_k[0] on a
    20 m grid of the reachable lens (q_k[1] is the end), P_a and each P_u on levels that keep
    the peak and average limits, the vehicles separated."""
    lens, ends = [], []
    for k in range(sc.k):
        v = sc.vehicle(k)
        xs = np.arange(-60.0, 61.0, 20.0)
        cand = np.stack(np.meshgrid(xs, xs), -1).reshape(-1, 2) + v.q0_m
        ok = ((np.linalg.norm(cand - v.q0_m, axis=1) <= v.step_m)
              & (np.linalg.norm(cand - v.qf_m, axis=1) <= v.step_m))
        lens.append(np.column_stack([cand[ok], np.full(ok.sum(), v.altitude_m)]))
        ends.append(np.array([*v.qf_m, v.altitude_m]))
    avg, peak = sc.source_power_avg_w, sc.source_power_peak_w
    pa0 = np.array([x for x in np.linspace(0.0, 2 * avg, 9) if max(x, 2 * avg - x) <= peak])
    combos = []  # (pa0, pu_00, pu_01, pu_10, pu_11) with every average and peak limit kept
    fleet = [sc.vehicle(k) for k in range(sc.k)]
    lv = [np.array([0.0, 1e-3, 3e-3, 6e-3, 1e-2, 3e-2, 0.1, 1.0, 2.0]) * u.uav_power_avg_w
          for u in fleet]
    for pa, a0, a1, b0, b1 in itertools.product(pa0, lv[0], lv[0], lv[1], lv[1]):
        u0, u1 = fleet
        if (a0 + a1 <= 2 * u0.uav_power_avg_w * (1 + 1e-12) and max(a0, a1) <= u0.uav_power_peak_w
                and b0 + b1 <= 2 * u1.uav_power_avg_w * (1 + 1e-12)
                and max(b0, b1) <= u1.uav_power_peak_w):
            combos.append((pa, a0, a1, b0, b1))
    c = np.array(combos)
    n_c = len(c)
    end_xyz = np.stack([np.repeat(e[None], n_c, 0) for e in ends])
    s1 = slot_secrecy(sc, end_xyz, 2 * avg - c[:, 0], np.stack([c[:, 2], c[:, 4]]), points)
    best = 0.0
    for p0, p1 in itertools.product(lens[0], lens[1]):
        if np.sum((p0 - p1) ** 2) < sc.separation_m ** 2:
            continue
        xyz = np.stack([np.repeat(p0[None], n_c, 0), np.repeat(p1[None], n_c, 0)])
        s0 = slot_secrecy(sc, xyz, c[:, 0], np.stack([c[:, 1], c[:, 3]]), points)
        best = max(best, float(((0.5 * (s0 + s1)) @ weights).max()))
    return best


def test_tiny_fleet_reaches_the_brute_force_best_and_the_evaluator_agrees():
    sc = tiny()
    res = solve(sc, "known", eve_xy_m=EVE)
    d = FleetData(sc, "known", EVE)
    plan = res.plan
    assert res.success and check_plan(plan).ok
    s = independent_secrecy(sc, plan.q_xy_m, plan.source_power_w, plan.jam_power_w, d.points)
    assert abs(float(d.weights @ s) - res.fun) <= 1e-9 * max(1.0, res.fun)
    best = grid_best(sc, d.points, d.weights)
    assert best > 0.0
    assert res.fun >= best - 1e-3 * best, (res.fun, best)


class Recorder:
    """Wraps the ascent's iteration to keep every iterate it returns."""

    def __init__(self, monkeypatch) -> None:
        self.iterates = []
        inner = ascent_mod.iteration

        def iteration(d, x, f, phase, moves=None):
            out = inner(d, x, f, phase, moves)
            self.iterates.append((d, out[0]))
            return out

        monkeypatch.setattr(ascent_mod, "iteration", iteration)


SHORT_UAVS = [{"uav_start_m": [60.0, 80.0], "uav_end_m": [240.0, 80.0]},
              {"uav_start_m": [60.0, 140.0], "uav_end_m": [240.0, 140.0]}]


#: cvar at alpha = 0.8, where the CVaR of this case is positive (at 0.5 it is 0 for every
#: plan we found, and flat).
@pytest.mark.parametrize("objective, eve, extra", [
    ("expected", None, {}), ("known", (300.0, 70.0), {}), ("coverage", None, {}),
    ("cvar", None, {"alpha": 0.8})])
def test_every_iterate_is_separated_and_the_history_monotone(monkeypatch, objective, eve,
                                                              extra):
    sc = load_scenario(fleet_reference.short_path(), {
        "uavs": [{"uav_start_m": [100.0, 80.0], "uav_end_m": [200.0, 80.0]},
                 {"uav_start_m": [100.0, 140.0], "uav_end_m": [200.0, 140.0]}],
        "separation_m": 55.0, "max_iterations": 20, "flight_time_s": 40.0,
        "opt_sample_points": 120, **extra})
    rec = Recorder(monkeypatch)
    res = solve(sc, objective, eve_xy_m=eve)
    fleet_its = [x for d, x in rec.iterates if d.k == 2]
    assert len(fleet_its) >= 10
    closest = []
    for q, pa, pu in fleet_its:
        rep = check_fleet_constraints(sc, q, pa, pu)
        assert rep.ok, rep
        assert rep.min_separation_m >= 55.0 - 1e-6
        closest.append(rep.min_separation_m)
    if objective == "expected":  # the separation binds: the tangent constraint was at work
        assert min(closest) < 60.0
    h = np.array(res.history)
    assert np.all(np.diff(h) >= -1e-12 * max(1.0, abs(h).max()))
    assert res.success and check_plan(res.plan).ok
    m = metrics.evaluate_plan(res.plan, exact=False)
    assert m.expected_bps_hz > 0.0


@pytest.mark.parametrize("objective, eve, extra", [("expected", None, {}),
                                                   ("cvar", None, {"alpha": 0.8})])
def test_never_below_the_single_uav_plan_it_can_emulate(objective, eve, extra):
    """Each vehicle on its single-UAV optimum, the other parked and silent, is a start: the
    fleet ends at least at the best (such a plan scores the same for the fleet:
    test_fleet_metrics)."""
    sc = load_scenario(fleet_reference.short_path(), {
        "uavs": [{"uav_start_m": [100.0, 80.0], "uav_end_m": [200.0, 80.0]},
                 {"uav_start_m": [100.0, 140.0], "uav_end_m": [200.0, 140.0]}],
        "separation_m": 30.0, "max_iterations": 20, "flight_time_s": 40.0,
        "opt_sample_points": 120, **extra})
    res = solve(sc, objective, eve_xy_m=eve)
    starts = [s["init"] for s in res.plan.extra["solver"]["starts"]]
    for vid in sc.vehicle_ids:
        assert f"{vid}'s single-UAV optimum, the others parked" in starts
    best = max(solve(sc.vehicle(k), objective, eve_xy_m=eve).fun for k in range(sc.k))
    assert res.fun >= best - 1e-12


def test_fleet_straight_baseline_is_feasible_and_scored():
    sc = load_scenario(fleet_reference.short_path(), {"uavs": SHORT_UAVS})
    plan = baselines.straight(sc)
    assert check_plan(plan).ok and plan.k == 2
    assert metrics.evaluate_plan(plan, exact=False).expected_bps_hz >= 0.0


@pytest.mark.parametrize("objective, extra", [("worst", {}), ("cvar", {"alpha": 0.7})])
def test_worst_and_cvar_climb_a_tiny_fleet_separated_and_above_its_singles(monkeypatch,
                                                                           objective, extra):
    """worst (lexicographic: from the fleet's `expected` optimum and from each vehicle's
    single-UAV worst-case plan, the other parked) and cvar on the tiny all-protectable
    fleet of test_fleet_blocks (N = 6, 14 points, vehicles 60 m apart, separation_m 55):
    every accepted iterate keeps every constraint, the history never decreases, and the
    fleet ends at least at the best single-UAV plan it can emulate."""
    from test_fleet_blocks import SC_ALL

    sc = SC_ALL.replace(separation_m=55.0, max_iterations=30, **extra)
    rec = Recorder(monkeypatch)
    res = solve(sc, objective)
    fleet_its = [x for d, x in rec.iterates if d.k == 2]
    assert len(fleet_its) >= 10
    for q, pa, pu in fleet_its:
        rep = check_fleet_constraints(sc, q, pa, pu)
        assert rep.ok and rep.min_separation_m >= 55.0 - 1e-6, rep
    h = np.array(res.history)
    assert np.all(np.diff(h) >= -1e-12 * max(1.0, abs(h).max()))
    assert res.success and check_plan(res.plan).ok
    best = max(solve(sc.vehicle(k), objective).fun for k in range(sc.k))
    assert best > 0.0
    assert res.fun >= best - 1e-12, (res.fun, best)
    if objective == "worst":  # the lexicographic starts are all there
        starts = [s["init"] for s in res.plan.extra["solver"]["starts"]]
        assert any(s.startswith("expected optimum") for s in starts)
        for vid in sc.vehicle_ids:
            assert f"{vid}'s single-UAV optimum, the others parked" in starts


@pytest.mark.slow
def test_paper_ascent_on_a_fleet_is_separated_monotone_and_silences_the_jamming(monkeypatch):
    """paper (the ascent from the jamming iterate of test_fleet_blocks, separation_m 30,
    a few iterations: the model's P_a steps are slow): every iterate is separated, the
    history never decreases and every vehicle's jamming ends at 0 (MODEL.md section 5; the
    path step itself: test_fleet_blocks.py)."""
    from test_fleet_blocks import SC, iterate

    sc = SC.replace(separation_m=30.0)
    d = FleetData(sc, "paper", None)
    rec = Recorder(monkeypatch)
    run = ascent_mod.ascent(d, ("iterate", iterate(sc)), None, None, "test", max_iterations=2)
    assert len(rec.iterates) >= 2
    for _, (q, pa, pu) in rec.iterates:
        rep = check_fleet_constraints(sc, q, pa, pu)
        assert rep.ok and rep.min_separation_m >= 30.0 - 1e-6, rep
    h = np.array(run.history)
    assert np.all(np.diff(h) >= -1e-12) and h[-1] > h[0]
    assert np.all(run.pu == 0.0)  # and then no path matters: the path step keeps it
