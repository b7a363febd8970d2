"""`sim_uav` node: flies the current plan slot by slot (``ros2 run uavjam_ros sim_uav``).

Subscribes /uavjam/plan (transient local). Publishes /uav/pose (geometry_msgs/PoseStamped)
at ``pose_rate_hz`` while flying (linear between the slot ends q[n-1] -> q[n], so never
faster than V), and /uav/state (uavjam_msgs/UavState) once at the end of every slot with
that slot's position and powers. ``time_scale`` 1.0 is real time.

Flight semantics (``SimCore``):
- idle (no plan yet, or the last flight finished): hold position; a new plan starts a new
  flight at its start q0 (a plan id already flown is a repeat and is ignored);
- flying: a plan that continues the flight (``flight_offset_s`` > 0, from the planner's
  ``~/replan_from_current``) is taken at its switch slot if that slot has not begun yet and
  its start is where the UAV will be then; anything else is rejected with a warning;
- after the last slot: stop there (``finished``), and keep publishing the pose slowly.
The flight's slot index (UavState.slot) counts on across plan switches.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import convert
from .convert import FlightPlan
from .params import ParamSpec, by_name, check_value, declare_all, plain

NODE_NAME = "sim_uav"
POS_TOL_M = 1e-6


def sim_specs() -> list[ParamSpec]:
    return [
        ParamSpec("time_scale", 1.0, "Simulated seconds per wall-clock second (1.0 = real time).",
                  0.001, 10000.0),
        ParamSpec("pose_rate_hz", 50.0, "Wall-clock rate of /uav/pose while flying [Hz]; the "
                  "end of every slot is published as well.", 1.0, 1000.0),
        ParamSpec("hold_rate_hz", 2.0, "Wall-clock rate of /uav/pose and /uav/state while "
                  "holding or finished [Hz].", 0.1, 100.0),
        ParamSpec("initial_xy_m", [-100.0, 100.0], "Where the UAV holds before it has a plan "
                  "[x, y] in metres.", -100000.0, 100000.0, length=2),
        ParamSpec("altitude_m", 100.0, "Altitude while holding before the first plan [m].",
                  0.0, 10000.0),
    ]


@dataclass
class SlotEvent:
    """The UAV reached the end of flight slot `slot` (what /uav/state carries)."""

    slot: int
    t_s: float
    wall_s: float
    xyz_m: np.ndarray
    source_power_w: float
    jam_power_w: float
    plan_id: str
    finished: bool


@dataclass
class PoseEvent:
    wall_s: float
    xyz_m: np.ndarray


class SimCore:
    """The simulated UAV's flight, driven by wall time in seconds (any monotonic origin)."""

    def __init__(self, hold_xyz_m: np.ndarray, time_scale: float = 1.0) -> None:
        self.hold_xyz_m = np.asarray(hold_xyz_m, float).copy()
        self.time_scale = float(time_scale)
        self.segments: list[tuple[int, FlightPlan]] = []
        self.seen_ids: set[str] = set()
        self.flying = False
        self.finished = False
        self.anchor_wall_s = 0.0
        self.anchor_flight_s = 0.0
        self.next_slot = 0
        self.prev_end = self.hold_xyz_m.copy()
        self.start_xyz_m = self.hold_xyz_m.copy()
        self.speed_clamps = 0

    # ---- time -----------------------------------------------------------------------------
    @property
    def slot_s(self) -> float:
        return self.segments[-1][1].slot_s if self.segments else math.nan

    def flight_time(self, wall_s: float) -> float:
        return self.anchor_flight_s + (wall_s - self.anchor_wall_s) * self.time_scale

    def wall_of(self, flight_s: float) -> float:
        return self.anchor_wall_s + (flight_s - self.anchor_flight_s) / self.time_scale

    def set_time_scale(self, scale: float, wall_s: float) -> None:
        if self.flying:
            self.anchor_flight_s = self.flight_time(wall_s)
            self.anchor_wall_s = wall_s
        self.time_scale = float(scale)

    @property
    def last_slot(self) -> int:
        first, fp = self.segments[-1]
        return first + fp.n_slots - 1

    @property
    def plan_id(self) -> str:
        return self.segments[-1][1].plan_id if self.segments else ""

    def _segment(self, k: int) -> tuple[int, FlightPlan]:
        for first, fp in reversed(self.segments):
            if first <= k:
                return first, fp
        return self.segments[0]

    def target_end(self, k: int) -> np.ndarray:
        """Planned position at the end of flight slot k (start before the first slot)."""
        if k < self.segments[0][0]:
            return self.start_xyz_m
        first, fp = self._segment(k)
        return fp.waypoints_xyz_m[min(k - first, fp.n_slots - 1)]

    def current_slot(self, wall_s: float) -> int:
        return int(math.floor(self.flight_time(wall_s) / self.slot_s + 1e-12))

    # ---- plans ----------------------------------------------------------------------------
    def offer(self, fp: FlightPlan, wall_s: float) -> tuple[bool, str]:
        """Take a plan if it can be flown cleanly; (accepted, what happened)."""
        if fp.plan_id and any(fp.plan_id == p.plan_id for _, p in self.segments):
            return False, f"plan {fp.plan_id} is already being flown"
        k1 = fp.first_flight_slot
        if not self.flying:
            if fp.plan_id and fp.plan_id in self.seen_ids:
                return False, f"plan {fp.plan_id} was already flown"
            jump = float(np.linalg.norm(fp.start_xyz_m - self.prev_end))
            self.segments = [(k1, fp)]
            self.start_xyz_m = fp.start_xyz_m.copy()
            self.prev_end = fp.start_xyz_m.copy()
            self.anchor_wall_s, self.anchor_flight_s = wall_s, k1 * fp.slot_s
            self.next_slot = k1
            self.flying, self.finished = True, False
            self.seen_ids.add(fp.plan_id)
            where = (f" (placed at its start, {jump:.1f} m from where it held)" if jump > POS_TOL_M
                     else "")
            return True, f"flying plan {fp.plan_id}: {fp.n_slots} slots from flight slot {k1}{where}"
        # mid-flight: only a continuation at a slot that has not begun yet
        if abs(fp.slot_s - self.slot_s) > 1e-12:
            return False, f"plan {fp.plan_id} has slot_s {fp.slot_s:g}, the flight {self.slot_s:g}"
        now_slot = max(self.current_slot(wall_s), self.next_slot)
        if fp.flight_offset_s <= 0.0:
            return False, (f"plan {fp.plan_id} starts a new flight but the UAV is in flight slot "
                           f"{now_slot}; call ~/replan_from_current to change the plan mid-flight")
        if k1 <= now_slot:
            return False, (f"plan {fp.plan_id} would switch at flight slot {k1}, but the UAV is "
                           f"already in slot {now_slot}")
        if k1 > self.last_slot:
            return False, f"plan {fp.plan_id} starts after the flight ends (slot {self.last_slot})"
        here = self.target_end(k1 - 1)
        gap = float(np.linalg.norm(fp.start_xyz_m - here))
        if gap > 1e-3:
            return False, (f"plan {fp.plan_id} starts at ({fp.start_xyz_m[0]:.2f}, "
                           f"{fp.start_xyz_m[1]:.2f}) but the UAV will be at ({here[0]:.2f}, "
                           f"{here[1]:.2f}) at the end of flight slot {k1 - 1}")
        self.segments = [(f, p) for f, p in self.segments if f < k1] + [(k1, fp)]
        self.seen_ids.add(fp.plan_id)
        return True, (f"switching to plan {fp.plan_id} at flight slot {k1} "
                      f"(t = {k1 * fp.slot_s:g} s), {fp.n_slots} slots to go")

    # ---- flying ---------------------------------------------------------------------------
    def _limited(self, frm: np.ndarray, to: np.ndarray, v_max: float, dt: float) -> np.ndarray:
        step = to - frm
        d = float(np.linalg.norm(step))
        lim = v_max * dt
        if d > lim + POS_TOL_M:
            self.speed_clamps += 1
            return frm + step * (lim / d)
        return to

    def step(self, wall_s: float) -> tuple[list[SlotEvent], PoseEvent]:
        """Slot ends passed since the last call (in order), and the pose now."""
        events: list[SlotEvent] = []
        if not self.flying:
            return events, PoseEvent(wall_s, self.prev_end.copy())
        t = self.flight_time(wall_s)
        dt = self.slot_s
        while self.flying and (self.next_slot + 1) * dt <= t + 1e-12:
            k = self.next_slot
            first, fp = self._segment(k)
            j = min(k - first, fp.n_slots - 1)
            end = self._limited(self.prev_end, fp.waypoints_xyz_m[j], fp.max_speed_mps, dt)
            done = k >= self.last_slot
            events.append(SlotEvent(k, (k + 1) * dt, self.wall_of((k + 1) * dt), end.copy(),
                                    float(fp.source_power_w[j]), float(fp.jam_power_w[j]),
                                    fp.plan_id, done))
            self.prev_end = end
            self.next_slot = k + 1
            if done:
                self.flying, self.finished = False, True
        if not self.flying:
            return events, PoseEvent(wall_s, self.prev_end.copy())
        k = self.next_slot
        first, fp = self._segment(k)
        target = self._limited(self.prev_end, fp.waypoints_xyz_m[min(k - first, fp.n_slots - 1)],
                               fp.max_speed_mps, dt)
        frac = min(max((t - k * dt) / dt, 0.0), 1.0)
        return events, PoseEvent(wall_s, self.prev_end + frac * (target - self.prev_end))

    def holding_state(self) -> dict[str, Any]:
        """What /uav/state says while not flying."""
        last = self.next_slot - 1
        fp = self._segment(last)[1] if self.segments else None
        j = (last - self._segment(last)[0]) if fp is not None else 0
        return {"slot": max(last, 0), "t_s": max(last + 1, 0) * (fp.slot_s if fp else 0.0),
                "xyz_m": self.prev_end.copy(), "plan_id": fp.plan_id if fp else "",
                "finished": self.finished,
                "source_power_w": float(fp.source_power_w[j]) if fp is not None and self.finished else 0.0,
                "jam_power_w": float(fp.jam_power_w[j]) if fp is not None and self.finished else 0.0}


def yaw_between(a: np.ndarray, b: np.ndarray) -> float:
    d = np.asarray(b, float) - np.asarray(a, float)
    return float(math.atan2(d[1], d[0])) if np.hypot(d[0], d[1]) > 1e-9 else 0.0


# ======================================================================================
def _make_node_class() -> type:
    from rcl_interfaces.msg import SetParametersResult
    from geometry_msgs.msg import PoseStamped
    from rclpy.node import Node
    from rclpy.time import Time
    from uavjam_msgs.msg import Plan as PlanMsg
    from uavjam_msgs.msg import UavState

    class SimUavNode(Node):
        def __init__(self, **kwargs: Any) -> None:
            super().__init__(NODE_NAME, **kwargs)
            self.specs = sim_specs()
            self.spec_by_name = by_name(self.specs)
            v = declare_all(self, self.specs)
            for s in self.specs:
                why = check_value(s, plain(v[s.name]))
                if why:
                    raise ValueError(why)
            self._t0_ns = self.get_clock().now().nanoseconds
            hold = np.array([*plain(v["initial_xy_m"]), float(v["altitude_m"])])
            self.core = SimCore(hold, float(v["time_scale"]))
            self._yaw = 0.0
            self.add_on_set_parameters_callback(self._on_set_parameters)
            self.pose_pub = self.create_publisher(PoseStamped, convert.POSE_TOPIC, 100)
            self.state_pub = self.create_publisher(UavState, convert.STATE_TOPIC, convert.state_qos())
            self.create_subscription(PlanMsg, convert.PLAN_TOPIC, self._on_plan, convert.latched_qos())
            self._fly_timer = self.create_timer(1.0 / float(v["pose_rate_hz"]), self._tick)
            self._hold_timer = self.create_timer(1.0 / float(v["hold_rate_hz"]), self._hold_tick)
            self.get_logger().info(f"holding at ({hold[0]:.1f}, {hold[1]:.1f}, {hold[2]:.1f}) "
                                   f"until a plan arrives on {convert.PLAN_TOPIC}; "
                                   f"time_scale {self.core.time_scale:g}")

        # relative wall seconds <-> ROS time, without float epoch rounding
        def _now(self) -> float:
            return (self.get_clock().now().nanoseconds - self._t0_ns) * 1e-9

        def _stamp(self, wall_s: float) -> Any:
            return Time(nanoseconds=self._t0_ns + int(round(wall_s * 1e9))).to_msg()

        def _on_set_parameters(self, params: list[Any]) -> Any:
            for p in params:
                spec = self.spec_by_name.get(p.name)
                why = check_value(spec, plain(p.value)) if spec is not None else None
                if why:
                    return SetParametersResult(successful=False, reason=why)
            for p in params:
                if p.name == "time_scale":
                    self.core.set_time_scale(float(p.value), self._now())
                    self.get_logger().info(f"time_scale {float(p.value):g}")
                elif p.name == "pose_rate_hz":
                    self._fly_timer.cancel()
                    self._fly_timer = self.create_timer(1.0 / float(p.value), self._tick)
                elif p.name == "hold_rate_hz":
                    self._hold_timer.cancel()
                    self._hold_timer = self.create_timer(1.0 / float(p.value), self._hold_tick)
                elif p.name == "initial_xy_m" and not self.core.segments:
                    self.core.prev_end[:2] = plain(p.value)
                elif p.name == "altitude_m" and not self.core.segments:
                    self.core.prev_end[2] = float(p.value)
            return SetParametersResult(successful=True, reason="")

        def _on_plan(self, msg: Any) -> None:
            try:
                fp = convert.flight_plan_from_msg(msg)
            except ValueError as e:
                self.get_logger().error(f"plan ignored: {e}")
                return
            self._tick()  # bring the flight up to now before deciding
            ok, what = self.core.offer(fp, self._now())
            (self.get_logger().info if ok else self.get_logger().warning)(what)
            if ok:
                self._tick()

        def _publish_state(self, slot: int, t_s: float, wall_s: float, xyz: np.ndarray, pa: float,
                           pu: float, plan_id: str, finished: bool, holding: bool) -> None:
            st = UavState()
            st.header = convert.header(self._stamp(wall_s))
            st.slot, st.t_s = int(slot), float(t_s)
            st.position = convert.point(*xyz)
            st.source_power_w, st.jam_power_w = float(pa), float(pu)
            st.plan_id, st.finished, st.holding = plan_id, bool(finished), bool(holding)
            self.state_pub.publish(st)

        def _pose(self, wall_s: float, xyz: np.ndarray) -> None:
            self.pose_pub.publish(convert.pose_msg(xyz, self._stamp(wall_s), self._yaw))

        def _tick(self) -> None:
            if not self.core.flying:
                return
            events, pose = self.core.step(self._now())
            for ev in events:
                self._yaw = yaw_between(self.core.target_end(ev.slot - 1), ev.xyz_m) \
                    if np.linalg.norm(ev.xyz_m - self.core.target_end(ev.slot - 1)) > 1e-9 else self._yaw
                self._pose(ev.wall_s, ev.xyz_m)
                self._publish_state(ev.slot, ev.t_s, ev.wall_s, ev.xyz_m, ev.source_power_w,
                                    ev.jam_power_w, ev.plan_id, ev.finished, False)
                if ev.finished:
                    self.get_logger().info(
                        f"plan {ev.plan_id} flown: stopped at ({ev.xyz_m[0]:.2f}, {ev.xyz_m[1]:.2f}) "
                        f"after {ev.slot + 1} flight slots, t = {ev.t_s:g} s")
            if self.core.flying:
                self._pose(pose.wall_s, pose.xyz_m)

        def _hold_tick(self) -> None:
            if self.core.flying:
                return
            now = self._now()
            h = self.core.holding_state()
            self._pose(now, h["xyz_m"])
            self._publish_state(h["slot"], h["t_s"], now, h["xyz_m"], h["source_power_w"],
                                h["jam_power_w"], h["plan_id"], h["finished"], True)

    return SimUavNode


def main(args: list[str] | None = None) -> int:
    from .runner import run_node

    return run_node(_make_node_class, NODE_NAME, args, threads=1)


if __name__ == "__main__":
    raise SystemExit(main())
