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
import time
from typing import Any

import numpy as np

# The decoders and the flight records are library code (flown.py, used by bag.py too);
# re-exported here, the message boundary of the nodes.
from ..flown import (MAX_ID_CHARS, MAX_SCENARIO_JSON_CHARS, OFFSET_KEY, PARENT_KEY, UINT32_MAX,
                     FlightPlan, MessageError, StateSample, _metric, check_state_in_plan,
                     flight_offset_of, flight_plan_from_msg, parent_of, plan_from_msg,
                     start_xy_of, state_from_msg, stamp_to_s)
from ..planfile import PLAN_ID_KEY, Plan, plan_id_of
from ..prior import spec as prior_spec

__all__ = ["PLAN_ID_KEY", "plan_id_of",  # re-exported: the one plan id, and flown's records
           "MAX_ID_CHARS", "MAX_SCENARIO_JSON_CHARS", "OFFSET_KEY", "PARENT_KEY", "UINT32_MAX",
           "FlightPlan", "MessageError", "StateSample", "check_state_in_plan",
           "flight_offset_of", "flight_plan_from_msg", "parent_of", "plan_from_msg",
           "start_xy_of", "state_from_msg", "stamp_to_s"]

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


#: Subscription depth of the monitor's /uav/state: a burst of this many states (a late join,
#: a fast time scale) is kept whole in the reader until the monitor takes it.
BURST_DEPTH = 50_000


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


# ---- validation ------------------------------------------------------------------------------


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


