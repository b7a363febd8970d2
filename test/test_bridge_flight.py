"""The flying mavlink_bridge without ROS (issue 10, item 3): telemetry on the slot clock ->
one UavState per slot and Alice's power (bridge_core.FlownStates), and the fly_mode settings.

The expected states are computed here by brute force from the samples fed in (a track that
is linear in time, so the position at a slot's end is known in closed form; the jamming in
force at mid-slot by scanning the samples), not with report.flown_at."""
from __future__ import annotations

import math
import os

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import pytest

from uavjam_ros.mavlink.telemetry import Telemetry
from uavjam_ros.nodes import convert
from uavjam_ros.nodes.bridge_core import BridgeCore, FlownStates, check_values, idle_state

from test_mavlink_bridge import plan_with_id, values


def _track(t: float) -> np.ndarray:
    return np.array([1.0 + 3.0 * t, -2.0 * t + 5.0, 30.0 + 0.01 * t])


def _samples(plan, rng, t_end: float, jam_levels: list[float]) -> list[Telemetry]:
    """Irregular samples (40..160 ms apart) from t = 0.013 s; the jamming output switches
    to a new level every ~0.37 s (not on slot edges), NaN before the first SERVO_OUTPUT_RAW."""
    out, t, i = [], 0.013, 0
    while t <= t_end:
        jam = math.nan if t < 0.2 else jam_levels[int(t / 0.37) % len(jam_levels)]
        k = min(int(t // plan.slot_s), plan.n_slots - 1)
        out.append(Telemetry(i, t, _track(t), 0.0, jam, float(plan.source_power_w[k])))
        t += float(rng.uniform(0.04, 0.16))
        i += 1
    return out


def _expected_jam(samples: list[Telemetry], mid: float) -> float:
    last = None
    for s in samples:
        if s.t_s <= mid:
            last = s
    j = (last or samples[0]).jam_power_w
    return 0.0 if math.isnan(j) else j


def test_states_per_slot_on_the_slot_clock():
    plan = plan_with_id("fs1")
    plan.source_power_w = np.linspace(0.5, 1.5, plan.n_slots)  # every slot its own Alice power
    rng = np.random.default_rng(7)
    T = plan.n_slots * plan.slot_s
    levels = [0.0, 2.5e-5, 1e-3, 0.04]
    samples = _samples(plan, rng, T + 0.3, levels)
    fs = FlownStates(plan)
    # before the slot clock: positions only, no states, no Alice power; holding as sim_uav
    pre = Telemetry(0, None, np.array([0.0, 0.0, 10.0]), 0.0, math.nan, 0.0)
    assert fs.on_sample(pre, 1.0) == ([], [])
    h = fs.holding(1.0)
    assert h.holding and not h.finished and h.plan_id == "" and np.allclose(h.xyz_m, [0, 0, 10])

    got, alice, when, alice_when = [], [], {}, {}
    for s in samples:
        st, al = fs.on_sample(s, s.t_s)
        for x in st:
            when[x.slot] = s.t_s
        for p in al:
            alice_when[len(alice)] = s.t_s
            alice.append(p)
        got += st
    st, al = fs.finish(True, 999.0)
    got += st
    alice += al
    assert [s.slot for s in got] == list(range(plan.n_slots))
    for s in got:
        te = (s.slot + 1) * plan.slot_s
        assert s.t_s == pytest.approx(te, abs=1e-12) and not s.holding
        assert np.allclose(s.xyz_m, _track(te), atol=1e-9)  # linear track: exact interpolation
        assert s.jam_power_w == _expected_jam(samples, te - 0.5 * plan.slot_s)
        assert s.source_power_w == plan.source_power_w[s.slot]
        assert s.plan_id == "fs1" and s.finished == (s.slot == plan.n_slots - 1)
        # published with the first sample that reached the slot's end, not later
        first = next(x.t_s for x in samples if x.t_s >= te - 1e-12)
        assert when.get(s.slot, first) == first
    # Alice: the schedule, each value with the first sample of its slot, then 0 after T
    assert alice == [*plan.source_power_w, 0.0]
    for k in range(plan.n_slots):
        assert alice_when[k] == next(x.t_s for x in samples if x.t_s >= k * plan.slot_s)
    # after the flight: holding in the last slot's state
    h = fs.holding(1000.0)
    assert h.holding and h.finished and h.slot == plan.n_slots - 1 and h.plan_id == "fs1"
    # every state decodes through the one UavState checker for its plan
    fp = convert.FlightPlan.of(plan)
    for s in got:
        convert.check_state_in_plan(s, fp)


def test_an_aborted_flight_scores_no_more_slots_and_alice_goes_off():
    plan = plan_with_id("fs2")
    rng = np.random.default_rng(3)
    samples = _samples(plan, rng, 10.2, [1e-3])
    fs = FlownStates(plan)
    got, alice = [], []
    for s in samples:
        st, al = fs.on_sample(s, 0.0)
        got += st
        alice += al
    n = len(got)
    assert n == int(samples[-1].t_s / plan.slot_s)  # every slot that ended, no more
    st, al = fs.finish(False, 0.0)
    assert st == [] and al == [0.0]
    assert alice == list(plan.source_power_w[:len(alice)])
    assert len(alice) == math.floor(samples[-1].t_s / plan.slot_s) + 1
    assert fs.finish(False, 0.0) == ([], [])  # once
    assert not fs.holding(0.0).finished


def test_a_finished_flight_whose_rows_stop_short_of_T_holds_the_last_position():
    plan = plan_with_id("fs3")
    T = plan.n_slots * plan.slot_s
    fs = FlownStates(plan)
    last_t = T - 0.2  # the stream ended 0.2 s early (the last slot has not ended on the clock)
    for t in np.arange(0.05, last_t + 1e-9, 0.1):
        fs.on_sample(Telemetry(0, float(t), _track(float(t)), 0.0, 0.0, 1.0), 0.0)
    assert fs.next_slot == plan.n_slots - 1
    st, _ = fs.finish(True, 0.0)
    assert [s.slot for s in st] == [plan.n_slots - 1] and st[0].finished
    assert np.allclose(st[0].xyz_m, _track(np.arange(0.05, last_t + 1e-9, 0.1)[-1]))


def test_idle_state_is_a_holding_state_without_plan():
    s = idle_state(np.array([1.0, 2.0, 3.0]), 5.0)
    assert s.holding and s.plan_id == "" and s.slot == 0 and s.jam_power_w == 0.0


@pytest.mark.parametrize("kw, word", [
    (dict(fly_mode="offboard"), "needs url"),
    (dict(fly_mode="mission", url="tcp:127.0.0.1:5760", relay_position=True), "relay_position"),
    (dict(fly_mode="offboard", url="tcp:127.0.0.1:5760", end_action="loiter"), "rtl or land"),
])
def test_fly_mode_settings_are_checked(kw, word):
    why = check_values(values(**kw))
    assert why is not None and word in why


def test_fly_mode_exports_and_leaves_the_upload_to_the_flight(tmp_path):
    core = BridgeCore(values(export_dir=str(tmp_path), url="tcp:127.0.0.1:9", fly_mode="offboard"),
                      log=lambda s: None)
    assert check_values(core.values) is None
    res = core.handle_plan(plan_with_id("fm"),
                           link_for=lambda: pytest.fail("no upload when flying"))
    assert res.success and "ready to fly (offboard, ~/fly_plan)" in res.message
    assert len(res.exported_files) == 3
    opts = core.flight_options()
    assert opts.mode == "offboard" and opts.end_action == "rtl"
    assert core.flight_out_dir("fm") == tmp_path / "flight_fm"


def test_between_flights_the_core_holds_at_2_hz_where_the_autopilot_is():
    core = BridgeCore(values(url="tcp:127.0.0.1:9", fly_mode="offboard"), log=lambda s: None)
    assert core.hold_states(0.0) == []  # no position yet
    core.last_position_xyz_m = np.array([4.0, 5.0, 0.1])
    first = core.hold_states(10.0)
    assert len(first) == 1 and first[0].holding and np.allclose(first[0].xyz_m, [4, 5, 0.1])
    assert core.hold_states(10.3) == [] and len(core.hold_states(10.5)) == 1
    core.flying_id = "busy"  # the flight publishes its own states
    assert core.hold_states(20.0) == []


def test_diagnostics_say_which_plan_is_flying():
    core = BridgeCore(values(url="tcp:127.0.0.1:9", fly_mode="offboard"), log=lambda s: None)
    assert core.diagnostic(0.0)[0] == 1  # no heartbeat yet
    core.flown, core.flying_id = FlownStates(plan_with_id("air")), "air"
    level, msg, kv = core.diagnostic(0.0)
    assert level == 0 and msg == "flying plan air: 0/600 slots" and kv["flying"] == "air"
