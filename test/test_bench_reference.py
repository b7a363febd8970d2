"""The benchmark's naive cvxpy reference (bench/naive_reference.py) is an independent
implementation of Algorithm 1: on a small scenario it must follow the fast solver's
objective history step for step. No timing is asserted here (see bench/bench_planner.py)."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cvxpy")

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))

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
