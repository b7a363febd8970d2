"""Hostile input for the nodes (issue 9): a table of malformed but well-typed messages.

First every case against the one decoder of convert.py (the field it names), then the same
cases sent over DDS to running node processes: each bad message is dropped with one warning
line naming the field, counted in /diagnostics, and the node goes on (a good message after
them is still used). Plus the special cases: a plan refused while flying, a UavState with
slot 2**32-1, a stored plan with a wrongly typed field, a burst of 10,000 states.
"""
from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest

from uavjam_ros import baselines
from uavjam_ros.nodes import convert
from uavjam_ros.errors import MessageError
from uavjam_ros.nodes.convert import Diag, diagnostic_name
from uavjam_ros.planfile import read_plan, write_plan
from uavjam_ros.scenario import Scenario

pytestmark = [pytest.mark.ros]

SHORT = {"uav_start_m": [0.0, 100.0], "uav_end_m": [300.0, 100.0], "slot_s": 1.0,
         "flight_time_s": 120.0, "eval_grid_spacing_m": 5.0}
NAN, INF = math.nan, math.inf


def short_plan(pid: str = "good", **sc_kw):
    sc = Scenario().replace(**{**SHORT, **sc_kw})
    plan = baselines.straight(sc)
    plan.metrics = {"expected_bps_hz": 0.1, "worst_bps_hz": 0.01, "objective_bps_hz": 0.1}
    plan.extra[convert.PLAN_ID_KEY] = pid
    return plan


def _set_wp(i, axis, v):
    def f(m):
        setattr(m.waypoints[i], axis, v)
    return f


def _set_item(field, i, v):
    def f(m):
        a = list(getattr(m, field))
        a[i] = v
        setattr(m, field, a)
    return f


def _set(field, v):
    return lambda m: setattr(m, field, v)


def _shorter(field):
    return lambda m: setattr(m, field, list(getattr(m, field))[:-1])


def _scenario(**kw):
    def f(m):
        d = json.loads(m.scenario_json)
        d.update(kw)
        m.scenario_json = json.dumps(d)
    return f


def _continuation_without_parent(m):
    m.flight_offset_s = 10.0
    m.parent_plan_id = ""


#: (case id, mutation of a good Plan message, the field the error names)
PLAN_CASES = [
    ("offset_nan", _set("flight_offset_s", NAN), "flight_offset_s"),
    ("offset_inf", _set("flight_offset_s", INF), "flight_offset_s"),
    ("offset_negative", _set("flight_offset_s", -1.0), "flight_offset_s"),
    ("offset_huge", _set("flight_offset_s", 1e300), "flight_offset_s"),
    ("offset_fraction", _set("flight_offset_s", 2.5), "flight_offset_s"),
    ("slot_inf", _set("slot_s", INF), "slot_s"),
    ("slot_nan", _set("slot_s", NAN), "slot_s"),
    ("slot_zero", _set("slot_s", 0.0), "slot_s"),
    ("source_nan", _set_item("source_power_w", 3, NAN), "source_power_w[3]"),
    ("jam_inf", _set_item("jam_power_w", 7, INF), "jam_power_w[7]"),
    ("jam_negative", _set_item("jam_power_w", 0, -1.0), "jam_power_w[0]"),
    ("jam_short", _shorter("jam_power_w"), "jam_power_w"),
    ("t_short", _shorter("t_s"), "t_s"),
    ("t_wrong", _set_item("t_s", 4, 99.0), "t_s"),
    ("x_nan", _set_wp(5, "x", NAN), "waypoints[5].x"),
    ("z_inf", _set_wp(2, "z", INF), "waypoints[2].z"),
    ("no_waypoints", _set("waypoints", []), "waypoints"),
    ("off_ellipse", _set_wp(60, "y", 5000.0), "waypoints"),
    ("start_nan", lambda m: setattr(m.start, "y", NAN), "start.y"),
    ("start_moved", lambda m: setattr(m.start, "x", 40.0), "start"),
    ("scenario_empty", _set("scenario_json", ""), "scenario_json"),
    ("scenario_broken", _set("scenario_json", "{"), "scenario_json"),
    ("scenario_list", _set("scenario_json", "[1, 2]"), "scenario_json"),
    ("scenario_deep", _set("scenario_json", "[" * 100_000 + "]" * 100_000), "scenario_json"),
    ("scenario_typed", _scenario(slot_s="fast"), "scenario_json"),
    ("id_empty", _set("plan_id", ""), "plan_id"),
    ("id_unprintable", _set("plan_id", "a\nb"), "plan_id"),
    ("parent_missing", _continuation_without_parent, "parent_plan_id"),
    ("metric_inf", _set("expected_bps_hz", INF), "expected_bps_hz"),
    ("solve_nan", _set("solve_s", NAN), "solve_s"),
    ("objective_empty", _set("objective", ""), "objective"),
    ("objective_unknown", _set("objective", "fastest"), "objective"),
    ("prior_grid_device", _scenario(eve_prior="grid", eve_prior_file="/dev/zero",
                                    eve_prior_grid_m=[]), "scenario_json"),
    ("prior_grid_random", _scenario(eve_prior="grid", eve_prior_file="/dev/urandom",
                                    eve_prior_grid_m=[]), "scenario_json"),
    ("prior_grid_folder", _scenario(eve_prior="grid", eve_prior_file="/",
                                    eve_prior_grid_m=[]), "scenario_json"),
    ("prior_sigma_underflow", _scenario(eve_prior="gaussian", eve_prior_centres_m=[[150, 250]],
                                        eve_prior_sigmas_m=[1e-300]), "scenario_json"),
]


def _state(plan_msg, k, **kw):
    """A good UavState of flight slot k of the plan, with the fields in kw replaced."""
    from uavjam_msgs.msg import UavState

    st = UavState()
    st.slot, st.t_s = k, (k + 1) * plan_msg.slot_s
    wp = plan_msg.waypoints[min(k, len(plan_msg.waypoints) - 1)]
    st.position = convert.point(wp.x, wp.y, wp.z)
    st.source_power_w, st.jam_power_w = 1.0, 0.01
    st.plan_id = plan_msg.plan_id
    for k, v in kw.items():
        if k in ("x", "y", "z"):
            setattr(st.position, k, v)
        else:
            setattr(st, k, v)
    return st


#: (case id, UavState fields, the field the error names); the plan is known to the node
STATE_CASES = [
    ("slot_max", {"slot": 2 ** 32 - 1, "t_s": 2.0 ** 32}, "slot"),
    ("slot_past_end", {"slot": 500, "t_s": 501.0}, "slot"),
    ("t_mismatch", {"slot": 3, "t_s": 77.0}, "t_s"),
    ("t_nan", {"t_s": NAN}, "t_s"),
    ("x_nan", {"x": NAN}, "position.x"),
    ("z_inf", {"z": -INF}, "position.z"),
    ("source_nan", {"source_power_w": NAN}, "source_power_w"),
    ("jam_negative", {"jam_power_w": -0.5}, "jam_power_w"),
    ("id_unprintable", {"plan_id": "\x07"}, "plan_id"),
]


def bad_plan_msg(mutate):
    msg = convert.plan_to_msg(short_plan())
    mutate(msg)
    return msg


# ---- the decoder, case by case -------------------------------------------------------------
def test_plan_message_objective_constants_are_the_objectives():
    from uavjam_msgs.msg import Plan as PlanMsg

    from uavjam_ros import objectives

    assert sorted(convert.msg_objectives()) == sorted(objectives.ALL)
    assert PlanMsg.OBJECTIVE_EXPECTED == "expected" and PlanMsg.OBJECTIVE_HOVER == "hover"



def test_good_messages_decode():
    msg = convert.plan_to_msg(short_plan())
    plan = convert.plan_from_msg(msg)
    assert convert.plan_id_of(plan) == "good" and plan.n_slots == 120
    fp = convert.FlightPlan.of(plan)
    s = convert.state_from_msg(_state(msg, 3))
    convert.check_state_in_plan(s, fp)
    assert s.slot == 3 and s.t_s == 4.0


@pytest.mark.parametrize("case,mutate,field", PLAN_CASES, ids=[c[0] for c in PLAN_CASES])
def test_plan_decoder_names_the_field(case, mutate, field):
    msg = bad_plan_msg(mutate)
    with pytest.raises(MessageError) as e:
        convert.plan_from_msg(msg)
    assert e.value.field == field, str(e.value)
    assert "\n" not in str(e.value) and str(e.value).startswith(field)


@pytest.mark.parametrize("case,fields,field", STATE_CASES, ids=[c[0] for c in STATE_CASES])
def test_state_decoder_names_the_field(case, fields, field):
    msg = convert.plan_to_msg(short_plan())
    fp = convert.FlightPlan.of(convert.plan_from_msg(msg))
    with pytest.raises(MessageError) as e:
        convert.check_state_in_plan(convert.state_from_msg(_state(msg, 3, **fields)), fp)
    assert e.value.field == field, str(e.value)


def test_monitor_core_drops_a_huge_slot_at_once():
    """Issue 9.2: slot 2**32-1 made the monitor fill 4e9 missed slots; now it is refused
    before any filling, and the flight goes on with the next good state."""
    from uavjam_ros.nodes.monitor_core import MonitorCore

    msg = convert.plan_to_msg(short_plan())
    mon = MonitorCore()
    mon.on_plan(convert.flight_plan_from_msg(msg))
    mon.on_state(convert.state_from_msg(_state(msg, 0)))
    t0 = time.process_time()
    with pytest.raises(MessageError, match="^slot: "):
        mon.on_state(convert.state_from_msg(_state(msg, 0, slot=2 ** 32 - 1, t_s=2.0 ** 32)))
    assert time.process_time() - t0 < 1.0 and mon.filled == 0
    rec = mon.on_state(convert.state_from_msg(_state(msg, 1)))
    assert rec[0].slots_averaged == 2 and mon.filled == 0


def test_stored_plan_with_a_wrongly_typed_field_falls_back(tmp_path):
    from uavjam_ros.nodes.planner_core import PlannerCore

    store = tmp_path / "plan.json"
    write_plan(store, short_plan())
    assert read_plan(store).n_slots == 120
    warned = []
    for key, value in (("iterations", "many"), ("metrics", [1, 2]), ("flight_offset_s", "x"),
                       ("solve_s", {"a": 1}), ("plan_id", 7), ("objective", 5)):
        d = json.loads(store.read_text())
        d[key] = value
        bad = tmp_path / f"bad_{key}.json"
        bad.write_text(json.dumps(d))
        core = PlannerCore(Scenario().replace(**SHORT), bad, log=lambda s: None,
                           warn=warned.append)
        assert core.restore() is None, key
        assert "solving instead" in core.store_fallback and str(bad) in core.store_fallback
        level, _, kv = core.diagnostic()
        assert kv[Diag.STORE_FALLBACK] == core.store_fallback and level == 2
    assert len(warned) == 6 and all("\n" not in w for w in warned)


# ---- the nodes, over DDS ---------------------------------------------------------------------
def _count(proc, text):
    return proc.log_text().count(text)


def _wait(pred, what, timeout_s=60.0, proc=None):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return
        if proc is not None:
            assert proc.alive(), f"{proc.name} died:\n{proc.log_text()[-3000:]}"
        time.sleep(0.05)
    raise TimeoutError(f"timed out waiting for {what}"
                       + (f":\n{proc.log_text()[-3000:]}" if proc else ""))


def _diag(probe, name):
    out = []
    for arr in probe.got(convert.DIAGNOSTICS_TOPIC):
        out += [{kv.key: kv.value for kv in st.values} for st in arr.status if st.name == name]
    return out


@pytest.fixture
def nodes(ros_env, ros_domain_id, tmp_path):
    from uavjam_ros.nodes import procs
    from uavjam_ros.nodes.probe import Probe

    started: list = []
    probe = Probe(ros_domain_id, "hostile_probe")

    def start(kind, **params):
        p = procs.start_node(kind, ros_env, params=params, log_path=tmp_path / f"{kind}.log")
        started.append(p)
        return p

    try:
        yield probe, start
    finally:
        probe.close()
        procs.stop_all(started)


def test_sim_uav_monitor_bridge_drop_bad_plans_and_go_on(nodes, tmp_path):
    from uavjam_msgs.msg import Plan as PlanMsg

    probe, start = nodes
    probe.listen_defaults()
    sim = start("sim_uav", time_scale=50.0)
    mon = start("monitor")
    bridge = start("mavlink_bridge", export_dir=str(tmp_path / "bridge"))
    pub = probe.node.create_publisher(PlanMsg, convert.PLAN_TOPIC, convert.latched_qos())
    for p in (sim, mon, bridge):
        _wait(lambda p=p: "until a plan" in p.log_text() or "waiting for a plan" in p.log_text()
              or "home " in p.log_text(), f"{p.name} to start", proc=p)
    _wait(lambda: pub.get_subscription_count() >= 3, "three plan subscribers")
    cases = [(c, bad_plan_msg(m), f) for c, m, f in PLAN_CASES]
    # one pass: every node gets every message; check each node's drop lines in order
    for i, (case, msg, field) in enumerate(cases):
        pub.publish(msg)
        for p in (sim, mon, bridge):
            _wait(lambda p=p: _count(p, f"dropped a message on {convert.PLAN_TOPIC}: ") >= i + 1,
                  f"{p.name} to drop {case}", proc=p)
    n = len(cases)
    for p in (sim, mon, bridge):
        lines = [ln for ln in p.log_text().splitlines() if "dropped a message on" in ln]
        assert len(lines) == n, p.name
        for (case, _, field), ln in zip(cases, lines):
            assert f"{convert.PLAN_TOPIC}: {field}" in ln, (p.name, case, ln)
        assert "Traceback" not in p.log_text() and p.alive()
    for p, name in ((sim, diagnostic_name("sim_uav", Diag.SIM_TASK)),
                    (mon, diagnostic_name("monitor", Diag.MONITOR_TASK)),
                    (bridge, diagnostic_name("mavlink_bridge", Diag.BRIDGE_TASK))):
        _wait(lambda name=name: any(kv.get(Diag.REJECTED) == str(n) for kv in _diag(probe, name)),
              f"{name} diagnostics to count {n} drops", proc=p)
    # and each still takes a good plan
    good = convert.plan_to_msg(short_plan("fine"))
    pub.publish(good)
    _wait(lambda: any(s.plan_id == "fine" and not s.holding
                      for s in probe.got(convert.STATE_TOPIC)),
          "sim_uav to fly the good plan", proc=sim)
    _wait(lambda: any(s.plan_id == "fine" for s in probe.got(convert.SECRECY_TOPIC)),
          "the monitor to follow it", proc=mon)
    _wait(lambda: "exported" in bridge.log_text(), "the bridge to export it", proc=bridge)
    # issue 9.1: a plan refused while flying (a fresh plan mid-flight), twice
    for pid in ("other1", "other2"):
        pub.publish(convert.plan_to_msg(short_plan(pid)))
        _wait(lambda pid=pid: f"plan refused: plan {pid} starts a new flight" in sim.log_text(),
              f"sim_uav to refuse {pid}", proc=sim)
    time.sleep(0.5)
    assert sim.alive() and "Traceback" not in sim.log_text()
    k = max(s.slot for s in probe.got(convert.STATE_TOPIC) if s.plan_id == "fine")
    _wait(lambda: max(s.slot for s in probe.got(convert.STATE_TOPIC) if s.plan_id == "fine") > k,
          "sim_uav to fly on after refusing", proc=sim)


def test_monitor_and_planner_drop_bad_states_and_go_on(nodes, tmp_path):
    from uavjam_msgs.msg import Plan as PlanMsg
    from uavjam_msgs.msg import UavState

    probe, start = nodes
    probe.listen_defaults()
    mon = start("monitor")
    planner = start("planner", objective="straight", plan_store_path=str(tmp_path / "p.json"),
                    plan_on_start=False,
                    **{k: v for k, v in SHORT.items() if k != "eval_grid_spacing_m"})
    plan_pub = probe.node.create_publisher(PlanMsg, convert.PLAN_TOPIC, convert.latched_qos())
    state_pub = probe.node.create_publisher(UavState, convert.STATE_TOPIC, convert.state_qos())
    _wait(lambda: state_pub.get_subscription_count() >= 2, "two state subscribers")
    good = convert.plan_to_msg(short_plan("known"))
    plan_pub.publish(good)
    _wait(lambda: "plan known" in mon.log_text(), "the monitor to take the plan", proc=mon)
    state_pub.publish(_state(good, 0))
    _wait(lambda: any(s.slot == 0 for s in probe.got(convert.SECRECY_TOPIC)), "slot 0", proc=mon)
    cases = [(c, _state(good, 3, **f), fld) for c, f, fld in STATE_CASES]
    for i, (case, msg, field) in enumerate(cases):
        state_pub.publish(msg)
        _wait(lambda: _count(mon, f"dropped a message on {convert.STATE_TOPIC}: ") >= i + 1,
              f"the monitor to drop {case}", proc=mon)
    lines = [ln for ln in mon.log_text().splitlines() if "dropped a message on" in ln]
    assert ([f"{convert.STATE_TOPIC}: {f}" in ln for (_, _, f), ln in zip(cases, lines)]
            == [True] * len(cases))
    # the planner knows no plan "known": only the field checks apply to it
    n_plain = sum(1 for c, _, _ in STATE_CASES
                  if c not in ("slot_max", "slot_past_end", "t_mismatch"))
    _wait(lambda: _count(planner, f"dropped a message on {convert.STATE_TOPIC}: ") == n_plain,
          "the planner to drop the malformed states", proc=planner)
    state_pub.publish(_state(good, 1))
    _wait(lambda: any(s.slot == 1 for s in probe.got(convert.SECRECY_TOPIC)), "slot 1 after them",
          proc=mon)
    last = [s for s in probe.got(convert.SECRECY_TOPIC) if s.slot == 1][-1]
    assert np.isfinite(last.avg_secrecy_mean_bps_hz)
    name = diagnostic_name("monitor", Diag.MONITOR_TASK)
    _wait(lambda: any(kv.get(Diag.REJECTED) == str(len(cases)) and kv.get(Diag.FILLED) == "0"
                      for kv in _diag(probe, name)), "monitor diagnostics", proc=mon)
    assert mon.alive() and planner.alive()


def test_planner_with_a_wrongly_typed_stored_plan_solves_and_says_so(nodes, tmp_path):
    probe, start = nodes
    probe.listen_defaults()
    store = tmp_path / "store.json"
    write_plan(store, short_plan())
    d = json.loads(store.read_text())
    d["iterations"] = "many"
    store.write_text(json.dumps(d))
    planner = start("planner", objective="straight", plan_store_path=str(store),
                    **{k: v for k, v in SHORT.items() if k != "eval_grid_spacing_m"})
    _wait(lambda: probe.got(convert.PLAN_TOPIC), "a solved plan", proc=planner)
    assert "solving instead" in planner.log_text() and planner.alive()
    name = diagnostic_name("planner", Diag.PLANNER_TASK)
    _wait(lambda: any("solving instead" in kv.get(Diag.STORE_FALLBACK, "")
                      for kv in _diag(probe, name)), "the fallback in diagnostics", proc=planner)


@pytest.mark.timeout(600)  # 10,000 updates over a 10,000-point grid: minutes on a loaded machine
def test_monitor_processes_a_burst_of_10000_states_whole(nodes):
    """Issue 9.11: 10,000 states published at once (a late join, a fast time scale)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from uavjam_msgs.msg import Plan as PlanMsg
    from uavjam_msgs.msg import UavState

    probe, start = nodes
    probe.listen(convert.DIAGNOSTICS_TOPIC, DiagnosticArray, 100)  # not the 2 x 10,000 messages
    n = 10_000
    plan = short_plan("burst", slot_s=0.03, flight_time_s=300.0, eval_grid_spacing_m=20.0)
    assert plan.n_slots == n
    msg = convert.plan_to_msg(plan)
    mon = start("monitor")
    plan_pub = probe.node.create_publisher(PlanMsg, convert.PLAN_TOPIC, convert.latched_qos())
    state_pub = probe.node.create_publisher(UavState, convert.STATE_TOPIC, convert.state_qos(n))
    plan_pub.publish(msg)
    _wait(lambda: "plan burst" in mon.log_text(), "the monitor to take the plan", proc=mon)
    _wait(lambda: state_pub.get_subscription_count() >= 1, "the monitor's state reader")
    states = [_state(msg, k) for k in range(n)]
    for st in states:
        st.source_power_w = float(plan.source_power_w[st.slot])
        st.jam_power_w = float(plan.jam_power_w[st.slot])
    states[-1].finished = True
    for st in states:
        state_pub.publish(st)
    name = diagnostic_name("monitor", Diag.MONITOR_TASK)
    try:
        _wait(lambda: any(kv.get(Diag.UPDATES) == str(n) for kv in _diag(probe, name)),
              f"{n} monitor updates", timeout_s=500.0, proc=mon)
    except TimeoutError:
        last = (_diag(probe, name) or [{}])[-1]
        raise AssertionError(f"the monitor's last diagnostics: {last}") from None
    kv = [kv for kv in _diag(probe, name) if kv.get(Diag.UPDATES) == str(n)][-1]
    assert kv[Diag.FILLED] == "0" and kv[Diag.REJECTED] == "0"
    assert "flight done (10000 slots)" in mon.log_text()


def test_a_node_ends_when_its_starter_is_killed(ros_env, tmp_path):
    """No node outlives the run that started it, even a starter killed by SIGKILL."""
    import os
    import signal
    import subprocess
    import sys

    starter = subprocess.Popen(
        [sys.executable, "-c",
         "import sys, time\n"
         "from uavjam_ros.nodes import procs\n"
         "from uavjam_ros.rosenv import ros_environment\n"
         f"p = procs.start_node('sim_uav', ros_environment({int(ros_env['ROS_DOMAIN_ID'])}), "
         f"log_path={str(tmp_path / 'sim.log')!r})\n"
         "print(p.popen.pid, flush=True)\n"
         "time.sleep(600)\n"],
        env=ros_env, stdout=subprocess.PIPE, text=True)
    node_pid = int(starter.stdout.readline())
    try:
        _wait(lambda: "sim_uav" in (tmp_path / "sim.log").read_text()
              if (tmp_path / "sim.log").exists() else False, "the node to start", 60.0)
        time.sleep(1.0)
        assert _alive(node_pid)
        starter.kill()  # SIGKILL: the starter runs no clean-up at all
        starter.wait(10)
        deadline = time.monotonic() + 20.0
        while _alive(node_pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _alive(node_pid), (tmp_path / "sim.log").read_text()[-2000:]
    finally:
        if starter.poll() is None:
            starter.kill()
        if _alive(node_pid):
            os.kill(node_pid, signal.SIGKILL)


def _alive(pid: int) -> bool:
    """Whether pid runs (not gone, not a zombie)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.parametrize("text", ["grid(/dev/zero)", "grid(/dev/urandom)", "grid(/)",
                                  "gaussian(x=150, y=250, sigma=1e-300)"])
def test_planner_refuses_a_bad_prior_parameter_and_keeps_serving(nodes, tmp_path, text):
    """`ros2 param set /planner prior 'grid(/dev/zero)'`: refused in one line, planner alive."""
    probe, start = nodes
    planner = start("planner", objective="straight", plan_store_path=str(tmp_path / "p.json"),
                    plan_on_start=False)
    _wait(lambda: probe.node.count_publishers("/" + convert.PLAN_TOPIC) >= 1, "the planner",
          proc=planner)
    res = probe.set_parameters("planner", {"prior": text})
    assert len(res) == 1 and not res[0].successful, res
    assert res[0].reason.startswith("prior: eve_prior_") and "\n" not in res[0].reason
    assert _count(planner, "rejected parameters: prior: eve_prior_") == 1
    assert probe.get_parameters("planner", ["prior"])["prior"] == "uniform"
    assert planner.alive()
