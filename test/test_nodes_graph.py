"""The nodes as real processes over real DDS (loopback only, a domain per test).

Each test starts the node processes it needs (uavjam_ros.nodes.procs) and watches them with
a Probe node in this process. Waits have generous timeouts; nothing is timed.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from uavjam_ros.nodes.convert import Diag, diagnostic_name
from uavjam_ros.planfile import check_constraints, read_plan, require_feasible

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REPO = Path(__file__).resolve().parent.parent
NODES_YAML = REPO / "config" / "nodes.yaml"
#: A short mission (300 m in 120 one-second slots) so the suite stays fast.
SHORT = {"uav_start_m": [0.0, 100.0], "uav_end_m": [300.0, 100.0], "slot_s": 1.0,
         "flight_time_s": 120.0}
WAIT = 90.0
PLANNER_DIAG = diagnostic_name("planner", Diag.PLANNER_TASK)
MONITOR_DIAG = diagnostic_name("monitor", Diag.MONITOR_TASK)


@pytest.fixture
def graph(ros_env, ros_domain_id, tmp_path):
    """Start nodes with graph.start(kind, **params); a Probe on the same domain."""
    from uavjam_ros.nodes import procs
    from uavjam_ros.nodes.probe import Probe

    started: list = []

    class Graph:
        env = ros_env
        domain = ros_domain_id
        dir = tmp_path
        probe = Probe(ros_domain_id, "test_probe")

        def start(self, kind, params_file=None, namespace=None, **params):
            p = procs.start_node(kind, ros_env, params=params, params_file=params_file,
                                 namespace=namespace,
                                 log_path=tmp_path / f"{kind}.{len(started)}.log")
            started.append(p)
            return p

        def logs(self):
            return "\n".join(f"---- {p.name} ({p.log_path.name}) ----\n{p.log_text()[-3000:]}"
                             for p in started)

    g = Graph()
    try:
        yield g
    finally:
        g.probe.close()
        procs.stop_all(started)
        for p in started:
            assert not p.alive()


def planner_params(tmp_path, **kw):
    return {"objective": "straight", "plan_store_path": str(tmp_path / "store" / "plan.json"),
            **SHORT, **kw}


def wait_log(proc, text, timeout_s=WAIT):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if text in proc.log_text():
            return
        assert proc.alive(), f"{proc.name} died:\n{proc.log_text()[-3000:]}"
        time.sleep(0.1)
    raise TimeoutError(f"{proc.name} never logged {text!r}:\n{proc.log_text()[-3000:]}")


def diag_of(probe, name):
    out = []
    for arr in probe.got("/diagnostics"):
        for st in arr.status:
            if st.name == name:
                out.append((st.level[0] if isinstance(st.level, bytes) else st.level, st.message,
                            {kv.key: kv.value for kv in st.values}))
    return out


def evaluate_cli(plan_path: Path, env) -> dict:
    """`uavjam evaluate` of a plan file, as the user would run it (JSON on stdout)."""
    r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "evaluate", str(plan_path),
                        "--json", "--no-exact"], env=env, capture_output=True, text=True,
                        timeout=300)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


# ---- tests -----------------------------------------------------------------------------------
def test_late_subscriber_gets_the_plan_and_path(graph):
    from nav_msgs.msg import Path as PathMsg
    from uavjam_msgs.msg import Plan

    from uavjam_ros.nodes import convert

    planner = graph.start("planner", **planner_params(graph.dir))
    wait_log(planner, "accepted plan")
    time.sleep(1.0)  # well after the publication
    graph.probe.listen(convert.PLAN_TOPIC, Plan, convert.latched_qos())
    graph.probe.listen(convert.PATH_TOPIC, PathMsg, convert.latched_qos())
    msgs = graph.probe.wait_for(lambda: graph.probe.got(convert.PLAN_TOPIC), WAIT, "the plan")
    paths = graph.probe.wait_for(lambda: graph.probe.got(convert.PATH_TOPIC), WAIT, "the path")
    stored = read_plan(graph.dir / "store" / "plan.json")
    msg = msgs[-1]
    assert msg.plan_id == stored.extra["plan_id"]
    plan = convert.plan_from_msg(msg)
    require_feasible(plan)
    assert np.array_equal(plan.q_xy_m, stored.q_xy_m)
    pts = np.array([[p.pose.position.x, p.pose.position.y] for p in paths[-1].poses])
    assert np.allclose(pts[0], SHORT["uav_start_m"]) and np.allclose(pts[1:], stored.q_xy_m)
    assert paths[-1].header.frame_id == "map"


def test_flight_follows_plan_and_monitor_matches_evaluate(graph):
    from uavjam_ros.nodes import convert

    graph.probe.listen_defaults()
    graph.start("planner", params_file=NODES_YAML, **planner_params(
        graph.dir, objective="hover", eve_x_m=150.0, eve_y_m=160.0, alpha=0.7, s_min=0.001,
        prior="gaussian(x=150.0, y=160.0, sigma=150.0)"))
    graph.start("monitor", params_file=NODES_YAML)
    graph.start("sim_uav", params_file=NODES_YAML, time_scale=15.0,
                initial_xy_m=SHORT["uav_start_m"])
    p = graph.probe
    plan_msg = p.wait_for(lambda: p.got(convert.PLAN_TOPIC), WAIT, "the plan")[-1]
    n = len(plan_msg.waypoints)
    try:
        p.wait_for(lambda: any(s.slot == n - 1 for s in p.got(convert.SECRECY_TOPIC)), WAIT,
                   "the monitor's last slot")
    except TimeoutError:
        pytest.fail(graph.logs())
    plan = read_plan(graph.dir / "store" / "plan.json")
    assert plan.extra["plan_id"] == plan_msg.plan_id

    # the UAV's slot ends are the plan's waypoints, in order
    states = [s for s in p.got(convert.STATE_TOPIC) if not s.holding]
    assert [s.slot for s in states] == list(range(n))
    xy = np.array([[s.position.x, s.position.y] for s in states])
    assert np.allclose(xy, plan.q_xy_m, atol=1e-9)
    assert np.allclose([s.jam_power_w for s in states], plan.jam_power_w)
    assert states[-1].finished and states[-1].t_s == pytest.approx(SHORT["flight_time_s"])
    # ... and its poses never go faster than V (from consecutive poses and their stamps);
    # the pose topic is separate from the monitor's, so wait for the pose at the end too
    def at_end() -> list:
        got = p.got(convert.POSE_TOPIC)
        ok = got and np.allclose([got[-1].pose.position.x, got[-1].pose.position.y],
                                 plan.scenario.qf_m)
        return got if ok else []

    poses = p.wait_for(at_end, WAIT, "a pose at qf")
    # Stamp differences in integer nanoseconds: epoch seconds (~1.8e9) as float64 are only
    # good to 2.4e-7 s, which at 15 x V is 1.1e-5 m, more than the tolerance below.
    t_ns = np.array([m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in poses],
                    dtype=np.int64)
    q = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for m in poses])
    assert len(t_ns) > n
    assert np.all(np.diff(t_ns) >= 0)
    dist = np.linalg.norm(np.diff(q, axis=0), axis=1)
    flight_dt = np.diff(t_ns) * 1e-9 * 15.0
    assert np.all(dist <= plan.scenario.max_speed_mps * flight_dt + 1e-5)
    assert np.allclose(q[-1, :2], plan.scenario.qf_m)

    # the monitor's final flight averages are `uavjam evaluate` of the same plan
    last = [s for s in p.got(convert.SECRECY_TOPIC) if s.slot == n - 1][-1]
    ref = evaluate_cli(graph.dir / "store" / "plan.json", graph.env)
    m = ref.get("metrics", ref)
    assert last.avg_secrecy_mean_bps_hz == pytest.approx(m["expected_bps_hz"], abs=1e-6)
    assert last.avg_secrecy_worst_bps_hz == pytest.approx(m["worst_bps_hz"], abs=1e-6)
    assert np.allclose(last.avg_secrecy_at_candidates_bps_hz,
                       [c["secrecy_bps_hz"] for c in m["at_candidates"]], atol=1e-6)
    assert [s.slot for s in p.got(convert.SECRECY_TOPIC)] == list(range(n))
    # ... at the planner's alpha, s_min and prior, which the plan and every status name
    prior = "gaussian(x=150, y=160, sigma=150)"
    assert (plan_msg.alpha, plan_msg.s_min, plan_msg.prior) == (0.7, 0.001, prior)
    assert (last.alpha, last.s_min, last.prior) == (0.7, 0.001, prior)
    assert m["evaluation_set"]["prior"].startswith("gaussian at (150, 160) m sigma 150 m")
    assert last.avg_cvar_bps_hz == pytest.approx(m["cvar_bps_hz"], abs=1e-6)
    assert last.avg_coverage == pytest.approx(m["coverage"], abs=1e-3) and 0 < m["coverage"] < 1
    assert 0 < m["cvar_bps_hz"] < m["expected_bps_hz"]
    assert all(0 <= s.coverage <= 1 and s.cvar_bps_hz <= s.secrecy_mean_bps_hz + 1e-12
               for s in p.got(convert.SECRECY_TOPIC))

    # RViz topics
    marr = p.wait_for(lambda: p.got(convert.MARKERS_TOPIC), WAIT, "markers")[-1]
    assert {"ellipse", "guard_discs", "alice", "bob", "eve_candidates", "path", "uav", "prior",
            "prior_centres"} <= {mk.ns for mk in marr.markers}
    grid = p.wait_for(lambda: p.got(convert.HEATMAP_TOPIC), WAIT, "heat map")[-1]
    assert grid.info.width * grid.info.height == len(grid.data) and grid.header.frame_id == "map"
    vals = np.array(grid.data)
    assert vals.min() == -1 and 0 <= vals.max() <= 100
    assert diag_of(p, PLANNER_DIAG) and diag_of(p, MONITOR_DIAG)


def test_invalid_parameters_rejected_and_failed_solve_keeps_plan(graph):
    from uavjam_ros.nodes import convert

    p = graph.probe
    p.listen_defaults()
    planner = graph.start("planner", **planner_params(graph.dir))
    sim = graph.start("sim_uav")
    first = p.wait_for(lambda: p.got(convert.PLAN_TOPIC), WAIT, "the plan")[-1]

    # a cross-field rule (300 m cannot be flown at 3 m/s in 50 s), a range and a choice
    res = p.set_parameters("planner", {"flight_time_s": 50.0})
    assert not res[0].successful and res[0].reason.startswith("flight_time_s: too short")
    res = p.set_parameters("planner", {"max_speed_mps": -1.0})
    assert not res[0].successful and res[0].reason
    res = p.set_parameters("planner", {"objective": "fastest"})
    assert not res[0].successful and "must be one of" in res[0].reason
    res = p.set_parameters("sim_uav", {"time_scale": 0.0})
    assert not res[0].successful and res[0].reason
    assert p.get_parameters("planner", ["flight_time_s"]) == {"flight_time_s": 120.0}
    # the risk levels and the prior: a range, a cross-field rule, a form
    for name, value, why in (("alpha", 0.0, "alpha: must be in (0, 1]"),
                             ("prior", "gaussian(x=0.0, y=0.0, sigma=30.0)",
                              "prior: eve_prior_centres_m[0]: (0, 0) lies outside"),
                             ("prior", "pareto", "prior: 'pareto' is not a prior")):
        res = p.set_parameters("planner", {name: value})
        assert not res[0].successful and res[0].reason.startswith(why), res[0].reason
    assert p.get_parameters("planner", ["alpha", "prior"]) == {"alpha": 0.5, "prior": "uniform"}

    # ... and the node keeps serving
    r = p.replan()
    assert r.success, r.message
    assert r.message.startswith(f"plan {r.plan_id}: straight")
    second = p.wait_for(lambda: [m for m in p.got(convert.PLAN_TOPIC)
                                 if m.plan_id != first.plan_id],
                        WAIT, "a new plan")[-1]

    # a solve that gives an infeasible plan (hover far outside the ellipse): not published,
    # the last good plan stays, diagnostics report the failure
    res = p.set_parameters_atomically("planner", {"objective": "hover", "eve_x_m": 150.0,
                                                  "eve_y_m": 1500.0, "flight_time_s": 1000.0,
                                                  "replan_on_change": False})
    assert res.successful, res.reason
    r = p.replan()
    assert not r.success and "violates constraints" in r.message
    p.wait_for(lambda: any(lvl == 1 and "last solve failed" in msg
                           for lvl, msg, _ in diag_of(p, PLANNER_DIAG)), WAIT,
               "the failure in diagnostics")
    assert all(m.plan_id in (first.plan_id, second.plan_id) for m in p.got(convert.PLAN_TOPIC))
    assert read_plan(graph.dir / "store" / "plan.json").extra["plan_id"] == second.plan_id
    assert planner.alive() and sim.alive()
    r = p.replan(from_current=True)  # the UAV finished or is not flying this plan
    assert isinstance(r.success, bool) and r.message and bool(r.plan_id) == r.success


def test_killed_planner_republishes_the_persisted_plan(graph):
    from uavjam_msgs.msg import Plan

    from uavjam_ros.nodes import convert

    params = planner_params(graph.dir)
    planner = graph.start("planner", **params)
    wait_log(planner, "accepted plan")
    stored = read_plan(graph.dir / "store" / "plan.json")
    os.killpg(planner.pid, signal.SIGKILL)  # a crash: no clean shutdown
    planner.popen.wait(30)
    again = graph.start("planner", **params)
    wait_log(again, "restored plan")
    graph.probe.listen(convert.PLAN_TOPIC, Plan, convert.latched_qos())
    msg = graph.probe.wait_for(lambda: graph.probe.got(convert.PLAN_TOPIC), WAIT, "the plan")[-1]
    assert msg.plan_id == stored.extra["plan_id"]
    assert np.array_equal(convert.plan_from_msg(msg).q_xy_m, stored.q_xy_m)
    assert "solving" not in again.log_text()


def test_replan_from_current_mid_flight_is_flown(graph):
    from uavjam_ros.nodes import convert

    p = graph.probe
    p.listen_defaults()
    graph.start("planner", **planner_params(graph.dir, replan_on_change=False))
    graph.start("sim_uav", time_scale=8.0)
    graph.start("monitor")
    first = p.wait_for(lambda: p.got(convert.PLAN_TOPIC), WAIT, "the plan")[-1]
    n = len(first.waypoints)
    p.wait_for(lambda: any(s.slot >= 15 and not s.holding for s in p.got(convert.STATE_TOPIC)),
               WAIT, "the UAV in flight")
    res = p.set_parameters_atomically("planner", {"objective": "hover", "eve_x_m": 200.0,
                                                  "eve_y_m": 140.0})
    assert res.successful, res.reason
    r = p.replan(from_current=True)
    assert r.success, r.message + graph.logs()
    new = [m for m in p.got(convert.PLAN_TOPIC) if m.plan_id != first.plan_id][-1]
    assert new.parent_plan_id == first.plan_id and new.objective == "hover"
    k_switch = int(round(new.flight_offset_s / new.slot_s))  # first flight slot of the new plan
    assert 15 < k_switch < n
    try:
        p.wait_for(lambda: any(s.finished and not s.holding for s in p.got(convert.STATE_TOPIC)),
                   WAIT, "the end of the flight")
    except TimeoutError:
        pytest.fail(graph.logs())
    states = [s for s in p.got(convert.STATE_TOPIC) if not s.holding]
    assert [s.slot for s in states] == list(range(n))
    xy = np.array([[s.position.x, s.position.y] for s in states])
    # it starts at the UAV's position (the end of the slot before the switch) ...
    assert np.allclose([new.start.x, new.start.y], xy[k_switch - 1], atol=1e-9)
    # ... is flown from there ...
    wp = np.array([[w.x, w.y] for w in new.waypoints])
    assert np.allclose(xy[k_switch:], wp, atol=1e-9)
    assert {s.plan_id for s in states[k_switch:]} == {new.plan_id}
    assert {s.plan_id for s in states[:k_switch]} == {first.plan_id}
    # ... and ends at qf on time, within the speed limit all along
    assert np.allclose(xy[-1], SHORT["uav_end_m"]) and states[-1].t_s == pytest.approx(120.0)
    steps = np.linalg.norm(np.diff(np.vstack([SHORT["uav_start_m"], xy]), axis=0), axis=1)
    assert steps.max() <= 3.0 * 1.0 + 1e-6
    sc = convert.plan_from_msg(new).scenario
    rep = check_constraints(sc, wp, new.source_power_w, new.jam_power_w)
    assert rep.ok and sc.flight_time_s == pytest.approx(120.0 - k_switch)
    # the hover plan visibly differs from the straight line it replaced
    assert np.abs(xy[k_switch:, 1] - 100.0).max() > 5.0
    # the monitor averaged the whole flight, both plans
    p.wait_for(lambda: any(s.slot == n - 1 for s in p.got(convert.SECRECY_TOPIC)), WAIT, "monitor")
    assert [s.slot for s in p.got(convert.SECRECY_TOPIC)] == list(range(n))


def test_planner_stays_responsive_and_reports_progress_while_solving(graph):
    """The real solver (Table I, objective `expected`, tens of seconds) on the worker thread."""
    p = graph.probe
    p.listen_defaults()
    # Table I's own solve takes under a second now (issue 17): a 2,000-point sample and a
    # stopping rule that never fires make it ~130 iterations, ~20 s of CPU
    planner = graph.start("planner", objective="expected", max_iterations=200, rel_tol=1e-12,
                          opt_sample_points=2000,
                          plan_store_path=str(graph.dir / "store" / "plan.json"))
    wait_log(planner, "solving expected")
    # services and parameters answer while the solve runs ...
    got = p.get_parameters("planner", ["objective", "flight_time_s"])
    res = p.set_parameters("planner", {"slot_s": -1.0})
    assert "accepted plan" not in planner.log_text(), "the solve ended too soon to tell"
    assert got == {"objective": "expected", "flight_time_s": 300.0}
    assert not res[0].successful
    # ... diagnostics say it is solving, with the solver's progress
    p.wait_for(lambda: any("progress_iteration" in kv and kv["solving"].startswith("solving")
                           for _, _, kv in diag_of(p, PLANNER_DIAG)), WAIT, "progress")
    wait_log(planner, "accepted plan", timeout_s=600)
    assert "iteration" in planner.log_text()
    from uavjam_ros.nodes import convert

    msg = p.wait_for(lambda: p.got(convert.PLAN_TOPIC), WAIT, "the plan")[-1]
    plan = convert.plan_from_msg(msg)
    require_feasible(plan)
    assert msg.objective == "expected" and msg.iterations > 0
    # the optimized plan beats the straight baseline on the objective it maximized
    from uavjam_ros import baselines, metrics

    base = metrics.evaluate_plan(baselines.straight(plan.scenario), exact=False)
    assert msg.expected_bps_hz > base.expected_bps_hz


def test_replan_action_feedback_and_cancel_keeps_the_plan(graph):
    """~/replan with the real solver: feedback per iteration; a cancel ends the solve at its
    next iteration, and the plan published before stays the current one."""
    from uavjam_ros.nodes import convert

    p = graph.probe
    p.listen_defaults()
    planner = graph.start("planner", **planner_params(graph.dir, replan_on_change=False))
    first = p.wait_for(lambda: p.got(convert.PLAN_TOPIC), WAIT, "the plan")[-1]
    res = p.set_parameters_atomically("planner", {"objective": "known", "max_iterations": 3})
    assert res.successful, res.reason
    fb: list = []
    r = p.replan(feedback=fb.append, timeout_s=600)
    assert r.success and r.plan_id and r.plan_id != first.plan_id, r.message
    its = [f.iteration for f in fb]
    assert its and min(its) >= 1 and all(np.isfinite(f.objective_bps_hz) for f in fb), its
    assert p.wait_for(lambda: p.got(convert.PLAN_TOPIC)[-1].plan_id == r.plan_id, WAIT, "plan")
    # a long solve, cancelled at its first feedback
    res = p.set_parameters_atomically("planner", {"objective": "expected",
                                                  "max_iterations": 10000, "rel_tol": 1e-12})
    assert res.successful, res.reason
    from uavjam_msgs.action import Replan

    handles: list = []
    cancelled: list = []

    def on_feedback(f):
        if handles:  # asked again at every feedback until it ends: a cancel is idempotent
            cancelled.append(f.iteration)
            handles[0].cancel_goal_async()
    r2 = p.send_goal(Replan, "/planner/replan", Replan.Goal(), 240, on_feedback,
                     handles.append)
    assert cancelled and not r2.success and "cancelled" in r2.message, r2.message
    assert r2.plan_id == ""
    assert p.got(convert.PLAN_TOPIC)[-1].plan_id == r.plan_id
    assert read_plan(graph.dir / "store" / "plan.json").extra["plan_id"] == r.plan_id
    assert planner.alive()


def test_a_second_planner_of_the_same_name_is_refused(graph, ros_env, tmp_path):
    """Two planners named /planner in one domain: the newcomer names the other and exits 2;
    in another namespace it starts."""
    first = graph.start("planner", **planner_params(graph.dir))
    wait_log(first, "accepted plan")
    # The check listens UAVJAM_NAME_CHECK_S (2 s) for discovery; on a loaded 2-core machine
    # Jazzy's discovery once took longer, so the newcomer here listens 10 s.
    r = subprocess.run([sys.executable, "-m", "uavjam_ros.nodes.planner_node", "--ros-args",
                        "-p", f"plan_store_path:={tmp_path / 'other.json'}"],
                       env={**ros_env, "UAVJAM_NAME_CHECK_S": "10"}, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2, r.stdout + r.stderr
    assert r.stderr.strip().startswith("planner: a node named /planner is already running")
    assert len(r.stderr.strip().splitlines()) == 1 and "solving" not in r.stdout + r.stderr
    assert not (tmp_path / "other.json").exists()
    other = graph.start("planner", namespace="other", **planner_params(tmp_path / "ns"))
    wait_log(other, "accepted plan")
    assert first.alive()


def test_replan_from_current_with_the_solver(graph):
    """~/replan_from_current solving `known` (seconds) while the UAV flies at time scale 4."""
    from uavjam_ros.nodes import convert

    p = graph.probe
    p.listen_defaults()
    # max_iterations keeps the solve to seconds; the lead is chosen by the planner
    graph.start("planner", **planner_params(graph.dir, replan_on_change=False, max_iterations=30))
    graph.start("sim_uav", time_scale=4.0, initial_xy_m=SHORT["uav_start_m"])
    first = p.wait_for(lambda: p.got(convert.PLAN_TOPIC), WAIT, "the plan")[-1]
    n = len(first.waypoints)
    p.wait_for(lambda: any(s.slot >= 5 and not s.holding for s in p.got(convert.STATE_TOPIC)),
               WAIT, "the UAV in flight")
    res = p.set_parameters_atomically("planner", {"objective": "known", "eve_x_m": 300.0,
                                                  "eve_y_m": 70.0})
    assert res.successful
    r = p.replan(from_current=True, timeout_s=600)
    assert r.success, r.message + graph.logs()
    new = [m for m in p.got(convert.PLAN_TOPIC) if m.plan_id != first.plan_id][-1]
    k_switch = int(round(new.flight_offset_s / new.slot_s))
    p.wait_for(lambda: any(s.finished and not s.holding for s in p.got(convert.STATE_TOPIC)),
               300, "the end of the flight")
    states = [s for s in p.got(convert.STATE_TOPIC) if not s.holding]
    assert [s.slot for s in states] == list(range(n))
    xy = np.array([[s.position.x, s.position.y] for s in states])
    assert np.allclose([new.start.x, new.start.y], xy[k_switch - 1], atol=1e-9)
    assert np.allclose(xy[k_switch:], [[w.x, w.y] for w in new.waypoints], atol=1e-9)
    assert np.allclose(xy[-1], SHORT["uav_end_m"]) and states[-1].t_s == pytest.approx(120.0)
    steps = np.linalg.norm(np.diff(np.vstack([SHORT["uav_start_m"], xy]), axis=0), axis=1)
    assert steps.max() <= 3.0 + 1e-6
    assert new.objective == "known" and new.iterations > 0


@pytest.mark.parametrize("kind,args,reason", [
    ("planner", ["-p", "flight_time_s:=50.0"], "flight_time_s: too short"),
    ("planner", ["-p", "flight_time_s:=240"], "expecting type 'DOUBLE'"),
    ("planner", ["-p", "scenario_file:=/nonexistent/scenario.yaml"], "file not found"),
    ("sim_uav", ["-p", "time_scale:=-1.0"], "time_scale out of range"),
    ("monitor", ["-p", "heatmap_rate_hz:=1000.0"], "heatmap_rate_hz out of range"),
])
def test_bad_start_up_parameters_are_one_line_and_exit_2(ros_env, tmp_path, kind, args, reason):
    from uavjam_ros.nodes.procs import NODE_MODULES

    r = subprocess.run([sys.executable, "-m", NODE_MODULES[kind], "--ros-args",
                        "-p", f"plan_store_path:={tmp_path / 'p.json'}",
                        *args] if kind == "planner"
                       else [sys.executable, "-m", NODE_MODULES[kind], "--ros-args", *args],
                       env=ros_env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stdout + r.stderr
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"{kind}: ") and reason in err[0], r.stderr


def test_two_stacks_in_namespaces_fly_side_by_side_without_crosstalk(graph):
    """Issue 11.5: relative topic names; /uav1 and /uav2 each plan, fly and monitor their own
    mission on one domain, and config/nodes.yaml's sections reach the namespaced nodes."""
    from uavjam_ros.nodes import convert

    import yaml

    p = graph.probe
    # the shipped params file, with one value changed to see that it reaches /uav1/monitor
    cfg = yaml.safe_load(NODES_YAML.read_text())
    cfg["/**/monitor"]["ros__parameters"]["heatmap_resolution_m"] = 7.5
    params_file = graph.dir / "nodes.yaml"
    params_file.write_text(yaml.safe_dump(cfg))
    lanes = {"uav1": [50.0, 100.0], "uav2": [50.0, 50.0]}   # y of start, end
    for ns, (y0, y1) in lanes.items():
        p.listen_defaults(ns)
        graph.start("planner", params_file=NODES_YAML, namespace=ns,
                    **planner_params(graph.dir / ns, uav_start_m=[0.0, y0], uav_end_m=[300.0, y1]))
        graph.start("monitor", params_file=params_file, namespace=ns)
        graph.start("sim_uav", params_file=NODES_YAML, namespace=ns, time_scale=30.0,
                    initial_xy_m=[0.0, y0])
    p.listen_defaults()  # the root namespace: nothing may arrive there
    topic = {ns: {t: convert.topic_in(ns, t) for t in (convert.PLAN_TOPIC, convert.STATE_TOPIC,
                                                      convert.SECRECY_TOPIC)} for ns in lanes}
    n = SHORT["flight_time_s"] / SHORT["slot_s"]
    for ns in lanes:
        p.wait_for(lambda ns=ns: any(s.slot == n - 1
                                     for s in p.got(topic[ns][convert.SECRECY_TOPIC])),
                   WAIT, f"{ns}'s flight to end\n{graph.logs()}")
    ids = {}
    for ns, (y0, y1) in lanes.items():
        plans = p.got(topic[ns][convert.PLAN_TOPIC])
        assert len({m.plan_id for m in plans}) == 1, ns
        ids[ns] = plans[-1].plan_id
        assert plans[-1].start.y == y0 and plans[-1].waypoints[-1].y == y1
        flown = [s for s in p.got(topic[ns][convert.STATE_TOPIC]) if not s.holding]
        assert {s.plan_id for s in flown} == {ids[ns]}, ns
        assert {s.plan_id for s in p.got(topic[ns][convert.SECRECY_TOPIC])} == {ids[ns]}, ns
        assert flown[-1].position.y == pytest.approx(y1)
    assert ids["uav1"] != ids["uav2"]
    for t in (convert.PLAN_TOPIC, convert.STATE_TOPIC, convert.SECRECY_TOPIC):
        assert p.got(t) == [], f"a stack published on the root namespace's {t}"
    # config/nodes.yaml's "/**/<node>" sections apply in a namespace
    assert p.get_parameters("uav1/monitor",
                            ["heatmap_resolution_m"]) == {"heatmap_resolution_m": 7.5}
