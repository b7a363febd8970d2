"""The message boundary: topic names, QoS, diagnostics names and keys, plan ids, and the one
encoder/decoder (with validation) for each message the nodes exchange.

Every number a node takes from a message passes through here: ``plan_from_msg`` and
``state_from_msg`` check every field (finite numbers, array lengths, index ranges, ids) and
raise ``MessageError`` naming the field, so a node drops a bad message with one line.

The messages carry exactly the plan file's numbers (float64 everywhere), so a node that
receives a plan computes with the same values the planner wrote to disk. ``uavjam_msgs`` and
``rclpy`` are imported lazily: the pure parts here work without ROS.
"""
from __future__ import annotations

import functools
import hashlib
import json
import math
import time
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from ..errors import MessageError, PlanFileError
from ..planfile import (PLAN_ID_KEY, POS_TOL_M, Plan, check_constraints, plan_from_dict,
                        plan_id_of)
from ..prior import spec as prior_spec
from ..scenario import Scenario

__all__ = ["PLAN_ID_KEY", "plan_id_of"]  # re-exported: the one plan id

FRAME_ID = "map"

# Topic names, relative: a stack started in a namespace (``__ns:=/uav1``) talks among itself
# on /uav1/uavjam/plan ..., and one in the root namespace on /uavjam/plan. /diagnostics stays
# absolute, as every aggregator expects it.
PLAN_TOPIC = "uavjam/plan"
PATH_TOPIC = "uavjam/path"
POSE_TOPIC = "uav/pose"
STATE_TOPIC = "uav/state"
SECRECY_TOPIC = "uavjam/secrecy"
MARKERS_TOPIC = "uavjam/markers"
HEATMAP_TOPIC = "uavjam/secrecy_map"
UPLOAD_STATUS_TOPIC = "uavjam/upload_status"
#: Alice's scheduled transmit power P_a[n], std_msgs/Float64 in W, published by the flying
#: mavlink_bridge at the start of every slot on the slot clock (then 0.0 once the flight has
#: ended or stopped), with state_qos(): a ground transmitter follows the latest value.
ALICE_POWER_TOPIC = "alice/source_power"
DIAGNOSTICS_TOPIC = "/diagnostics"


def topic_in(namespace: str, topic: str) -> str:
    """The absolute name of a relative topic of a stack in `namespace` ("" : the root)."""
    if topic.startswith("/"):
        return topic
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return f"{ns}/{topic}"

#: Keys of ``Plan.extra`` that carry flight bookkeeping through the plan file.
OFFSET_KEY = "flight_offset_s"
PARENT_KEY = "parent_plan_id"

#: Subscription depth of the monitor's /uav/state: a burst of this many states (a late join,
#: a fast time scale) is kept whole in the reader until the monitor takes it.
BURST_DEPTH = 50_000
MAX_ID_CHARS = 128
MAX_SCENARIO_JSON_CHARS = 1_000_000
UINT32_MAX = 2 ** 32 - 1


# ---- diagnostics (named "<node>: <task>" as diagnostic_updater names them) -------------------
class Diag:
    """Status names' tasks and the key-value keys other programs read."""

    PLANNER_TASK = "planning"
    SIM_TASK = "flight"
    MONITOR_TASK = "secrecy"
    BRIDGE_TASK = "mission upload"
    SOLVING = "solving"
    PROGRESS = "progress_"          # prefix of the solver's progress keys
    LAST_SOLVE = "last_solve"       # "ok" or "failed"
    LAST_SOLVE_MESSAGE = "last_solve_message"
    STORE_FALLBACK = "stored_plan_fallback"
    REJECTED = "rejected_messages"  # messages dropped by validation, since start
    LAST_REJECTED = "last_rejected"
    UPDATES = "updates"
    FILLED = "slots_filled_from_plan"


def diagnostic_name(node_name: str, task: str) -> str:
    return f"{node_name}: {task}"


# ---- QoS -------------------------------------------------------------------------------------
def latched_qos() -> Any:
    """Reliable, transient-local, depth 1 (REP-2003 "map" QoS): late joiners get the plan."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def state_qos(depth: int = 5000) -> Any:
    """Reliable, transient-local, deep: /uav/state and /uavjam/secrecy.

    A subscriber that joins after the flight began (a monitor started late or restarted,
    the demo's table) still receives every slot of it, and the monitor's flight averages
    stay exact. A volatile subscriber is compatible and gets only what comes after it.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


# ---- plan bookkeeping ------------------------------------------------------------------------
def new_plan_id(plan: Plan, salt: str | None = None) -> str:
    """Hash of the plan's content and its creation (so each accepted plan has its own id)."""
    d = plan.to_dict()
    d.pop(PLAN_ID_KEY, None)
    d.pop("solve_s", None)
    text = json.dumps(d, sort_keys=True, allow_nan=True)
    salt = f"{time.time_ns()}" if salt is None else salt
    return hashlib.sha256((text + "|" + salt).encode()).hexdigest()[:16]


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
                   waypoints_xyz_m=plan.q_xyz_m, source_power_w=np.asarray(plan.source_power_w, float),
                   jam_power_w=np.asarray(plan.jam_power_w, float),
                   max_speed_mps=plan.scenario.max_speed_mps, flight_offset_s=flight_offset_of(plan),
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


# ---- validation ------------------------------------------------------------------------------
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


# ---- messages --------------------------------------------------------------------------------
def point(x: float, y: float, z: float = 0.0) -> Any:
    from geometry_msgs.msg import Point

    return Point(x=float(x), y=float(y), z=float(z))


def header(stamp: Any = None, frame_id: str = FRAME_ID) -> Any:
    from std_msgs.msg import Header

    h = Header(frame_id=frame_id)
    if stamp is not None:
        h.stamp = stamp
    return h


def _metric(plan: Plan, key: str) -> float:
    v = (plan.metrics or {}).get(key)
    return float(v) if isinstance(v, (int, float)) else float("nan")


def plan_to_msg(plan: Plan, stamp: Any = None) -> Any:
    """uavjam_msgs/Plan of an accepted plan (its ``extra`` holds plan_id and the offset)."""
    from uavjam_msgs.msg import Plan as PlanMsg

    msg = PlanMsg()
    msg.header = header(stamp)
    msg.objective = plan.objective
    msg.slot_s = float(plan.slot_s)
    z = float(plan.scenario.altitude_m)
    msg.waypoints = [point(x, y, z) for x, y in plan.q_xy_m]
    msg.t_s = [float(t) for t in plan.t_s]
    msg.source_power_w = [float(p) for p in plan.source_power_w]
    msg.jam_power_w = [float(p) for p in plan.jam_power_w]
    msg.expected_bps_hz = _metric(plan, "expected_bps_hz")
    msg.worst_bps_hz = _metric(plan, "worst_bps_hz")
    msg.objective_bps_hz = _metric(plan, "objective_bps_hz")
    msg.cvar_bps_hz, msg.coverage = _metric(plan, "cvar_bps_hz"), _metric(plan, "coverage")
    msg.alpha, msg.s_min = float(plan.scenario.alpha), float(plan.scenario.s_min)
    msg.prior = prior_spec(plan.scenario)
    msg.converged = bool(plan.converged)
    msg.iterations = max(0, int(plan.iterations))
    msg.solve_s = float(plan.solve_s)
    q0 = start_xy_of(plan)
    msg.start = point(q0[0], q0[1], z)
    msg.plan_id = plan_id_of(plan)
    msg.scenario_json = json.dumps(plan.scenario.to_dict(), sort_keys=True)
    msg.flight_offset_s = flight_offset_of(plan)
    msg.parent_plan_id = parent_of(plan)
    return msg


@functools.lru_cache(maxsize=1)
def msg_objectives() -> tuple[str, ...]:
    """The values of Plan.objective, from the message's OBJECTIVE_* constants."""
    from uavjam_msgs.msg import Plan as PlanMsg

    # rosidl puts the constants on the message's metaclass
    return tuple(getattr(PlanMsg, k) for k in dir(type(PlanMsg)) if k.startswith("OBJECTIVE_"))


def plan_from_msg(msg: Any) -> Plan:
    """The one Plan decoder: every field checked (MessageError naming the field)."""
    pid = _ident("plan_id", msg.plan_id)
    if msg.objective not in msg_objectives():
        raise MessageError("objective", f"{msg.objective!r} is not one of the Plan.OBJECTIVE_* values")
    text = msg.scenario_json
    if not isinstance(text, str) or not text or len(text) > MAX_SCENARIO_JSON_CHARS:
        raise MessageError("scenario_json", f"must be a scenario as JSON of 1..{MAX_SCENARIO_JSON_CHARS} "
                           "characters")
    try:
        scenario = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as e:
        raise MessageError("scenario_json", f"not valid JSON ({getattr(e, 'msg', 'nested too deeply')})") from None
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


def state_to_msg(s: StateSample, stamp: Any = None) -> Any:
    from uavjam_msgs.msg import UavState

    st = UavState()
    st.header = header(stamp)
    st.slot, st.t_s = int(s.slot), float(s.t_s)
    st.position = point(*s.xyz_m)
    st.source_power_w, st.jam_power_w = float(s.source_power_w), float(s.jam_power_w)
    st.plan_id, st.finished, st.holding = s.plan_id, bool(s.finished), bool(s.holding)
    return st


def path_msg(plan: Plan | FlightPlan, stamp: Any = None) -> Any:
    """nav_msgs/Path: q0 then q[0..N-1]; each pose stamped with the publish time."""
    from geometry_msgs.msg import Pose, PoseStamped, Quaternion
    from nav_msgs.msg import Path

    fp = plan if isinstance(plan, FlightPlan) else FlightPlan.of(plan)
    path = Path()
    path.header = header(stamp)
    for xyz in np.vstack([fp.start_xyz_m[None, :], fp.waypoints_xyz_m]):
        ps = PoseStamped()
        ps.header = header(stamp)
        ps.pose = Pose(position=point(*xyz), orientation=Quaternion(w=1.0))
        path.poses.append(ps)
    return path


def pose_msg(xyz: np.ndarray, stamp: Any = None, yaw_rad: float = 0.0) -> Any:
    from geometry_msgs.msg import Pose, PoseStamped, Quaternion

    ps = PoseStamped()
    ps.header = header(stamp)
    half = 0.5 * yaw_rad
    ps.pose = Pose(position=point(*xyz), orientation=Quaternion(z=float(np.sin(half)),
                                                                w=float(np.cos(half))))
    return ps


def stamp_to_s(stamp: Any) -> float:
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)
