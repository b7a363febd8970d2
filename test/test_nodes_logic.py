"""Node logic without a ROS graph: PlannerCore, SimCore, MonitorCore, parameter checks,
heat map and markers. The integration tests over DDS are in test_nodes_graph.py."""
from __future__ import annotations

import json
import time

import numpy as np
import pytest

from uavjam_ros import baselines, metrics
from uavjam_ros.nodes import convert
from uavjam_ros.errors import MessageError, SolveFailed
from uavjam_ros.nodes.convert import FlightPlan, StateSample
from uavjam_ros.nodes.monitor_core import MonitorCore
from uavjam_ros.nodes.params import ParamSpec, check_value
from uavjam_ros.nodes.planner_core import PlannerCore, SolveRequest, planner_specs
from uavjam_ros.nodes.sim_core import SimCore
from uavjam_ros.nodes.viz import HeatGrid, build_markers
from uavjam_ros.planfile import check_constraints, read_plan
from uavjam_ros.scenario import Scenario

SHORT = dict(uav_start_m=[0.0, 100.0], uav_end_m=[300.0, 100.0], slot_s=1.0,
             flight_time_s=120.0, eval_grid_spacing_m=5.0)


def short_scenario(**kw) -> Scenario:
    return Scenario().replace(**{**SHORT, **kw})


def UavObservation(slot, t_s, xy_m, plan_id, finished, holding, wall_s, stamp_s=None):
    """What the planner node makes of a UavState (powers do not matter to the planner)."""
    return StateSample(slot, t_s, np.array([*xy_m, 100.0]), 0.0, 0.0, plan_id, finished,
                       holding, wall_s=wall_s, stamp_s=stamp_s)


def values_for(sc: Scenario, **kw) -> dict:
    v = {s.name: s.default for s in planner_specs(sc)}
    v.update(kw)
    return v


@pytest.fixture
def core(tmp_path) -> PlannerCore:
    return PlannerCore(short_scenario(), tmp_path / "store" / "plan.json", log=lambda s: None,
                       warn=lambda s: None)


def accepted(core: PlannerCore, objective: str = "straight", **kw) -> "object":
    sc = core.scenario_for(values_for(core.base, **kw))
    plan = core.solve(SolveRequest(sc, objective, np.array([150.0, 250.0])))
    core.accept(plan)
    return plan


# ---- parameters --------------------------------------------------------------------------------
def test_check_value_gives_reasons():
    s = ParamSpec("time_scale", 1.0, "x", 0.001, 10.0)
    assert check_value(s, 2.0) is None
    assert "must be <= 10" in check_value(s, 11.0)
    assert "must be a number" in check_value(s, "fast")
    arr = ParamSpec("uav_start_m", [0.0, 0.0], "x", -5.0, 5.0, length=2)
    assert "2 numbers" in check_value(arr, [1.0])
    ch = ParamSpec("objective", "expected", "x", choices=("expected", "worst"))
    assert "one of expected, worst" in check_value(ch, "best")


def test_planner_check_rejects_cross_field_rule_with_reason(core):
    specs = {s.name: s for s in planner_specs(core.base)}
    good = values_for(core.base)
    assert core.check(good, specs) is None
    # 300 m at 3 m/s needs 100 s: a 50 s flight breaks the mobility rule of MODEL.md 1
    why = core.check({**good, "flight_time_s": 50.0}, specs)
    assert why.startswith("flight_time_s: too short")
    assert "slot_s" in core.check({**good, "flight_time_s": 120.5}, specs)
    assert "objective" in core.check({**good, "objective": "fastest"}, specs)
    assert "max_speed_mps" in core.check({**good, "max_speed_mps": -1.0}, specs)


def test_planner_parameter_range_is_what_the_scenario_accepts(core):
    """A value inside the descriptor's range is never refused later by the scenario check."""
    specs = {s.name: s for s in planner_specs(core.base)}
    good = values_for(core.base)
    top = specs["opt_sample_points"].max
    assert core.check({**good, "opt_sample_points": int(top)}, specs) is None
    assert "opt_sample_points" in core.check({**good, "opt_sample_points": int(top) + 1}, specs)


# ---- planner core ------------------------------------------------------------------------------
def test_planner_solve_accept_persist_restore(core, tmp_path):
    plan = accepted(core)
    pid = convert.plan_id_of(plan)
    assert len(pid) == 16
    assert core.store_path.exists()
    on_disk = read_plan(core.store_path)
    assert convert.plan_id_of(on_disk) == pid
    assert np.array_equal(on_disk.q_xy_m, plan.q_xy_m)
    m = metrics.evaluate_plan(plan, exact=False)
    assert on_disk.metrics["expected_bps_hz"] == pytest.approx(m.expected_bps_hz, abs=1e-12)
    fresh = PlannerCore(core.base, core.store_path, log=lambda s: None, warn=lambda s: None)
    back = fresh.restore()
    assert back is not None and convert.plan_id_of(back) == pid
    assert np.array_equal(back.jam_power_w, plan.jam_power_w)


def test_planner_speed_margin_plans_below_the_design_speed(core):
    """speed_margin m: the planner's plan steps at most V / (1 + m) per second (issue 16)."""
    v_mps, m = core.base.max_speed_mps, 0.15

    def fastest_mps(plan):
        xy = np.vstack([np.asarray(core.base.uav_start_m[:2]), plan.q_xy_m])
        return float(np.max(np.hypot(*np.diff(xy, axis=0).T)) / plan.slot_s)

    free = accepted(core, "hover")
    held = accepted(core, "hover", speed_margin=m)
    assert fastest_mps(free) > v_mps / (1 + m) + 0.1  # hover dashes at V: the check can fail
    assert fastest_mps(held) <= v_mps / (1 + m) + 1e-6
    assert core.scenario_for(values_for(core.base)) == core.base  # m = 0: the scenario itself
    specs = {s.name: s for s in planner_specs(core.base)}
    assert "speed_margin" in core.check(values_for(core.base, speed_margin=-1.0), specs)
    # too slow to reach the end in time: refused, naming the parameter
    assert core.check(values_for(core.base, speed_margin=0.5), specs).startswith("speed_margin")


def test_planner_never_accepts_an_infeasible_plan(core):
    accepted(core)
    before = core.store_path.read_text()
    sc = core.scenario_for(values_for(core.base, flight_time_s=1000.0))
    # hover above a point far outside the coverage ellipse: the path leaves it
    with pytest.raises(SolveFailed, match="rejected: plan violates constraints: .*ellipse"):
        core.solve(SolveRequest(sc, "hover", np.array([150.0, 1500.0])))
    assert core.store_path.read_text() == before


def test_planner_restore_ignores_a_corrupt_store(core):
    core.store_path.parent.mkdir(parents=True)
    core.store_path.write_text('{"schema": "uavjam.plan/1", "slots": ')
    assert core.restore() is None
    assert "stored plan not used" in core.last_error


def test_continuation_request_starts_where_the_uav_will_be(core):
    plan = accepted(core)
    pid = convert.plan_id_of(plan)
    core.observe(UavObservation(30, 31.0, plan.q_xy_m[30], pid, False, False, 0.0))
    req = core.continuation(values_for(core.base), lead_slots=5)
    assert req.switch_flight_slot == 35
    assert np.allclose(req.scenario.uav_start_m, plan.q_xy_m[35])
    assert req.scenario.n_slots == plan.n_slots - 36
    assert req.flight_offset_s == pytest.approx(36.0)
    assert req.scenario.uav_end_m == plan.scenario.uav_end_m
    cont = core.solve(req)
    assert convert.flight_offset_of(cont) == pytest.approx(36.0)
    assert convert.parent_of(cont) == pid
    rep = check_constraints(cont.scenario, cont.q_xy_m, cont.source_power_w, cont.jam_power_w,
                            start_xy_m=plan.q_xy_m[35], end_xy_m=plan.scenario.qf_m)
    assert rep.ok, rep
    # too close to the end
    core.observe(UavObservation(plan.n_slots - 3, plan.n_slots - 2.0, plan.q_xy_m[-3], pid, False,
                                False, 0.0))
    with pytest.raises(SolveFailed, match="too close to the end"):
        core.continuation(values_for(core.base), lead_slots=1)
    core.observe(UavObservation(5, 0.0, plan.q_xy_m[5], pid, True, True, 0.0))
    with pytest.raises(SolveFailed, match="not flying"):
        core.continuation(values_for(core.base), lead_slots=1)


# ---- simulated UAV -----------------------------------------------------------------------------
def fp_of(plan, pid, offset=0.0, parent="") -> FlightPlan:
    plan.extra.update({convert.PLAN_ID_KEY: pid, convert.OFFSET_KEY: offset,
                       convert.PARENT_KEY: parent})
    return FlightPlan.of(plan)


def fly(sim: SimCore, until_wall: float, dt: float, start: float = 0.0):
    slots, poses = [], []
    rng = np.random.default_rng(0)
    w = start
    while w < until_wall:
        w += dt * rng.uniform(0.2, 1.8)  # uneven ticks, like a loaded machine
        ev, pose = sim.step(w)
        slots += ev
        poses += [(e.wall_s, e.xyz_m) for e in ev] + [(pose.wall_s, pose.xyz_m)]
    return slots, poses, w


def max_speed(poses, scale):
    worst = 0.0
    for (w0, p0), (w1, p1) in zip(poses, poses[1:]):
        assert w1 >= w0 - 1e-12, "pose times go backwards"
        d = float(np.linalg.norm(p1 - p0))
        if w1 > w0:
            worst = max(worst, d / ((w1 - w0) * scale))
        else:
            assert d < 1e-9
    return worst


def test_sim_flies_the_plan_in_order_within_speed_limit():
    sc = short_scenario()
    plan = baselines.hover(sc, np.array([150.0, 160.0]))  # moves at V, hovers, moves at V
    sim = SimCore(np.array([-100.0, 100.0, 100.0]), time_scale=10.0)
    ev, pose = sim.step(0.0)
    assert ev == [] and np.allclose(pose.xyz_m, [-100, 100, 100])  # holds without a plan
    ok, _ = sim.offer(fp_of(plan, "A"), 0.0)
    assert ok
    slots, poses, _ = fly(sim, 13.0, 0.02)
    assert [e.slot for e in slots] == list(range(plan.n_slots))
    assert np.allclose([e.xyz_m[:2] for e in slots], plan.q_xy_m, atol=1e-9)
    assert np.allclose([e.jam_power_w for e in slots], plan.jam_power_w)
    assert slots[-1].finished and not sim.flying and sim.finished
    assert max_speed(poses, 10.0) <= sc.max_speed_mps * (1 + 1e-6)
    assert sim.speed_clamps == 0
    # stopped at qf
    assert np.allclose(sim.step(100.0)[1].xyz_m[:2], sc.qf_m)
    # the same plan again (e.g. a restarted planner republishing) is not flown twice
    assert sim.offer(fp_of(plan, "A"), 100.0)[0] is False


def test_sim_switches_to_a_continuation_at_its_slot():
    sc = short_scenario()
    plan = baselines.straight(sc)
    sim = SimCore(np.array([0.0, 100.0, 100.0]), time_scale=10.0)
    sim.offer(fp_of(plan, "A"), 0.0)
    slots, poses, w = fly(sim, 3.0, 0.02)            # ~30 s of flight
    k_now = sim.current_slot(w)
    K = k_now + 10
    rest = sc.replace(uav_start_m=list(plan.q_xy_m[K]), flight_time_s=(plan.n_slots - 1 - K) * 1.0)
    cont = baselines.hover(rest, np.array([200.0, 130.0]))
    assert check_constraints(rest, cont.q_xy_m, cont.source_power_w, cont.jam_power_w).ok
    # a fresh plan (offset 0) mid-flight is refused
    assert sim.offer(fp_of(baselines.straight(sc), "X"), w)[0] is False
    # a continuation that starts elsewhere is refused
    bad = fp_of(baselines.straight(rest), "Y", offset=(K + 2) * 1.0, parent="A")
    ok, why = sim.offer(bad, w)
    assert not ok and "will be at" in why
    ok, why = sim.offer(fp_of(cont, "B", offset=(K + 1) * 1.0, parent="A"), w)
    assert ok, why
    s2, p2, _ = fly(sim, 20.0, 0.02, start=w)
    slots += s2
    poses += p2
    assert [e.slot for e in slots] == list(range(plan.n_slots))
    xy = np.array([e.xyz_m[:2] for e in slots])
    assert np.allclose(xy[:K + 1], plan.q_xy_m[:K + 1])
    assert np.allclose(xy[K + 1:], cont.q_xy_m)
    assert {e.plan_id for e in slots[K + 1:]} == {"B"}
    assert slots[-1].t_s == pytest.approx(sc.flight_time_s) and np.allclose(xy[-1], sc.qf_m)
    assert max_speed(poses, 10.0) <= sc.max_speed_mps * (1 + 1e-6)
    assert sim.speed_clamps == 0
    # a continuation whose switch slot has passed is refused
    sim2 = SimCore(np.zeros(3), 10.0)
    sim2.offer(fp_of(baselines.straight(sc), "C"), 0.0)
    fly(sim2, 5.0, 0.05)
    ok, why = sim2.offer(fp_of(cont, "D", offset=(K + 1) * 1.0, parent="C"), 5.0)
    assert not ok and "already in slot" in why


def test_sim_time_scale_change_keeps_position_continuous():
    sc = short_scenario()
    sim = SimCore(np.zeros(3), 5.0)
    sim.offer(fp_of(baselines.straight(sc), "A"), 0.0)
    before = sim.step(2.0)[1].xyz_m
    sim.set_time_scale(50.0, 2.0)
    after = sim.step(2.0)[1].xyz_m
    assert np.allclose(before, after)
    assert sim.flight_time(3.0) == pytest.approx(10.0 + 50.0)


def test_sim_pose_stream_as_published_never_exceeds_v_in_integer_stamps():
    """What sim_uav publishes on /uav/pose, replayed without ROS: wall seconds from an integer
    nanosecond clock on an epoch origin (``_now``), stamps rounded back to nanoseconds
    (``_stamp``), hold poses before the plan and after the flight, the plan taken as
    ``_on_plan`` does (tick, offer, tick) and uneven 50 Hz ticks. Every consecutive pair, in
    integer-nanosecond stamp differences, moves at most V: positions match their stamps.
    (The graph test checks the same; epoch seconds as float64 are only good to 2.4e-7 s, i.e.
    1.1e-5 m at 15 x 3 m/s, so stamp differences must be taken in integer nanoseconds.)"""
    sc = short_scenario()
    plan = baselines.hover(sc, np.array([150.0, 160.0]))  # most of the flight at exactly V
    scale = 15.0
    t0_ns = 1_797_210_000_123_456_789
    now_ns = t0_ns
    rng = np.random.default_rng(1)
    sim = SimCore(np.array([*sc.q0_m, 100.0]), time_scale=scale)
    stream: list[tuple[int, np.ndarray]] = []  # (stamp ns, xyz) in publication order

    def now_s() -> float:
        return (now_ns - t0_ns) * 1e-9

    def stamp(wall_s: float) -> int:
        return t0_ns + int(round(wall_s * 1e9))

    def tick() -> None:  # SimUavNode._tick
        if not sim.flying:
            return
        events, pose = sim.step(now_s())
        stream.extend((stamp(e.wall_s), e.xyz_m.copy()) for e in events)
        if sim.flying:
            stream.append((stamp(pose.wall_s), pose.xyz_m.copy()))

    def hold_tick() -> None:  # SimUavNode._hold_tick
        if not sim.flying:
            w = now_s()
            stream.append((stamp(w), sim.holding_state(w).xyz_m.copy()))

    for _ in range(3):
        now_ns += int(rng.integers(400_000_000, 600_000_000))
        hold_tick()
    tick()  # _on_plan
    ok, why = sim.offer(fp_of(plan, "A"), now_s())
    assert ok, why
    now_ns += int(rng.integers(1, 50_000))
    tick()
    while sim.flying:
        now_ns += int(rng.integers(2_000_000, 40_000_000))  # 50 Hz, loaded: early and late
        tick()
        if rng.random() < 0.02:
            now_ns += int(rng.integers(1, 2_000))
            hold_tick()  # a hold tick between flight ticks publishes nothing while flying
    for _ in range(3):
        now_ns += int(rng.integers(400_000_000, 600_000_000))
        hold_tick()

    t_ns = np.array([t for t, _ in stream], dtype=np.int64)
    q = np.array([x for _, x in stream])
    assert len(stream) > plan.n_slots and np.all(np.diff(t_ns) >= 0)
    dist = np.linalg.norm(np.diff(q, axis=0), axis=1)
    flight_dt = np.diff(t_ns) * 1e-9 * scale
    moving = dist > 1e-6
    assert (np.abs(dist[moving] - sc.max_speed_mps * flight_dt[moving]) < 1e-6).mean() > 0.5
    # a slot end is stamped to the nearest ns: off its exact time by <= 0.5 ns, i.e. 2.3e-8 m
    assert np.all(dist <= sc.max_speed_mps * flight_dt + 1e-7)
    assert np.allclose(q[-1, :2], sc.qf_m) and sim.finished and sim.speed_clamps == 0


# ---- monitor ------------------------------------------------------------------------------------
def states_of(plan, pid, first=0):
    return [StateSample(first + n, (first + n + 1) * plan.slot_s, plan.q_xyz_m[n],
                        float(plan.source_power_w[n]), float(plan.jam_power_w[n]), pid,
                        finished=n == plan.n_slots - 1) for n in range(plan.n_slots)]


def test_monitor_flight_average_equals_evaluate_plan():
    sc = short_scenario()
    plan = baselines.hover(sc, np.array([300.0, 70.0]))
    fp = fp_of(plan, "A")
    mon = MonitorCore()
    states = states_of(plan, "A")
    assert mon.on_state(states[0]) == []          # before the plan: buffered
    recs = mon.on_plan(fp)
    assert len(recs) == 1
    for s in states[1:]:
        recs += mon.on_state(s)
    assert mon.on_state(states[-1]) == []         # a repeat is not counted twice
    assert mon.on_state(StateSample(0, 0, states[0].xyz_m, 0, 0, "", holding=True)) == []
    last = recs[-1]
    ref = metrics.evaluate_plan(plan, exact=False)
    assert last.slots_averaged == plan.n_slots and last.finished
    assert last.avg.secrecy_mean_bps_hz == pytest.approx(ref.expected_bps_hz, abs=1e-9)
    assert last.avg.secrecy_worst_bps_hz == pytest.approx(ref.worst_bps_hz, abs=1e-9)
    cand = [c.secrecy_bps_hz for c in ref.at_candidates]
    assert np.allclose(last.avg.secrecy_at_candidates_bps_hz, cand, atol=1e-9)
    # per-slot Bob rate and flight-average secrecy at the candidates, against MODEL.md 3
    # written out slot by slot here (no SecrecyEvaluator)
    g0 = 10 ** (sc.beta0_db / 10)
    a, b = np.array(sc.alice_m[:2]), np.array(sc.bob_m[:2])
    d_ab = float(np.hypot(*(b - a)))
    s_cand = np.zeros(len(sc.eve_candidates_m))
    for n in range(plan.n_slots):
        q, pa, pu = plan.q_xy_m[n], plan.source_power_w[n], plan.jam_power_w[n]
        d_b = float(np.sum((q - b) ** 2) + sc.altitude_m ** 2)
        sinr_b = (np.exp(-0.5772156649) * pa * g0 * d_ab ** (-sc.path_loss_exponent)
                  / (pu * g0 / d_b + 1))
        r_b = np.log2(1 + sinr_b)
        assert recs[n].now.bob_rate_bps_hz == pytest.approx(r_b, rel=1e-9)
        for i, e in enumerate(sc.eve_candidates_m):
            w = np.array(e[:2])
            d_aw = float(np.hypot(*(w - a)))
            d_w = float(np.sum((q - w) ** 2) + sc.altitude_m ** 2)
            r_e = np.log2(1 + pa * g0 * d_aw ** (-sc.path_loss_exponent) / (pu * g0 / d_w + 1))
            s_cand[i] += max(0.0, r_b - r_e) / plan.n_slots
    assert np.allclose(last.avg.secrecy_at_candidates_bps_hz, s_cand, rtol=1e-9, atol=1e-15)
    assert s_cand.max() > 1e-6  # the check compares numbers, not zeros
    # the mean over the monitor's point set, slot by slot from the same formulas
    pts = mon.evaluator.points_xy_m
    d_aw = np.hypot(pts[:, 0] - a[0], pts[:, 1] - a[1])
    s_pts = np.zeros(len(pts))
    for n in range(plan.n_slots):
        q, pa, pu = plan.q_xy_m[n], plan.source_power_w[n], plan.jam_power_w[n]
        r_b = np.log2(1 + np.exp(-0.5772156649) * pa * g0 * d_ab ** (-sc.path_loss_exponent)
                      / (pu * g0 / (np.sum((q - b) ** 2) + sc.altitude_m ** 2) + 1))
        d_w = (pts[:, 0] - q[0]) ** 2 + (pts[:, 1] - q[1]) ** 2 + sc.altitude_m ** 2
        r_e = np.log2(1 + pa * g0 * d_aw ** (-sc.path_loss_exponent) / (pu * g0 / d_w + 1))
        s_pts += np.maximum(0.0, r_b - r_e) / plan.n_slots
    assert last.avg.secrecy_mean_bps_hz == pytest.approx(s_pts.mean(), rel=1e-9)
    assert last.avg.secrecy_worst_bps_hz == pytest.approx(s_pts.min(), rel=1e-9, abs=1e-15)
    assert s_pts.mean() > 1e-4
    # a new flight (another plan id, from flight slot 0) starts the averages again
    mon.on_plan(fp_of(plan, "A2"))
    again = mon.on_state(states_of(plan, "A2")[0])
    assert len(again) == 1 and again[0].slots_averaged == 1 and again[0].plan_id == "A2"
    assert again[0].avg.secrecy_mean_bps_hz == pytest.approx(recs[0].avg.secrecy_mean_bps_hz,
                                                             abs=1e-12)
    mon.on_plan(fp_of(baselines.straight(sc), "S"))
    r0 = mon.on_state(states_of(baselines.straight(sc), "S")[0])
    assert r0[0].slots_averaged == 1


def test_monitor_fills_a_missed_slot_from_the_plan():
    sc = short_scenario()
    plan = baselines.straight(sc)
    mon = MonitorCore()
    mon.on_plan(fp_of(plan, "A"))
    recs = []
    for s in states_of(plan, "A"):
        if s.slot != 40:
            recs += mon.on_state(s)
    ref = metrics.evaluate_plan(plan, exact=False)
    assert recs[-1].filled_from_plan == 1 and recs[-1].slots_averaged == plan.n_slots
    assert recs[-1].avg.secrecy_mean_bps_hz == pytest.approx(ref.expected_bps_hz, abs=1e-9)


def test_monitor_averages_a_flight_across_a_replan():
    sc = short_scenario()
    a = baselines.straight(sc)
    K = 50
    rest = sc.replace(uav_start_m=list(a.q_xy_m[K]), flight_time_s=(a.n_slots - 1 - K) * 1.0)
    b = baselines.hover(rest, np.array([250.0, 150.0]))
    mon = MonitorCore()
    mon.on_plan(fp_of(a, "A"))
    recs = []
    for s in states_of(a, "A")[:K + 1]:
        recs += mon.on_state(s)
    mon.on_plan(fp_of(b, "B", offset=(K + 1) * 1.0, parent="A"))
    for s in states_of(b, "B", first=K + 1):
        recs += mon.on_state(s)
    flown_q = np.vstack([a.q_xy_m[:K + 1], b.q_xy_m])
    flown_pa = np.concatenate([a.source_power_w[:K + 1], b.source_power_w])
    flown_pu = np.concatenate([a.jam_power_w[:K + 1], b.jam_power_w])
    s = metrics.SecrecyEvaluator(sc).secrecy_per_point(flown_q, flown_pa, flown_pu)
    assert recs[-1].slots_averaged == a.n_slots
    assert recs[-1].avg.secrecy_mean_bps_hz == pytest.approx(s.mean(), abs=1e-9)


def test_heat_grid_cells():
    sc = short_scenario()
    hg = HeatGrid.of(sc, 10.0)
    s = StateSample(0, 1.0, np.array([150.0, 50.0, 100.0]), 1.0, 0.01, "A")
    data, scale = hg.values(s)
    assert data.shape == (hg.width * hg.height,)
    assert np.all(data[~hg.inside] == -1)
    assert np.all((data[hg.inside] >= 0) & (data[hg.inside] <= 100))
    # the cell nearest the guard around Bob is beaten more often than far away: data varies
    assert data[hg.inside].max() > data[hg.inside].min()
    assert scale > 0
    # the grid covers the ellipse: origin below its lowest x and y
    assert hg.origin_xy_m[0] <= 150 - 450 and hg.width * 10.0 >= 900


def test_markers_have_every_item():
    sc = short_scenario()
    plan = baselines.straight(sc)
    arr = build_markers(sc, FlightPlan.of(plan), np.array([10.0, 100.0, 100.0]), jam_power_w=0.01)
    ns = {m.ns for m in arr.markers}
    assert {"ellipse", "guard_discs", "alice", "bob", "eve_candidates", "path", "uav"} <= ns
    assert all(m.header.frame_id == "map" for m in arr.markers)
    path = next(m for m in arr.markers if m.ns == "path")
    assert len(path.points) == plan.n_slots + 1
    ids = [(m.ns, m.id) for m in arr.markers]
    assert len(ids) == len(set(ids))
    # the path is built once per plan (markers go out at a fixed rate) and follows a new plan
    other = FlightPlan.of(baselines.hover(sc, np.array([150.0, 160.0])))
    for fp in (other, FlightPlan.of(plan), other):
        path = next(m for m in build_markers(sc, fp, None).markers if m.ns == "path")
        got = np.array([[pt.x, pt.y, pt.z] for pt in path.points])
        assert np.array_equal(got, np.vstack([fp.start_xyz_m[None], fp.waypoints_xyz_m]))


@pytest.mark.ros
def test_plan_message_round_trip():
    sc = short_scenario()
    plan = baselines.hover(sc, np.array([150.0, 160.0]))
    plan.metrics = metrics.evaluate_plan(plan, exact=False).to_dict()
    plan.extra.update({convert.PLAN_ID_KEY: "abc", convert.OFFSET_KEY: 12.0,
                       convert.PARENT_KEY: "zzz"})
    msg = convert.plan_to_msg(plan)
    assert len(msg.waypoints) == plan.n_slots and msg.plan_id == "abc"
    assert msg.start.x == sc.uav_start_m[0] and msg.waypoints[0].z == sc.altitude_m
    back = convert.plan_from_msg(msg)
    assert np.array_equal(back.q_xy_m, plan.q_xy_m)
    assert np.array_equal(back.jam_power_w, plan.jam_power_w)
    assert back.scenario == plan.scenario
    assert convert.flight_offset_of(back) == 12.0 and convert.parent_of(back) == "zzz"
    fp = convert.flight_plan_from_msg(msg)
    assert fp.first_flight_slot == 12 and fp.max_speed_mps == sc.max_speed_mps
    assert json.loads(msg.scenario_json)["slot_s"] == 1.0
    path = convert.path_msg(plan)
    assert len(path.poses) == plan.n_slots + 1 and path.header.frame_id == "map"


def test_planner_estimates_the_time_scale_from_state_stamps(core):
    import time as _time

    plan = accepted(core)
    pid = convert.plan_id_of(plan)
    now = _time.monotonic()
    # a burst of history received at once, stamped 0.1 s apart for 1 s slots: time scale 10
    for k in range(10):
        core.observe(UavObservation(k, k + 1.0, plan.q_xy_m[k], pid, False, False, now,
                                    stamp_s=1000.0 + 0.1 * k))
    assert core.flight_rate() == pytest.approx(10.0)
    assert core.uav_flying()
    # lead = rate * (2 * solve time + 1 s) flight seconds, in slots
    core.solve_wall_s["straight"] = 0.5
    assert core.auto_lead_slots("straight", 1.0) in (20, 21)  # ceil of 20 +- rounding
    core.observe(UavObservation(9, 10.0, plan.q_xy_m[9], pid, True, True, now, stamp_s=1001.0))
    assert not core.uav_flying() and core.flight_rate() == 1.0


def test_planner_refuses_a_state_outside_a_known_plan(core):
    """A hostile slot index must not reach continuation(), where a negative index into the
    flown plan would wrap around to its end."""
    plan = accepted(core)
    pid = convert.plan_id_of(plan)
    core.observe(UavObservation(10, 11.0, plan.q_xy_m[10], pid, False, False, 0.0))
    for slot in (plan.n_slots, 2 ** 32 - 1):
        with pytest.raises(MessageError, match="^slot: "):
            core.observe(UavObservation(slot, slot + 1.0, plan.q_xy_m[0], pid, False, False, 0.0))
    assert core.uav.slot == 10
    with pytest.raises(MessageError, match="^t_s: "):
        core.observe(UavObservation(12, 99.0, plan.q_xy_m[12], pid, False, False, 0.0))


def test_planner_reports_an_unsuccessful_solve(core, monkeypatch):
    """make_plan's honest `success` reaches the planner: an unsuccessful solver result is a
    SolveFailed with the solver's message, and nothing is accepted."""
    import dataclasses

    from uavjam_ros import solver

    def unsuccessful(sc, objective, **kw):  # a real result shape, from a feasible plan
        plan = baselines.straight(sc)
        plan.objective, plan.metrics = objective, {"objective_bps_hz": 0.0}
        return solver.SolveResult(plan=plan, fun=0.0, nit=3, success=False, converged=False,
                                  message="stopped on request after 3 iterations")

    monkeypatch.setattr(solver, "solve", unsuccessful)
    sc = core.scenario_for(values_for(core.base))
    with pytest.raises(SolveFailed,
                       match="^solver failed: stopped on request after 3 iterations$"):
        core.solve(SolveRequest(sc, "expected"))
    assert core.current is None and not core.store_path.exists()
    assert dataclasses.is_dataclass(solver.SolveResult)


# ---- settings dataclasses from the ParamSpec tables ------------------------------------------
def _settings_types():
    from uavjam_ros.nodes.bridge_core import BridgeSettings, bridge_specs
    from uavjam_ros.nodes.monitor_core import MonitorSettings, monitor_specs
    from uavjam_ros.nodes.planner_core import PlannerSettings
    from uavjam_ros.nodes.sim_core import SimSettings, sim_specs

    return [(PlannerSettings, planner_specs()), (SimSettings, sim_specs()),
            (MonitorSettings, monitor_specs()), (BridgeSettings, bridge_specs())]


@pytest.mark.parametrize("cls,specs", _settings_types(), ids=lambda x: getattr(x, "__name__", ""))
def test_settings_have_one_field_per_spec_row_and_are_frozen_and_checked(cls, specs):
    import dataclasses

    from uavjam_ros.errors import InputError

    assert [f.name for f in dataclasses.fields(cls)] == [s.name for s in specs]
    d = cls.from_params({})
    for s in specs:  # the table's defaults, double arrays as tuples
        want = tuple(s.default) if s.kind is list else s.default
        assert getattr(d, s.name) == want and type(getattr(d, s.name)) is type(want), s.name
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(d, specs[0].name, specs[0].default)
    # the first number row: one past its limit is refused with check_value's reason
    row = next(s for s in specs if s.kind in (int, float) and s.max is not None)
    bad = row.max + (1 if row.kind is int else abs(row.max) + 1.0)
    with pytest.raises(InputError) as e:
        d.replace({row.name: bad})
    assert str(e.value) == check_value(row, bad)
    ok = row.min if row.min is not None else row.max
    new = d.replace({row.name: ok, "not_a_parameter": 1})
    assert getattr(new, row.name) == ok and getattr(d, row.name) == row.default
    assert d.changed(new) == ({row.name} if ok != row.default else set())


# ---- the planner's worker: jobs, feedback, cancel --------------------------------------------
def test_planner_jobs_run_on_the_core_worker_with_feedback_and_cancel(tmp_path):
    from uavjam_ros.nodes.planner_core import PlanJob

    sc = short_scenario()
    core = PlannerCore(sc, tmp_path / "plan.json", log=lambda s: None, warn=lambda s: None)
    published: list = []
    core.start_worker(published.append, lambda: None)
    try:
        fb: list = []
        job = core.submit(PlanJob(False, values_for(sc, objective="known", max_iterations=3),
                                  fb.append))
        assert job.done.wait(300) and job.outcome.ok, job.outcome
        assert [convert.plan_id_of(p) for p in published] == [convert.plan_id_of(job.outcome.plan)]
        assert fb and all(getattr(i, "iteration", 0) >= 1 for i in fb)
        stored = read_plan(tmp_path / "plan.json")
        assert stored.extra["plan_id"] == convert.plan_id_of(published[0])
        # cancelled before its first iteration ends: fails, nothing published, the plan stays
        job2 = core.submit(PlanJob(False, values_for(sc, objective="expected"),
                                   cancelled=lambda: True))
        assert job2.done.wait(300) and not job2.outcome.ok and "cancelled" in job2.outcome.message
        assert len(published) == 1 and core.current is published[0]
        # from the current state without a UAV: refused with the reason, the plan stays
        job3 = core.submit(PlanJob(True, values_for(sc, objective="straight")))
        assert job3.done.wait(60) and not job3.outcome.ok
        assert "no UAV state" in job3.outcome.message
        assert core.diagnostic()[0] == 1 and len(published) == 1
    finally:
        core.stop_worker()
    assert not core._worker.is_alive()


# ---- the bridge's FlyPlan: refusals, status codes, feedback ----------------------------------
def _bridge(tmp_path, **kw):
    from test_mavlink_bridge import values

    from uavjam_ros.nodes.bridge_core import BridgeCore

    return BridgeCore(values(export_dir=str(tmp_path), url="tcp:127.0.0.1:9", **kw),
                      log=lambda s: None)


def test_fly_plan_goals_are_refused_with_the_reason(tmp_path):
    from test_mavlink_bridge import plan_with_id

    assert "fly_mode is none" in _bridge(tmp_path).refusal("")
    core = _bridge(tmp_path, fly_mode="offboard")
    assert core.refusal("") == "no plan received yet"
    for pid in ("a", "b"):
        res = core.handle_plan(plan_with_id(pid))
        assert res.success and "ready to fly (offboard, ~/fly_plan)" in res.message
    assert core.refusal("") is None and core.refusal("a") is None
    assert "not a plan this bridge received" in core.refusal("zz")
    assert convert.plan_id_of(core.ready_plan("")) == "b"  # empty: the latest
    assert convert.plan_id_of(core.ready_plan("a")) == "a" and core.active_mission is not None
    core.flying_id = "a"
    assert "flying plan a" in core.refusal("b")
    core.flying_id, core.flown_ids = None, {"a"}
    assert "already flown" in core.refusal("a") and core.refusal("b") is None


@pytest.mark.parametrize("code,message,status", [
    (0, "flight finished", "FINISHED"), (130, "interrupted", "CANCELLED"),
    (1, "link to tcp:127.0.0.1:9 lost: no message for 5 s", "LINK_LOST"),
    (1, "no heartbeat from tcp:127.0.0.1:9 within 5 s", "LINK_LOST"),
    (1, "arming refused: PreArm: GPS", "ABORTED_BY_VEHICLE")])
def test_flight_status_codes(tmp_path, code, message, status):
    from uavjam_ros.mavlink.flight import FlightResult
    from uavjam_ros.nodes import bridge_core

    assert bridge_core.flight_status(FlightResult(code, message, None, tmp_path)) == \
        getattr(bridge_core, status)


def test_fly_plan_feedback_per_slot_from_the_flight_samples(tmp_path, monkeypatch):
    """A fake flight sampled 0.01 s after each quarter slot: one feedback per slot that ended,
    with the progress figures of the sample that ended it."""
    from test_mavlink_bridge import plan_with_id

    from uavjam_ros.mavlink import flight
    from uavjam_ros.mavlink.telemetry import Telemetry
    from uavjam_ros.nodes import bridge_core

    plan = plan_with_id("fb")
    core = _bridge(tmp_path, fly_mode="offboard")
    assert core.handle_plan(plan).success
    core.ready_plan("fb")
    d = plan.slot_s
    sent: dict = {}

    def fake_fly(plan, mission, url, out, opts, progress=None, on_sample=None, stop=None,
                 link=None):
        q = np.vstack([plan.scenario.uav_start_m, plan.q_xy_m])
        for i in range(4 * plan.n_slots + 1):
            t = i * d / 4 + 0.01
            k = min(int(t // d), plan.n_slots - 1)
            xy = q[k] + (q[k + 1] - q[k]) * min((t - k * d) / d, 1.0)
            sent[t] = (0.001 * i, 0.5 + i, 1e-3 * i)
            on_sample(Telemetry(i, t, np.array([*xy, 100.0]), 0.0, float(plan.jam_power_w[k]),
                                float(plan.source_power_w[k]), k, lateness_s=sent[t][0],
                                error_m=sent[t][1], flown_secrecy_bps_hz=sent[t][2]))
        return flight.FlightResult(0, "flight finished", {"planned": {}, "flown": {}}, out)

    monkeypatch.setattr(flight, "fly", fake_fly)

    class Link:
        on_message = None
    fb: list = []
    res = core.fly_plan(plan, Link(), lambda pose, st, al: None, lambda: 0.0, None, fb.append)
    assert res.status == bridge_core.FINISHED and res.success
    assert [f.slot for f in fb] == list(range(plan.n_slots))
    for f in fb:  # the sample that ended slot n: the first at or after (n + 1) delta
        t = min(t for t in sent if t >= (f.slot + 1) * d - 1e-12)
        assert (f.lateness_s, f.horizontal_error_m, f.running_secrecy_bps_hz) == sent[t]


def test_bridge_worker_claims_flies_and_refuses_without_ros(tmp_path, monkeypatch):
    """The worker thread: a plan is exported; a goal claims it (a second goal and a new plan
    are refused meanwhile); the flight's result reaches the job; a crashing flight still
    ends the job and frees the bridge."""
    import threading

    from test_mavlink_bridge import plan_with_id

    from uavjam_ros.mavlink import flight
    from uavjam_ros.nodes import bridge_core

    core = _bridge(tmp_path, fly_mode="offboard")
    got: dict = {"status": [], "errors": []}
    gate = threading.Event()

    def fake_fly(plan, mission, url, out, opts, progress=None, on_sample=None, stop=None,
                 link=None):
        gate.wait(30)
        if convert.plan_id_of(plan) == "boom":
            raise OSError("disk full")
        return flight.FlightResult(0, "flight finished", None, out)

    monkeypatch.setattr(flight, "fly", fake_fly)
    monkeypatch.setattr(core, "new_link", lambda: type("L", (), {"on_message": None})())
    w = bridge_core.BridgeWorker(core, bridge_core.BridgeOutputs(
        got["status"].append, lambda xyz, yaw: None, lambda pose, st, al: None, lambda: None,
        warn=lambda s: None, error=got["errors"].append)).start()
    try:
        assert w.offer_plan(plan_with_id("w1")) is None
        deadline = time.monotonic() + 30
        while not got["status"] and time.monotonic() < deadline:
            time.sleep(0.02)
        assert got["status"][-1].success and got["status"][-1].plan_id == "w1"
        plan, why = w.claim("")
        assert why is None and convert.plan_id_of(plan) == "w1"
        assert w.claim("w1")[1].startswith("plan w1 refused: flying plan w1")
        refused = w.offer_plan(plan_with_id("w2"))
        assert refused is not None and not refused.success and "flying plan w1" in refused.message
        job = w.fly(bridge_core.FlyJob(plan))
        gate.set()
        assert job.done.wait(30) and job.result.status == bridge_core.FINISHED
        assert core.flying_id is None and "already flown" in w.claim("w1")[1]
        # a flight that raises: the job ends without a result, the bridge flies again
        assert w.offer_plan(plan_with_id("boom")) is None
        deadline = time.monotonic() + 30
        while core.refusal("boom") is not None and time.monotonic() < deadline:
            time.sleep(0.02)
        plan, why = w.claim("boom")
        assert why is None
        job = w.fly(bridge_core.FlyJob(plan))
        assert job.done.wait(30) and job.result is None and core.flying_id is None
        assert any("disk full" in e for e in got["errors"])
    finally:
        w.close()
