"""A flight's secrecy as flown, without ROS: the plan and UAV-state records of a flight
decoded from their message fields (any object with the uavjam_msgs field names: an rclpy
message, a rosbags one, a namespace of plain values), every field checked, and the
per-slot and flight-average secrecy of a stream of states (``MonitorCore``, MODEL.md's
flight averages via ``metrics.RunningSecrecy``).

The monitor node (nodes/monitor_node), the message boundary (nodes/convert) and the bag
reader (bag.py) use this one code, so a recorded flight scores as the monitor scored it.
"""
from __future__ import annotations

import json
import math
from collections import OrderedDict
from dataclasses import asdict, dataclass
from typing import Any, Sequence

import numpy as np

from . import objectives, prior
from .errors import MessageError
from .metrics import RunningSecrecy, SecrecyEvaluator, SlotFigures
from .planfile import (PLAN_ID_KEY, POS_TOL_M, Plan, PlanFileError, check_constraints,
                       plan_from_dict, plan_id_of)
from .prior import spec as prior_spec
from .scenario import Scenario


# ---- records of a flight, decoded and checked --------------------------------------------
#: Keys of ``Plan.extra`` that carry flight bookkeeping through the plan file.
OFFSET_KEY = "flight_offset_s"


PARENT_KEY = "parent_plan_id"


MAX_ID_CHARS = 128


MAX_SCENARIO_JSON_CHARS = 1_000_000


UINT32_MAX = 2 ** 32 - 1


def flight_offset_of(plan: Plan) -> float:
    return float(plan.extra.get(OFFSET_KEY, 0.0) or 0.0)


def parent_of(plan: Plan) -> str:
    return str(plan.extra.get(PARENT_KEY, "") or "")


def start_xy_of(plan: Plan) -> np.ndarray:
    """q0 of the plan: where the UAV is at the start of its slot 0."""
    return plan.scenario.q0_m


@dataclass
class FlightPlan:
    """What the simulator and the monitor need of a plan."""

    plan_id: str
    slot_s: float
    start_xyz_m: np.ndarray           # (3,)
    waypoints_xyz_m: np.ndarray       # (N, 3): q[n] at the end of slot n
    source_power_w: np.ndarray        # (N,)
    jam_power_w: np.ndarray           # (N,)
    max_speed_mps: float
    flight_offset_s: float = 0.0
    parent_plan_id: str = ""
    scenario: Scenario | None = None
    expected_bps_hz: float = float("nan")
    worst_bps_hz: float = float("nan")
    objective: str = ""

    @property
    def n_slots(self) -> int:
        return int(self.waypoints_xyz_m.shape[0])

    @property
    def first_flight_slot(self) -> int:
        """Flight slot index of this plan's slot 0."""
        return int(round(self.flight_offset_s / self.slot_s))

    @classmethod
    def of(cls, plan: Plan) -> "FlightPlan":
        return cls(plan_id=plan_id_of(plan), slot_s=plan.slot_s,
                   start_xyz_m=np.array([*start_xy_of(plan), plan.scenario.altitude_m]),
                   waypoints_xyz_m=plan.q_xyz_m,
                   source_power_w=np.asarray(plan.source_power_w, float),
                   jam_power_w=np.asarray(plan.jam_power_w, float),
                   max_speed_mps=plan.scenario.max_speed_mps,
                   flight_offset_s=flight_offset_of(plan),
                   parent_plan_id=parent_of(plan), scenario=plan.scenario,
                   expected_bps_hz=_metric(plan, "expected_bps_hz"),
                   worst_bps_hz=_metric(plan, "worst_bps_hz"), objective=plan.objective)


@dataclass
class StateSample:
    """One uavjam_msgs/UavState, as plain numbers (the only UavState type of the suite)."""

    slot: int
    t_s: float
    xyz_m: np.ndarray
    source_power_w: float
    jam_power_w: float
    plan_id: str
    finished: bool = False
    holding: bool = False
    wall_s: float = 0.0               # receipt (or, in sim_uav, slot-end) time, monotonic
    stamp_s: float | None = None      # the publisher's header stamp (ROS time)

    @property
    def xy_m(self) -> np.ndarray:
        return self.xyz_m[:2]


def _number(field: str, v: Any, lo: float = -math.inf, hi: float = math.inf) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise MessageError(field, f"not a number ({v!r})") from None
    if not math.isfinite(x):
        raise MessageError(field, f"not a finite number ({x})")
    if not lo <= x <= hi:
        raise MessageError(field, f"{x:g} outside [{lo:g}, {hi:g}]")
    return x


def _array(field: str, v: Sequence[Any], n: int, lo: float = -math.inf) -> np.ndarray:
    a = np.asarray(v, float)
    if a.shape != (n,):
        raise MessageError(field, f"has {a.size} entries, expected {n}")
    bad = np.flatnonzero(~np.isfinite(a) | (a < lo))
    if bad.size:
        raise MessageError(f"{field}[{bad[0]}]", f"{a[bad[0]]} is not a finite number >= {lo:g}")
    return a


def _points(field: str, pts: Sequence[Any]) -> np.ndarray:
    a = np.array([(p.x, p.y, p.z) for p in pts], float).reshape(-1, 3)
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        i, j = bad[0]
        raise MessageError(f"{field}[{i}].{'xyz'[j]}", f"not a finite number ({a[i, j]})")
    return a


def _point(field: str, p: Any) -> np.ndarray:
    a = np.array([p.x, p.y, p.z], float)
    for j in np.flatnonzero(~np.isfinite(a))[:1]:
        raise MessageError(f"{field}.{'xyz'[j]}", f"not a finite number ({a[j]})")
    return a


def _ident(field: str, v: Any, required: bool = True) -> str:
    if not isinstance(v, str):
        raise MessageError(field, "not a string")
    if required and not v:
        raise MessageError(field, "empty")
    if len(v) > MAX_ID_CHARS or not v.isprintable():
        raise MessageError(field, f"not an id (longer than {MAX_ID_CHARS} or unprintable)")
    return v


def check_state_in_plan(s: StateSample, fp: FlightPlan) -> None:
    """A flying state's slot and time must lie in its plan (MessageError otherwise)."""
    first = fp.first_flight_slot
    if not first <= s.slot < first + fp.n_slots:
        raise MessageError("slot", f"{s.slot} is outside plan {fp.plan_id}'s flight slots "
                           f"{first}..{first + fp.n_slots - 1}")
    t = (s.slot + 1) * fp.slot_s
    if abs(s.t_s - t) > 1e-6 * max(1.0, t):
        raise MessageError("t_s", f"{s.t_s:g} s is not the end of flight slot {s.slot} ({t:g} s)")


def _metric(plan: Plan, key: str) -> float:
    v = (plan.metrics or {}).get(key)
    return float(v) if isinstance(v, (int, float)) else float("nan")


def plan_from_msg(msg: Any) -> Plan:
    """The one Plan decoder: every field checked (MessageError naming the field)."""
    pid = _ident("plan_id", msg.plan_id)
    if msg.objective not in objectives.ALL:  # the Plan message's OBJECTIVE_* values
        raise MessageError("objective",
                           f"{msg.objective!r} is not one of the Plan.OBJECTIVE_* values")
    text = msg.scenario_json
    if not isinstance(text, str) or not text or len(text) > MAX_SCENARIO_JSON_CHARS:
        raise MessageError("scenario_json", "must be a scenario as JSON of "
                           f"1..{MAX_SCENARIO_JSON_CHARS} "
                           "characters")
    try:
        scenario = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as e:
        why = getattr(e, "msg", "nested too deeply")
        raise MessageError("scenario_json", f"not valid JSON ({why})") from None
    if not isinstance(scenario, dict):
        raise MessageError("scenario_json", "not a JSON object")
    slot_s = _number("slot_s", msg.slot_s, 1e-9, 1e6)
    wp = _points("waypoints", msg.waypoints)
    n = wp.shape[0]
    if n == 0:
        raise MessageError("waypoints", "empty")
    t = _array("t_s", msg.t_s, n)
    if np.max(np.abs(t - slot_s * np.arange(1, n + 1))) > 1e-6 * slot_s * n:
        raise MessageError("t_s", "not the slot end times (n + 1) * slot_s")
    pa = _array("source_power_w", msg.source_power_w, n, 0.0)
    pu = _array("jam_power_w", msg.jam_power_w, n, 0.0)
    start = _point("start", msg.start)
    offset = _number("flight_offset_s", msg.flight_offset_s, 0.0, (UINT32_MAX - n) * slot_s)
    if abs(offset / slot_s - round(offset / slot_s)) > 1e-6:
        raise MessageError("flight_offset_s", f"{offset:g} s is not a whole number of slots")
    parent = _ident("parent_plan_id", msg.parent_plan_id, required=offset > 0)
    m = {}
    for k in ("expected_bps_hz", "worst_bps_hz", "objective_bps_hz", "cvar_bps_hz", "coverage"):
        v = float(getattr(msg, k, math.nan))
        if math.isinf(v):
            raise MessageError(k, f"not a finite number ({v})")
        if math.isfinite(v):  # NaN: not given
            m[k] = v
    d = {"schema": "uavjam.plan/1", "scenario": scenario,
         "objective": _ident("objective", msg.objective), "slot_s": slot_s,
         "slots": {"t_s": t.tolist(), "x_m": wp[:, 0].tolist(), "y_m": wp[:, 1].tolist(),
                   "z_m": wp[:, 2].tolist(), "source_power_w": pa.tolist(),
                   "jam_power_w": pu.tolist()},
         "metrics": m, "converged": bool(msg.converged), "iterations": int(msg.iterations),
         "solve_s": _number("solve_s", msg.solve_s, 0.0),
         PLAN_ID_KEY: pid, OFFSET_KEY: offset, PARENT_KEY: parent}
    try:
        plan = plan_from_dict(d, "plan message")
    except PlanFileError as e:
        raise MessageError("scenario_json" if "scenario" in str(e) else "plan", str(e)) from None
    sc = plan.scenario
    for k, own in (("alpha", sc.alpha), ("s_min", sc.s_min), ("prior", prior_spec(sc))):
        v = getattr(msg, k, own)  # absent in a bag recorded before the field existed
        if v != own:
            raise MessageError(k, f"{v!r} is not scenario_json's {own!r}")
    q0 = np.array([*plan.scenario.q0_m, plan.scenario.altitude_m])
    if np.max(np.abs(start - q0)) > POS_TOL_M:
        raise MessageError("start", f"({start[0]:g}, {start[1]:g}, {start[2]:g}) is not the "
                           "scenario's uav_start_m at its altitude")
    rep = check_constraints(plan.scenario, plan.q_xy_m, plan.source_power_w, plan.jam_power_w)
    if not rep.ok:
        raise MessageError("waypoints", f"plan violates constraints: {rep}")
    return plan


def flight_plan_from_msg(msg: Any) -> FlightPlan:
    """The simulator's and the monitor's view of a Plan message (checked by plan_from_msg)."""
    return FlightPlan.of(plan_from_msg(msg))


def state_from_msg(msg: Any, wall_s: float = 0.0) -> StateSample:
    """The one UavState decoder: every field checked (MessageError naming the field)."""
    xyz = _point("position", msg.position)
    return StateSample(slot=int(msg.slot), t_s=_number("t_s", msg.t_s, 0.0), xyz_m=xyz,
                       source_power_w=_number("source_power_w", msg.source_power_w, 0.0),
                       jam_power_w=_number("jam_power_w", msg.jam_power_w, 0.0),
                       plan_id=_ident("plan_id", msg.plan_id, required=False),
                       finished=bool(msg.finished), holding=bool(msg.holding), wall_s=wall_s,
                       stamp_s=stamp_to_s(msg.header.stamp))


def stamp_to_s(stamp: Any) -> float:
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)



# ---- the secrecy as flown ----------------------------------------------------------------------
#: Scenario fields that change the secrecy figures of a UAV state (not the timing).
PHYSICS_KEYS = ("alice_m", "bob_m", "eve_candidates_m", "altitude_m", "beta0_db",
                "path_loss_exponent", "ellipse_a_m", "guard_bob_m", "guard_alice_m",
                "eval_grid_spacing_m")


@dataclass
class StatusRecord:
    """Every field of SecrecyStatus (and what the demo logs): this slot's figures and the
    flight averages, each a ``metrics.SlotFigures``; the risk levels and the prior they are
    taken at (the plan's scenario)."""

    slot: int
    t_s: float
    uav_position: list[float]
    source_power_w: float
    jam_power_w: float
    now: SlotFigures
    avg: SlotFigures
    eve_candidates: list[list[float]]
    plan_id: str
    alpha: float = 0.5
    s_min: float = 0.05
    prior: str = "uniform"
    finished: bool = False
    slots_averaged: int = 0
    filled_from_plan: int = 0

    def to_dict(self) -> dict[str, Any]:
        """Flat, with SecrecyStatus's field names: `now`'s as they are, `avg`'s as avg_*."""
        d = {k: v for k, v in asdict(self).items() if k not in ("now", "avg")}
        for prefix, fig in (("", self.now), ("avg_", self.avg)):
            for k, v in asdict(fig).items():
                d[prefix + k] = [float(x) for x in v] if isinstance(v, np.ndarray) else float(v)
        return d


def physics_key(sc: Scenario) -> str:
    d = sc.to_dict()
    return json.dumps({k: d[k] for k in PHYSICS_KEYS}, sort_keys=True)


class MonitorCore:
    """Per-slot and flight-average secrecy for a stream of UAV states."""

    MAX_PENDING = 100_000
    MAX_PLANS = 64

    def __init__(self, points_xy_m: np.ndarray | None = None) -> None:
        self.points_override = points_xy_m
        self.plans: OrderedDict[str, FlightPlan] = OrderedDict()
        self.pending_rejected: list[MessageError] = []
        self.latest_plan: FlightPlan | None = None
        self.scenario: Scenario | None = None
        self.evaluator: SecrecyEvaluator | None = None
        self.running: RunningSecrecy | None = None
        self._key = ""
        self.flight_ids: set[str] = set()
        self.last_slot = -1
        self.pending: list[StateSample] = []
        self.filled = 0
        self.last_record: StatusRecord | None = None
        self.last_sample: StateSample | None = None
        self.updates = 0

    # ---- plans ----------------------------------------------------------------------------
    def on_plan(self, fp: FlightPlan) -> list[StatusRecord]:
        if fp.scenario is None:
            raise MessageError("scenario_json", f"plan {fp.plan_id} has none")
        self.plans[fp.plan_id] = fp
        self.plans.move_to_end(fp.plan_id)
        while len(self.plans) > self.MAX_PLANS:
            self.plans.popitem(last=False)
        self.latest_plan = fp
        key = physics_key(fp.scenario)
        if key != self._key:
            self.scenario = fp.scenario
            self.evaluator = SecrecyEvaluator(fp.scenario, self.points_override)
            self.running = RunningSecrecy(self.evaluator)
            self._key = key
            self.flight_ids.clear()
            self.last_slot = -1
        else:  # same physics: the per-point sums stay; the prior and the levels may change
            self.scenario = fp.scenario
            assert self.evaluator is not None
            self.evaluator.adopt(fp.scenario)
        pending, self.pending = self.pending, []
        out: list[StatusRecord] = []
        for s in pending:
            try:
                out += self.on_state(s)
            except MessageError as e:  # the node reports these (one line each)
                self.pending_rejected.append(e)
        return out

    # ---- states ---------------------------------------------------------------------------
    def _new_flight(self, s: StateSample) -> bool:
        if self.last_slot < 0 or s.slot < self.last_slot:
            return True
        fp = self.plans[s.plan_id]
        return s.plan_id not in self.flight_ids and fp.parent_plan_id not in self.flight_ids

    def on_state(self, s: StateSample) -> list[StatusRecord]:
        """Records for a state (none for holding/duplicate states, or before its plan);
        MessageError for a state outside its plan's slots."""
        if s.holding or not s.plan_id:
            return []
        if s.plan_id not in self.plans or self.running is None:
            if len(self.pending) >= self.MAX_PENDING:
                raise MessageError("plan_id", f"{s.plan_id!r} is no known plan, and "
                                   f"{self.MAX_PENDING} states already wait for theirs")
            self.pending.append(s)
            return []
        check_state_in_plan(s, self.plans[s.plan_id])
        if s.slot == self.last_slot and s.plan_id in self.flight_ids:
            return []  # a repeat of a state already counted
        assert self.running is not None and self.evaluator is not None
        if self._new_flight(s):
            self.running.reset()
            self.flight_ids = set()
            self.last_slot = self.plans[s.plan_id].first_flight_slot - 1
            self.filled = 0
        self.flight_ids.add(s.plan_id)
        out = []
        # slots the monitor missed: take them from the plan being flown (counted in `filled`)
        fp = self.plans[s.plan_id]
        first = fp.first_flight_slot
        for k in range(max(self.last_slot + 1, first), s.slot):  # within the plan: bounded
            j = k - first
            self.running.add(fp.waypoints_xyz_m[j, :2], fp.source_power_w[j], fp.jam_power_w[j])
            self.filled += 1
        out.append(self._record(s))
        self.last_slot = s.slot
        return out

    def _record(self, s: StateSample) -> StatusRecord:
        assert self.running is not None and self.evaluator is not None
        fig, avg = self.running.add(s.xyz_m[:2], s.source_power_w, s.jam_power_w)
        self.updates += 1
        cand = [[float(c[0]), float(c[1]), 0.0] for c in self.evaluator.candidates_xy_m]
        sc = self.evaluator.sc
        rec = StatusRecord(
            slot=s.slot, t_s=s.t_s, uav_position=[float(x) for x in s.xyz_m],
            source_power_w=float(s.source_power_w), jam_power_w=float(s.jam_power_w),
            now=fig, avg=avg, eve_candidates=cand, plan_id=s.plan_id, alpha=sc.alpha,
            s_min=sc.s_min, prior=prior.spec(sc), finished=s.finished,
            slots_averaged=self.running.n, filled_from_plan=self.filled)
        self.last_record, self.last_sample = rec, s
        return rec
