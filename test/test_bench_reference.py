"""The benchmark's naive cvxpy reference (bench/naive_reference.py) is an independent
implementation of Algorithm 1: on a small scenario it must follow the fast solver's
objective history step for step. No timing is asserted here (see bench/bench_planner.py)."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))

import naive_reference  # noqa: E402
from naive_reference import naive_solve  # noqa: E402

from uavjam_ros import solver  # noqa: E402
from uavjam_ros.scenario import Scenario  # noqa: E402

ITERATIONS = 6
#: Clarabel solves each step to ~1e-9; the closed-form / Newton steps to ~1e-12.
REL_AGREE = 1e-4


@pytest.fixture(scope="module")
def runs():
    # T = 300 s, 10 s slots: N = 30, V delta = 30 m (600 m to cover in 900 m of reach).
    sc = Scenario().replace(slot_s=10.0, opt_sample_points=20, max_iterations=ITERATIONS,
                            rel_tol=1e-12)
    fast = solver.solve(sc, "expected", init="straight")
    naive = naive_solve(sc, "expected", init="straight")
    return sc, fast, naive


def test_reference_history_matches_solver(runs):
    _, fast, naive = runs
    h_fast, h_naive = np.array(fast.history), np.array(naive["history"])
    assert len(h_fast) == len(h_naive) == ITERATIONS + 1
    assert h_fast[-1] > 2.0 * h_fast[0]  # the run does climb: the comparison is not trivial
    rel = np.abs(h_naive - h_fast) / np.maximum(np.abs(h_fast), 1e-12)
    assert rel.max() < REL_AGREE, f"histories differ: fast {h_fast}, naive {h_naive}"


def test_both_histories_non_decreasing(runs):
    _, fast, naive = runs
    for h in (np.array(fast.history), np.array(naive["history"])):
        assert np.all(np.diff(h) >= -1e-12 * np.maximum(1.0, np.abs(h[1:])))


def test_reference_plan_feasible_and_close(runs):
    from uavjam_ros.planfile import check_constraints
    sc, fast, naive = runs
    assert check_constraints(sc, naive["q"], naive["pa"], naive["pu"]).ok
    assert naive["f"] == pytest.approx(fast.fun, rel=REL_AGREE)
    # the iterates themselves agree (path in metres, powers relative to the peak)
    assert np.max(np.abs(naive["q"] - fast.plan.q_xy_m)) < 1.0
    assert np.max(np.abs(naive["pa"] - fast.plan.source_power_w)) < 1e-2 * sc.source_power_peak_w
    assert np.max(np.abs(naive["pu"] - fast.plan.jam_power_w)) < 1e-2 * sc.uav_power_peak_w


def test_the_two_objectives_agree_on_any_plan(runs):
    """The reference's objective (written from MODEL.md) against the solver's, on the
    solver's plan and on a plan with idle and jamming-free slots."""
    sc, fast, _ = runs
    ref = naive_reference.Problem(sc, "expected", None)
    mine = solver.ProblemData(sc, "expected", None)
    p = fast.plan
    pa, pu = p.source_power_w.copy(), p.jam_power_w.copy()
    pa[::4], pu[1::3] = 0.0, 0.0
    for plan in ((p.q_xy_m, p.source_power_w, p.jam_power_w), (p.q_xy_m, pa, pu)):
        assert ref.objective(*plan) == pytest.approx(mine.objective_value(*plan), rel=1e-12)
    assert ref.objective(p.q_xy_m, p.source_power_w, p.jam_power_w) == pytest.approx(fast.fun,
                                                                                      rel=1e-12)


def test_the_two_active_sets_agree(runs):
    """Which (slot, point) terms minorize max(0, f), including slots where P_a = 0."""
    sc, fast, _ = runs
    ref = naive_reference.Problem(sc, "expected", None)
    mine = solver.ProblemData(sc, "expected", None)
    p = fast.plan
    pa, pu = p.source_power_w.copy(), p.jam_power_w.copy()
    pa[::3] = 0.0
    ch = naive_reference._channels(ref, p.q_xy_m, pa, pu)
    ns, ws = naive_reference._active_pairs(ref, ch, pa, pu)
    act = mine.active(mine.state(p.q_xy_m, pa, pu), pa, pu, solver.Phase.TRUE)
    assert 0 < act[::3].sum() < act[::3].size   # the idle branch picks some, not all
    assert set(zip(ns.tolist(), ws.tolist())) == set(zip(*map(list, np.nonzero(act))))


def test_reference_start_is_the_straight_line(runs):
    from uavjam_ros import baselines

    sc, _, _ = runs
    q, pa, pu = naive_reference.Problem(sc, "expected", None).straight_start()
    assert np.allclose(q, baselines.straight_path(sc), rtol=0, atol=1e-9)
    assert np.allclose(pa, sc.source_power_avg_w) and np.allclose(pu, sc.uav_power_avg_w)
