"""Baselines of MODEL.md section 4 are feasible and do what they say."""
import numpy as np
import pytest

from uavjam_ros import baselines
from uavjam_ros.scenario import Scenario


def steps(sc, q):
    return np.linalg.norm(np.diff(np.vstack([sc.q0_m, q]), axis=0), axis=1)


def test_straight_is_constant_speed_line():
    sc = Scenario()
    q = baselines.straight_path(sc)
    s = steps(sc, q)
    assert np.allclose(s, 600.0 / 600) and np.allclose(q[-1], sc.qf_m)
    assert np.allclose(q[:, 1], 100.0)
    pa, pu = baselines.constant_powers(sc)
    assert np.allclose(pa, 1.0) and np.allclose(pu, 0.01)


@pytest.mark.parametrize("seed", range(20))
def test_hover_is_feasible_for_random_targets_and_tight_times(seed):
    rng = np.random.default_rng(seed)
    start = rng.uniform(-100, 400, 2)
    end = rng.uniform(-100, 400, 2)
    dist = np.linalg.norm(end - start)
    slot = float(rng.choice([0.5, 1.0, 2.0]))
    n_min = int(np.ceil(dist / (3.0 * slot))) + 1
    n = n_min + int(rng.integers(0, 40))
    sc = Scenario(uav_start_m=tuple(start), uav_end_m=tuple(end), slot_s=slot,
                  flight_time_s=n * slot)
    target = rng.uniform(-150, 450, 2)
    q = baselines.hover_path(sc, target)
    assert len(q) == sc.n_slots
    assert steps(sc, q).max() <= sc.step_m + 1e-9
    assert np.linalg.norm(q[-1] - sc.qf_m) < 1e-9


def test_hover_reaches_and_holds_above_eve_when_time_allows():
    sc = Scenario()
    e = np.array([150.0, 250.0])
    q = baselines.hover_path(sc, e)
    at = np.linalg.norm(q - e, axis=1) < 1e-9
    # time left after flying q0 -> e -> qf at V, in slots
    spare = sc.n_slots - (np.linalg.norm(e - sc.q0_m) + np.linalg.norm(sc.qf_m - e)) / sc.step_m
    assert at.sum() >= int(spare)
