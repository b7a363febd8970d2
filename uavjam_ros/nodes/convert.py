"""Plan <-> ROS message conversions, topic names and QoS profiles shared by every node.

The messages carry exactly the plan file's numbers (float64 everywhere), so a node that
receives a plan computes with the same values the planner wrote to disk. ``plan_from_msg``
validates what it receives like ``planfile.read_plan`` does for a file.

``uavjam_msgs`` is imported lazily, so the pure helpers here (plan ids, flight metadata)
work without the message package.
"""
from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..planfile import Plan, PlanFileError, plan_from_dict
from ..scenario import Scenario, ScenarioError, scenario_from_mapping

FRAME_ID = "map"

# Topic names (absolute: the nodes share them whatever their namespace).
PLAN_TOPIC = "/uavjam/plan"
PATH_TOPIC = "/uavjam/path"
POSE_TOPIC = "/uav/pose"
STATE_TOPIC = "/uav/state"
SECRECY_TOPIC = "/uavjam/secrecy"
MARKERS_TOPIC = "/uavjam/markers"
HEATMAP_TOPIC = "/uavjam/secrecy_map"
DIAGNOSTICS_TOPIC = "/diagnostics"

#: Keys of ``Plan.extra`` that carry flight bookkeeping through the plan file.
PLAN_ID_KEY = "plan_id"
OFFSET_KEY = "flight_offset_s"
PARENT_KEY = "parent_plan_id"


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


def plan_id_of(plan: Plan) -> str:
    return str(plan.extra.get(PLAN_ID_KEY, ""))


def flight_offset_of(plan: Plan) -> float:
    return float(plan.extra.get(OFFSET_KEY, 0.0) or 0.0)


def parent_of(plan: Plan) -> str:
    return str(plan.extra.get(PARENT_KEY, "") or "")


def start_xy_of(plan: Plan) -> np.ndarray:
    """q0 of the plan: where the UAV is at the start of its slot 0."""
    return plan.scenario.q0_m


@dataclass
class FlightPlan:
    """What the simulator and the monitor need of a plan (decoded from a Plan message)."""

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
        m = plan.metrics or {}
        return cls(plan_id=plan_id_of(plan), slot_s=plan.slot_s,
                   start_xyz_m=np.array([*start_xy_of(plan), plan.scenario.altitude_m]),
                   waypoints_xyz_m=plan.q_xyz_m, source_power_w=np.asarray(plan.source_power_w, float),
                   jam_power_w=np.asarray(plan.jam_power_w, float),
                   max_speed_mps=plan.scenario.max_speed_mps, flight_offset_s=flight_offset_of(plan),
                   parent_plan_id=parent_of(plan), scenario=plan.scenario,
                   expected_bps_hz=float(m.get("expected_bps_hz", float("nan")) or float("nan")),
                   worst_bps_hz=float(m.get("worst_bps_hz", float("nan")) or float("nan")),
                   objective=plan.objective)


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
    msg.converged = bool(plan.converged)
    msg.iterations = max(0, int(plan.iterations))
    msg.solve_s = float(plan.solve_s)
    q0 = start_xy_of(plan)
    msg.start = point(q0[0], q0[1], z)
    msg.plan_id = plan_id_of(plan)
    msg.scenario_json = json.dumps(plan.scenario.to_dict(), sort_keys=True)
    if hasattr(msg, "flight_offset_s"):
        msg.flight_offset_s = flight_offset_of(plan)
        msg.parent_plan_id = parent_of(plan)
    return msg


def plan_from_msg(msg: Any) -> Plan:
    """Rebuild and validate a Plan from a message (PlanFileError on a malformed one)."""
    try:
        scenario = json.loads(msg.scenario_json) if msg.scenario_json else {}
    except json.JSONDecodeError as e:
        raise PlanFileError(f"plan message: scenario_json is not valid JSON ({e.msg})") from None
    d = {
        "schema": "uavjam.plan/1",
        "scenario": scenario,
        "objective": msg.objective,
        "slot_s": msg.slot_s,
        "slots": {
            "t_s": list(msg.t_s),
            "x_m": [p.x for p in msg.waypoints],
            "y_m": [p.y for p in msg.waypoints],
            "z_m": [p.z for p in msg.waypoints],
            "source_power_w": list(msg.source_power_w),
            "jam_power_w": list(msg.jam_power_w),
        },
        "metrics": {k: v for k, v in (("expected_bps_hz", msg.expected_bps_hz),
                                      ("worst_bps_hz", msg.worst_bps_hz),
                                      ("objective_bps_hz", msg.objective_bps_hz))
                    if np.isfinite(v)},
        "converged": bool(msg.converged),
        "iterations": int(msg.iterations),
        "solve_s": float(msg.solve_s),
        PLAN_ID_KEY: msg.plan_id,
        OFFSET_KEY: float(getattr(msg, "flight_offset_s", 0.0)),
        PARENT_KEY: str(getattr(msg, "parent_plan_id", "")),
    }
    return plan_from_dict(d, "plan message")


def flight_plan_from_msg(msg: Any) -> FlightPlan:
    """The simulator's and monitor's view of a Plan message."""
    sc = None
    if msg.scenario_json:
        try:
            sc = scenario_from_mapping(json.loads(msg.scenario_json))
        except (json.JSONDecodeError, ScenarioError) as e:
            raise PlanFileError(f"plan message {msg.plan_id}: bad scenario_json: {e}") from None
    n = len(msg.waypoints)
    if n == 0 or len(msg.source_power_w) != n or len(msg.jam_power_w) != n:
        raise PlanFileError(f"plan message {msg.plan_id}: {n} waypoints, "
                            f"{len(msg.source_power_w)} source and {len(msg.jam_power_w)} jam powers")
    wp = np.array([[p.x, p.y, p.z] for p in msg.waypoints], float)
    if not (np.all(np.isfinite(wp)) and msg.slot_s > 0):
        raise PlanFileError(f"plan message {msg.plan_id}: non-finite waypoint or bad slot_s")
    v = sc.max_speed_mps if sc is not None else float("inf")
    return FlightPlan(plan_id=msg.plan_id, slot_s=float(msg.slot_s),
                      start_xyz_m=np.array([msg.start.x, msg.start.y, msg.start.z], float),
                      waypoints_xyz_m=wp, source_power_w=np.array(msg.source_power_w, float),
                      jam_power_w=np.array(msg.jam_power_w, float), max_speed_mps=float(v),
                      flight_offset_s=float(getattr(msg, "flight_offset_s", 0.0)),
                      parent_plan_id=str(getattr(msg, "parent_plan_id", "")), scenario=sc,
                      expected_bps_hz=float(msg.expected_bps_hz), worst_bps_hz=float(msg.worst_bps_hz),
                      objective=msg.objective)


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
