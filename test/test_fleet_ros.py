"""The fleet in ROS (issue 18 item 5): the planner's per-vehicle plans and the monitor's fleet
secrecy, against an independent sum of every vehicle's jamming written from MODEL.md
section 8 (no library rate or jamming code), without ROS and as real nodes over DDS."""
from __future__ import annotations

import math
from pathlib import Path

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
    # hover: both vehicles jam in every slot (the expected plan of this geometry jams little)
    extra = {"planner": {"scenario_file": str(FLEET), "objective": "hover",
                         "plan_store_path": str(graph.dir / "plan.json")},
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
    # latched (plans, markers) or transient local (states): each vehicle's reach the probe
    # once discovery matches its publishers, which can be after the monitor had them all
    # (the planner makes the per-vehicle publishers only when the fleet plan is ready)
    def flown_slots(v: str) -> set[int]:
        return {s.slot for s in p.got(topic[v][convert.STATE_TOPIC]) if not s.holding}

    p.wait_for(lambda: all(p.got(topic[v][t]) for v in sc.vehicle_ids
                           for t in (convert.PLAN_TOPIC, convert.MARKERS_TOPIC))
               and all(len(flown_slots(v)) == n for v in sc.vehicle_ids),
               test_nodes_graph.WAIT, "each vehicle's plan, markers and flown states")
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
    assert avg.mean() > 1e-4  # the check saw secrecy, not zeros only
    assert min(s.jam_power_w for v in states for s in states[v].values()) > 0  # both jam


def _fake_launch(monkeypatch):
    """launch, launch_ros and ament_index are not installed here: stand-ins that record."""
    import sys
    import types

    class Rec:
        def __init__(self, *args, **kw):
            self.args, self.kw = args, kw

    class Config:
        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return context[self.name]
    mods = {"launch": {"LaunchDescription": lambda items: items},
            "launch.actions": {"DeclareLaunchArgument": Rec, "OpaqueFunction": Rec},
            "launch.substitutions": {"LaunchConfiguration": Config},
            "launch_ros": {}, "launch_ros.actions": {"Node": Rec},
            "ament_index_python": {},
            "ament_index_python.packages": {"get_package_share_directory": lambda p: str(REPO)}}
    for name, attrs in mods.items():
        monkeypatch.setitem(sys.modules, name, types.SimpleNamespace(**attrs))


REPO = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("autopilot", ["sim", "sitl"])
def test_fleet_launch_file_starts_one_stack_per_vehicle(monkeypatch, autopilot):
    import runpy

    from uavjam_ros.nodes.bridge_core import bridge_specs
    from uavjam_ros.nodes.monitor_node import monitor_specs
    from uavjam_ros.nodes.params import check_value
    from uavjam_ros.nodes.planner_node import planner_specs
    from uavjam_ros.nodes.sim_uav_node import sim_specs

    _fake_launch(monkeypatch)
    mod = runpy.run_path(str(REPO / "launch" / "fleet.launch.py"))
    items = mod["generate_launch_description"]()
    context = {a.args[0]: a.kw["default_value"] for a in items[:-1]}
    context["autopilot"] = autopilot
    nodes = items[-1].kw["function"](context)
    specs = {"planner": planner_specs(), "sim_uav": sim_specs(), "monitor": monitor_specs(),
             "mavlink_bridge": bridge_specs()}
    uav = "sim_uav" if autopilot == "sim" else "mavlink_bridge"
    assert sorted((n.kw["executable"], n.kw["namespace"]) for n in nodes) == sorted(
        [("planner", ""), ("monitor", ""), (uav, "uav0"), (uav, "uav1")])
    for n in nodes:
        by = {s.name: s for s in specs[n.kw["executable"]]}
        for key, value in n.kw["parameters"][1].items():
            assert key in by and check_value(by[key], value) is None, (n.kw["executable"], key)
    if autopilot == "sitl":  # each bridge its own SITL instance, and the fleet's one clock
        assert len({n.kw["parameters"][1]["url"] for n in nodes if n.kw["namespace"]}) == 2
        for n in nodes:
            if n.kw["namespace"]:
                p = n.kw["parameters"][1]
                assert (p["vehicle_id"], p["fleet_vehicles"]) == (n.kw["namespace"], "uav0,uav1")
    context["uavs"] = "3"
    with pytest.raises(RuntimeError, match="uavs:=3"):
        items[-1].kw["function"](context)


def test_demo_uavs_must_be_the_scenarios_and_simulated(tmp_path):
    import subprocess
    import sys

    for args, what in ((["--uavs", "3"], "--uavs"), (["--uavs", "2", "--bag", "b"], "--bag"),
                       (["--uavs", "2", "--autopilot", "tcp:127.0.0.1:5760"], "sitl only"),
                       (["--uavs", "2", "--autopilot", "sitl", "--sitl-instance", "99"],
                        "--sitl-instance"),
                       (["--uavs", "2", "--scenario",
                         str(default_file("scenarios", "sitl_short.yaml"))], "--uavs")):
        r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "demo", *args, "--out",
                            str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and what in r.stderr, (
            args, r.stderr)


@pytest.mark.ros
@pytest.mark.slow
def test_demo_uavs_2_ends_with_a_summary_matching_the_fleet_plan(ros_env, tmp_path):
    """`uavjam demo --uavs 2`: the monitor's flight averages equal `uavjam evaluate` of the
    fleet plan file the demo wrote (the library's fleet metrics, a second formulation)."""
    import json
    import subprocess
    import sys

    from uavjam_ros.planfile import read_plan

    out = tmp_path / "demo"
    r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "demo", "--uavs", "2",
                        "--objective", "hover", "--time-scale", "100", "--out", str(out),
                        "--no-export"], env=ros_env, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "planning a fleet of 2 (uav0, uav1)" in r.stdout and "(match)" in r.stdout
    plan = read_plan(out / "plan.json")
    assert plan.k == 2
    ev = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "evaluate",
                         str(out / "plan.json"), "--json", "--no-exact"], env=ros_env,
                        capture_output=True, text=True, timeout=300)
    assert ev.returncode == 0, ev.stderr
    ref = json.loads(ev.stdout)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["slots_flown"] == plan.n_slots
    for k in ("expected", "worst", "cvar"):
        assert summary[f"monitor_{k}_bps_hz"] == pytest.approx(ref[f"{k}_bps_hz"], abs=1e-6)
    assert ref["expected_bps_hz"] > 1e-4
    for log in ("planner", "monitor", "uav0.sim_uav", "uav1.sim_uav"):
        assert (out / "logs" / f"{log}.log").stat().st_size > 0
