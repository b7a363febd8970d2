"""`evaluate_plan` sums each distinct UAV state once (weighted by its slot count): its
numbers against a second implementation written here from MODEL.md section 3, slot by slot."""
import math

import numpy as np
import pytest

from uavjam_ros import baselines, metrics
from uavjam_ros.scenario import Scenario
from uavjam_ros.region import RegionGeometry


def brute_force_secrecy(sc, q, pa, pu, pts):
    """S(w) = mean_n max(0, R_b[n] - R_e[n](w)), one slot at a time, no shared code."""
    g0 = 10 ** (sc.beta0_db / 10)
    h2 = sc.altitude_m ** 2
    ab = math.dist(sc.alice_m[:2], sc.bob_m[:2])
    c_ab = g0 * ab ** (-sc.path_loss_exponent)
    c_aw = g0 * np.hypot(pts[:, 0] - sc.alice_m[0],
                         pts[:, 1] - sc.alice_m[1]) ** (-sc.path_loss_exponent)
    acc = np.zeros(len(pts))
    for (x, y), a, u in zip(q, pa, pu):
        d_b = (x - sc.bob_m[0]) ** 2 + (y - sc.bob_m[1]) ** 2 + h2
        r_b = math.log2(1 + math.exp(-0.5772156649015329) * a * c_ab / (u * g0 / d_b + 1))
        d_w = (x - pts[:, 0]) ** 2 + (y - pts[:, 1]) ** 2 + h2
        r_e = np.log2(1 + a * c_aw / (u * g0 / d_w + 1))
        acc += np.maximum(0.0, r_b - r_e)
    return acc / len(q)


@pytest.mark.parametrize("kind", ["hover", "straight"])
def test_grouped_states_match_slot_by_slot(kind):
    sc = Scenario().replace(slot_s=5.0, eval_grid_spacing_m=10.0)
    plan = (baselines.hover(sc, np.array([150.0, 250.0])) if kind == "hover"
            else baselines.straight(sc))
    # a jamming pattern that repeats, so equal states are spread over the flight
    k = np.arange(plan.n_slots)
    plan.jam_power_w = np.where(k % 3 == 0, sc.uav_power_avg_w, 0.5 * sc.uav_power_avg_w)
    uq, upa, upu, count = metrics.distinct_states(plan.q_xy_m, plan.source_power_w,
                                                  plan.jam_power_w)
    assert count.sum() == plan.n_slots
    if kind == "hover":
        assert len(uq) < plan.n_slots  # the hover slots collapse
    m = metrics.evaluate_plan(plan, exact=False)
    pts = RegionGeometry.of(sc).evaluation_grid(sc.eval_grid_spacing_m)
    s = brute_force_secrecy(sc, plan.q_xy_m, plan.source_power_w, plan.jam_power_w, pts)
    assert m.expected_bps_hz == pytest.approx(s.mean(), rel=1e-10, abs=1e-14)
    assert m.worst_bps_hz == pytest.approx(s.min(), rel=1e-10, abs=1e-14)
    assert m.positive_share == pytest.approx(np.mean(s > 0))
    cand = np.array([e[:2] for e in sc.eve_candidates_m])
    s_c = brute_force_secrecy(sc, plan.q_xy_m, plan.source_power_w, plan.jam_power_w, cand)
    got = [c.secrecy_bps_hz for c in m.at_candidates]
    assert got == pytest.approx(list(s_c), rel=1e-10, abs=1e-14)


def test_exact_rates_grouped_match_ungrouped():
    """The exact-ergodic figures with and without grouping (the same formula, N vs U rows)."""
    sc = Scenario().replace(slot_s=5.0, eval_grid_spacing_m=10.0)
    plan = baselines.hover(sc, np.array([300.0, 70.0]))
    ev = metrics.SecrecyEvaluator(sc)
    s_all, rb_all = ev.exact_secrecy_per_point(plan.q_xy_m, plan.source_power_w, plan.jam_power_w)
    m = metrics.evaluate_plan(plan, exact=True).exact_ergodic
    assert m.expected_bps_hz == pytest.approx(s_all.mean(), rel=1e-12)
    assert m.worst_bps_hz == pytest.approx(s_all.min(), rel=1e-12, abs=1e-15)
    assert m.bob_rate_mean_bps_hz == pytest.approx(rb_all, rel=1e-12)


def test_distinct_states_against_numpy_unique():
    """Repeats both consecutive (hover) and scattered, against np.unique over the rows."""
    rng = np.random.default_rng(7)
    n = 5000
    q = rng.integers(0, 6, (n, 2)).astype(float)
    q[1000:3000] = [2.5, 1.5]  # a hover
    pa, pu = rng.integers(0, 3, n) * 0.5, rng.integers(0, 2, n) * 0.01
    uq, upa, upu, count = metrics.distinct_states(q, pa, pu)
    want, want_count = np.unique(np.column_stack([q, pa, pu]), axis=0, return_counts=True)
    assert np.array_equal(np.column_stack([uq, upa, upu]), want)
    assert np.array_equal(count, want_count)
