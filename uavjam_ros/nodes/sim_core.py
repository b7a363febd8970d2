"""The simulated UAV's flight without ROS (``SimCore``); ``sim_uav_node`` is its adapter.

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
from dataclasses import dataclass

import numpy as np

from .convert import FlightPlan, StateSample
from .params import ParamSpec, settings_type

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


#: The sim_uav's frozen settings, one field per row of sim_specs().
SimSettings = settings_type("SimSettings", sim_specs())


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
            return True, (f"flying plan {fp.plan_id}: {fp.n_slots} slots from flight slot "
                          f"{k1}{where}")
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

    def step(self, wall_s: float) -> tuple[list[StateSample], PoseEvent]:
        """Slot ends passed since the last call (in order), and the pose now."""
        events: list[StateSample] = []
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
            events.append(StateSample(k, (k + 1) * dt, end.copy(), float(fp.source_power_w[j]),
                                      float(fp.jam_power_w[j]), fp.plan_id, done, False,
                                      wall_s=self.wall_of((k + 1) * dt)))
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

    def holding_state(self, wall_s: float) -> StateSample:
        """What /uav/state says while not flying."""
        last = self.next_slot - 1
        fp = self._segment(last)[1] if self.segments else None
        j = (last - self._segment(last)[0]) if fp is not None else 0
        done = fp is not None and self.finished
        return StateSample(max(last, 0), max(last + 1, 0) * (fp.slot_s if fp else 0.0),
                           self.prev_end.copy(), float(fp.source_power_w[j]) if done else 0.0,
                           float(fp.jam_power_w[j]) if done else 0.0, fp.plan_id if fp else "",
                           self.finished, True, wall_s=wall_s)


def yaw_between(a: np.ndarray, b: np.ndarray) -> float:
    d = np.asarray(b, float) - np.asarray(a, float)
    return float(math.atan2(d[1], d[0])) if np.hypot(d[0], d[1]) > 1e-9 else 0.0
