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
    assert m["evaluation_set"]["spacing_m"] == pytest.approx(spacing_m, rel=1e-9)
    assert m["evaluation_set"]["points"] == len(ev.points_xy_m) >= 10_000
