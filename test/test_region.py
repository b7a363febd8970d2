"""Eve's region E: the evaluation grid and the optimization sample (MODEL.md sections 1, 4)."""
import numpy as np
import pytest

from uavjam_ros.region import RegionGeometry
from uavjam_ros.scenario import Scenario


def inside_E(p, sc):
    """E re-derived here: 2-D ellipse with foci Alice, Bob, minus the guard discs."""
    da = np.hypot(p[:, 0] - sc.alice_m[0], p[:, 1] - sc.alice_m[1])
    db = np.hypot(p[:, 0] - sc.bob_m[0], p[:, 1] - sc.bob_m[1])
    return (da + db <= 2 * sc.ellipse_a_m) & (da >= sc.guard_alice_m) & (db >= sc.guard_bob_m)


@pytest.mark.parametrize("sc", [Scenario(), Scenario(ellipse_a_m=200.0, guard_bob_m=10.0),
                                Scenario(bob_m=(200.0, 150.0, 0.0), ellipse_a_m=300.0,
                                         uav_start_m=(0.0, 50.0), uav_end_m=(200.0, 100.0))])
def test_evaluation_grid(sc):
    geo = RegionGeometry.of(sc)
    g = geo.evaluation_grid(sc.eval_grid_spacing_m)
    assert len(g) >= 10_000
    assert inside_E(g, sc).all()
    # the grid covers E: its cell count times the cell area is E's area (Monte Carlo)
    rng = np.random.default_rng(0)
    c = 0.5 * (np.array(sc.alice_m[:2]) + np.array(sc.bob_m[:2]))
    a = sc.ellipse_a_m
    box = rng.uniform(c - a, c + a, (400_000, 2))
    area_mc = inside_E(box, sc).mean() * (2 * a) ** 2
    spacing = np.min(np.linalg.norm(g[1:] - g[0], axis=1))
    assert len(g) * spacing ** 2 == pytest.approx(area_mc, rel=0.02)


def test_optimization_sample_is_stratified_and_reproducible():
    sc = Scenario()
    geo = RegionGeometry.of(sc)
    s = geo.optimization_sample(300)
    assert 280 <= len(s) <= 400 and inside_E(s, sc).all()
    assert np.array_equal(s, RegionGeometry.of(Scenario()).optimization_sample(300))
    # stratified: every quadrant around the ellipse centre holds points in proportion
    c = np.array([150.0, 0.0])
    quads = np.bincount(((s[:, 0] > c[0]) * 2 + (s[:, 1] > c[1])).astype(int), minlength=4)
    assert quads.min() > 0.15 * len(s)
