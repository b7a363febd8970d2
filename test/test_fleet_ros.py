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

import test_nodes_graph

graph = test_nodes_graph.graph  # the fixture: real node processes and a probe

FLEET = default_file("scenarios", "fleet_short.yaml")


def brute_secrecy(sc, xyz_m, p_a_w, p_u_w, pts_xy_m):
    """S(w) of one fleet state, by hand: J_X = sum_k P_u,k gamma0 / D_k,X (MODEL.md 8)."""
    g0 = 10 ** (sc.beta0_db / 10)
    bob, alice = np.array(sc.bob_m[:2]), np.array(sc.alice_m[:2])
    pts = np.asarray(pts_xy_m, float).reshape(-1, 2)

    def jam(xy):
        return sum(p * g0 / (((xy - np.array(q[:2])) ** 2).sum(-1) + q[2] ** 2)
                   for q, p in zip(xyz_m, p_u_w))
    d_ab = math.dist(alice, bob)
    snr_b = math.exp(-0.5772156649015329) * p_a_w * g0 * d_ab ** -sc.path_loss_exponent
    rb = math.log2(1 + snr_b / (jam(bob) + 1))
    c = g0 * np.hypot(*(pts - alice).T) ** -sc.path_loss_exponent
    return np.maximum(0.0, rb - np.log2(1 + p_a_w * c / (jam(pts) + 1)))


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


@pytest.mark.ros
@pytest.mark.slow
def test_fleet_stack_flies_each_vehicle_and_the_monitor_sums_their_states(graph):
    """fleet_nodes (what launch/fleet.launch.py starts) as processes: the planner's fleet plan
    goes to /uav0 and /uav1, each sim_uav flies its own, and each /uavjam/secrecy slot has
    the secrecy at Eve's candidates of both vehicles' published states, summed by hand."""
    from uavjam_ros.nodes import convert
    from uavjam_ros.nodes.fleet_stack import fleet_nodes

    sc = load_scenario(FLEET)
    p = graph.probe
    p.listen_defaults()
    for vid in sc.vehicle_ids:
        p.listen_defaults(vid)
    extra = {"planner": {"scenario_file": str(FLEET), "objective": "expected",
                         "max_iterations": 3, "plan_store_path": str(graph.dir / "plan.json")},
             "sim_uav": {"time_scale": 40.0}}
    for exe, ns, params in fleet_nodes(sc):
        graph.start(exe, params_file=test_nodes_graph.NODES_YAML, namespace=ns or None,
                    **params, **extra.get(exe, {}))
    n = sc.n_slots
    try:
        p.wait_for(lambda: any(s.slot == n - 1 for s in p.got(convert.SECRECY_TOPIC)),
                   test_nodes_graph.WAIT, "the fleet monitor's last slot")
    except TimeoutError:
        pytest.fail(graph.logs())
    assert p.got(convert.PLAN_TOPIC) == []  # Plan.msg carries one trajectory: per vehicle only
    topic = {v: {t: convert.topic_in(v, t) for t in (convert.PLAN_TOPIC, convert.STATE_TOPIC,
                                                    convert.MARKERS_TOPIC)}
             for v in sc.vehicle_ids}
    plans = {v: p.got(topic[v][convert.PLAN_TOPIC])[-1] for v in sc.vehicle_ids}
    fleet_id = plans["uav0"].plan_id.rsplit(".", 1)[0]
    assert {v: m.plan_id for v, m in plans.items()} == {v: f"{fleet_id}.{v}" for v in plans}
    assert [m.start.y for m in plans.values()] == [u.uav_start_m[1] for u in sc.fleet]
    states = {v: {s.slot: s for s in p.got(topic[v][convert.STATE_TOPIC]) if not s.holding}
              for v in sc.vehicle_ids}
    for v in sc.vehicle_ids:  # each vehicle flew its own plan's waypoints
        assert sorted(states[v]) == list(range(n))
        assert states[v][n - 1].position.y == pytest.approx(plans[v].waypoints[-1].y)
        assert p.got(topic[v][convert.MARKERS_TOPIC]), f"no markers for {v}"
    cand = np.array([c[:2] for c in sc.eve_candidates_m], float)
    grid = SecrecyEvaluator(sc.vehicle(0)).points_xy_m  # uniform prior: the plain mean
    by_slot = {m.slot: m for m in p.got(convert.SECRECY_TOPIC)}
    assert sorted(by_slot) == list(range(n)) and {m.plan_id for m in by_slot.values()} == {
        fleet_id}
    per_slot = []
    for k in range(n):
        st = [states[v][k] for v in sc.vehicle_ids]
        xyz = [(s.position.x, s.position.y, s.position.z) for s in st]
        pu = [s.jam_power_w for s in st]
        s_c = brute_secrecy(sc, xyz, st[0].source_power_w, pu, cand)
        np.testing.assert_allclose(by_slot[k].secrecy_at_candidates_bps_hz, s_c, rtol=1e-9,
                                   atol=1e-12)
        assert by_slot[k].jam_power_w == pytest.approx(sum(pu))
        per_slot.append(brute_secrecy(sc, xyz, st[0].source_power_w, pu, grid))
        assert by_slot[k].secrecy_mean_bps_hz == pytest.approx(per_slot[-1].mean(), rel=1e-9)
    avg = np.mean(per_slot, axis=0)
    assert by_slot[n - 1].avg_secrecy_mean_bps_hz == pytest.approx(avg.mean(), rel=1e-9)
    assert avg.mean() > 1e-3  # the check saw secrecy, not zeros only
