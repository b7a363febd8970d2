"""The fleet in ROS (issue 18 item 5): the planner's per-vehicle plans and the monitor's fleet
secrecy, against an independent sum of every vehicle's jamming written from MODEL.md
section 8 (no library rate or jamming code), without ROS and as real nodes over DDS."""
from __future__ import annotations

import math

import numpy as np
import pytest

from uavjam_ros.flown import FlightPlan, StateSample
from uavjam_ros.metrics import SecrecyEvaluator
from uavjam_ros.nodes.monitor_core import FleetMonitorCore, fleet_scenario
from uavjam_ros.nodes.planner_core import PlannerCore
from uavjam_ros.planfile import check_plan
from uavjam_ros.resources import default_file
from uavjam_ros.scenario import load_scenario
from uavjam_ros import baselines

FLEET = default_file("scenarios", "fleet_short.yaml")


def brute_secrecy(sc, xyz_m, p_a_w, p_u_w, pts_xy_m):
    """S(w) of one fleet state, by hand: J_X = sum_k P_u,k gamma0 / D_k,X (MODEL.md 8)."""
    g0 = 10 ** (sc.beta0_db / 10)
    bob, alice = np.array(sc.bob_m[:2]), np.array(sc.alice_m[:2])

    def jam(x, y):
        return sum(p * g0 / ((q[0] - x) ** 2 + (q[1] - y) ** 2 + q[2] ** 2)
                   for q, p in zip(xyz_m, p_u_w))
    d_ab = math.dist(alice, bob)
    snr_b = math.exp(-0.5772156649015329) * p_a_w * g0 * d_ab ** -sc.path_loss_exponent
    rb = math.log2(1 + snr_b / (jam(*bob) + 1))
    out = []
    for x, y in pts_xy_m:
        c = g0 * math.dist(alice, (x, y)) ** -sc.path_loss_exponent
        out.append(max(0.0, rb - math.log2(1 + p_a_w * c / (jam(x, y) + 1))))
    return np.array(out)


def test_vehicle_plans_fly_alone_and_the_fleet_monitor_sums_their_jamming():
    sc = load_scenario(FLEET)
    plan = baselines.straight(sc)
    plan.extra["plan_id"] = "fleetp"
    vps = PlannerCore.vehicle_plans(plan)
    assert [v for v, _ in vps] == ["uav0", "uav1"]
    mon = FleetMonitorCore(["uav0", "uav1"])
    for k, (vid, vp) in enumerate(vps):
        assert vp.k == 1 and check_plan(vp).ok and vp.extra["plan_id"] == f"fleetp.{vid}"
        np.testing.assert_array_equal(vp.q_xy_m, plan.fleet_q_xy_m[k])
        mon.on_plan(vid, FlightPlan.of(vp))
    assert fleet_scenario([(v, p.scenario) for v, p in vps]).vehicle_ids == ("uav0", "uav1")
    pts = mon.evaluator.points_xy_m
    rng = np.random.default_rng(3)
    recs, per_point = [], []
    for n in (0, 7, 30):
        xyz = [np.r_[rng.uniform(0, 300, 2), u.altitude_m] for u in sc.fleet]
        pu = rng.uniform(0.0, 0.04, 2)
        pa = float(plan.source_power_w[n])
        for vid, q, p in zip(("uav0", "uav1"), xyz, pu):
            out = mon.on_state(vid, StateSample(n, (n + 1) * sc.slot_s, q, pa, p, f"fleetp.{vid}"))
        (rec,) = out
        recs.append(rec)
        idx = rng.choice(len(pts), 40, replace=False)
        s = brute_secrecy(sc, xyz, pa, pu, pts[idx])
        fig_s = mon.evaluator.slot(np.array(xyz)[:, :2], pa, pu)[1]
        np.testing.assert_allclose(fig_s[idx], s, rtol=1e-9, atol=1e-12)
        per_point.append(brute_secrecy(sc, xyz, pa, pu, pts))
        assert rec.jam_power_w == pytest.approx(pu.sum())
    w = mon.evaluator.weights
    assert recs[-1].avg.secrecy_mean_bps_hz == pytest.approx(w @ np.mean(per_point, 0), rel=1e-9)
    assert recs[-1].slots_averaged == 3
    # the second vehicle silent: the one-UAV evaluator of the first vehicle's own plan
    one = SecrecyEvaluator(vps[0][1].scenario).slot(xyz[0][:2], pa, pu[0])[1]
    two = mon.evaluator.slot(np.array(xyz)[:, :2], pa, np.array([pu[0], 0.0]))[1]
    np.testing.assert_allclose(two, one, rtol=1e-12, atol=1e-15)
