"""metrics reports what it used: the evaluation grid's actual spacing."""
import numpy as np
import pytest
from scipy.spatial import cKDTree

from uavjam_ros import baselines, metrics
from uavjam_ros.scenario import Scenario


@pytest.mark.parametrize("a_m,spacing_m", [(200.0, 2.56), (450.0, 5.0)])
def test_reported_spacing_is_the_grid_spacing(a_m, spacing_m):
    sc = Scenario(ellipse_a_m=a_m, uav_start_m=(50.0, 0.0), uav_end_m=(250.0, 0.0),
                  flight_time_s=100.0, slot_s=10.0)
    m = metrics.evaluate_plan(baselines.straight(sc), exact=False)
    ev = metrics.SecrecyEvaluator(sc)
    # the spacing of the points themselves: each one's nearest neighbour
    nn, _ = cKDTree(ev.points_xy_m).query(ev.points_xy_m, k=2)
    assert np.median(nn[:, 1]) == pytest.approx(spacing_m, rel=1e-9)
    assert m.evaluation_set.spacing_m == pytest.approx(spacing_m, rel=1e-9)
    assert m.evaluation_set.points == len(ev.points_xy_m) >= 10_000


def test_running_secrecy_keeps_only_sums_it_uses():
    """After a whole flight the running averages equal evaluate_plan's, and every sum it
    carries has been fed (no always-zero slots)."""
    sc = Scenario(slot_s=10.0, eval_grid_spacing_m=10.0)
    plan = baselines.straight(sc)
    ev = metrics.SecrecyEvaluator(sc)
    run = metrics.RunningSecrecy(ev)
    for q, pa, pu in zip(plan.q_xy_m, plan.source_power_w, plan.jam_power_w):
        fig, avg = run.add(q, pa, pu)
    assert np.all(run.sum_rates > 0) and len(run.sum_rates) == 3
    m = metrics.evaluate_plan(plan, exact=False)
    assert avg.secrecy_mean_bps_hz == pytest.approx(m.expected_bps_hz, rel=1e-12)
    assert avg.secrecy_worst_bps_hz == pytest.approx(m.worst_bps_hz, abs=1e-15)
    assert avg.bob_rate_bps_hz == pytest.approx(m.bob_rate_mean_bps_hz, rel=1e-12)
