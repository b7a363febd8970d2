"""`sim_uav` node: flies the current plan slot by slot (``ros2 run uavjam_ros sim_uav``).

Subscribes /uavjam/plan (transient local). Publishes /uav/pose (geometry_msgs/PoseStamped)
at ``pose_rate_hz`` while flying (linear between the slot ends q[n-1] -> q[n], so never
faster than V), and /uav/state (uavjam_msgs/UavState) once at the end of every slot with
that slot's position and powers. ``time_scale`` 1.0 is real time.

Flight semantics: see ``sim_core``. A plan message that fails validation is dropped with one
warning line (counted in /diagnostics, "sim_uav: flight"); a plan it cannot fly cleanly is
refused with a warning.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.time import Time
from uavjam_msgs.msg import Plan as PlanMsg
from uavjam_msgs.msg import UavState

from . import convert
from .base import OK, WARN, Diagnostics, Rejects, declare_settings, watch_parameters
from .convert import Diag, StateSample
from .sim_core import NODE_NAME, SimCore, SimSettings, sim_specs, yaw_between

__all__ = ["NODE_NAME", "SimCore", "sim_specs", "main"]


class SimUavNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.settings = v = declare_settings(self, SimSettings)
        self._t0_ns = self.get_clock().now().nanoseconds
        hold = np.array([*v.initial_xy_m, v.altitude_m])
        self.core = SimCore(hold, v.time_scale)
        self._yaw = 0.0
        self.rejects = Rejects(self.get_logger().warning)
        self.refused = 0
        self.last_refusal = ""
        watch_parameters(self, lambda: self.settings, self._apply)
        self.diag = Diagnostics(self, Diag.SIM_TASK, "uavjam_sim_uav", self.rejects)
        self.pose_pub = self.create_publisher(PoseStamped, convert.POSE_TOPIC, 100)
        self.state_pub = self.create_publisher(UavState, convert.STATE_TOPIC, convert.state_qos())
        self.create_subscription(PlanMsg, convert.PLAN_TOPIC, self._on_plan, convert.latched_qos())
        self._fly_timer = self.create_timer(1.0 / v.pose_rate_hz, self._tick)
        self._hold_timer = self.create_timer(1.0 / v.hold_rate_hz, self._hold_tick)
        self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(f"holding at ({hold[0]:.1f}, {hold[1]:.1f}, {hold[2]:.1f}) "
                               f"until a plan arrives on {convert.PLAN_TOPIC}; "
                               f"time_scale {self.core.time_scale:g}")

    # relative wall seconds <-> ROS time, without float epoch rounding
    def _now(self) -> float:
        return (self.get_clock().now().nanoseconds - self._t0_ns) * 1e-9

    def _stamp(self, wall_s: float) -> Any:
        return Time(nanoseconds=self._t0_ns + int(round(wall_s * 1e9))).to_msg()

    def _apply(self, v: Any, names: set[str]) -> None:
        """Post-set: the checked settings take effect."""
        self.settings = v
        if "time_scale" in names:
            self.core.set_time_scale(v.time_scale, self._now())
            self.get_logger().info(f"time_scale {v.time_scale:g}")
        if "pose_rate_hz" in names:
            self._fly_timer.cancel()
            self._fly_timer = self.create_timer(1.0 / v.pose_rate_hz, self._tick)
        if "hold_rate_hz" in names:
            self._hold_timer.cancel()
            self._hold_timer = self.create_timer(1.0 / v.hold_rate_hz, self._hold_tick)
        if names & {"initial_xy_m", "altitude_m"} and not self.core.segments:
            self.core.prev_end[:] = [*v.initial_xy_m, v.altitude_m]

    def _on_plan(self, msg: Any) -> None:
        fp = self.rejects.take(convert.PLAN_TOPIC, convert.flight_plan_from_msg, msg)
        if fp is None:
            return
        self._tick()  # bring the flight up to now before deciding
        ok, what = self.core.offer(fp, self._now())
        # one severity per call site: rclpy refuses a logger call that changes it
        if ok:
            self.get_logger().info(what)
            self._tick()
        else:
            self.refused += 1
            self.last_refusal = what
            self.get_logger().warning(f"plan refused: {what}")

    def _publish_state(self, s: StateSample) -> None:
        self.state_pub.publish(convert.state_to_msg(s, self._stamp(s.wall_s)))

    def _pose(self, wall_s: float, xyz: np.ndarray) -> None:
        self.pose_pub.publish(convert.pose_msg(xyz, self._stamp(wall_s), self._yaw))

    def _tick(self) -> None:
        if not self.core.flying:
            return
        events, pose = self.core.step(self._now())
        for ev in events:
            prev = self.core.target_end(ev.slot - 1)
            if np.linalg.norm(ev.xyz_m - prev) > 1e-9:
                self._yaw = yaw_between(prev, ev.xyz_m)
            self._pose(ev.wall_s, ev.xyz_m)
            self._publish_state(ev)
            if ev.finished:
                self.get_logger().info(
                    f"plan {ev.plan_id} flown: stopped at ({ev.xyz_m[0]:.2f}, {ev.xyz_m[1]:.2f}) "
                    f"after {ev.slot + 1} flight slots, t = {ev.t_s:g} s")
        if self.core.flying:
            self._pose(pose.wall_s, pose.xyz_m)

    def _hold_tick(self) -> None:
        if self.core.flying:
            return
        h = self.core.holding_state(self._now())
        self._pose(h.wall_s, h.xyz_m)
        self._publish_state(h)

    def _publish_diagnostics(self) -> None:
        c = self.core
        what = ("flying" if c.flying else "finished" if c.finished else "holding")
        kv = {"plan_id": c.plan_id, "state": what, "next_slot": c.next_slot,
              "plans_refused": self.refused, "last_refusal": self.last_refusal,
              "speed_clamps": c.speed_clamps}
        self.diag.publish(OK if c.speed_clamps == 0 else WARN,
                          f"{what} plan {c.plan_id}" if c.plan_id else what, kv)



def main(args: list[str] | None = None) -> int:
    from .runner import run_node

    return run_node(SimUavNode, NODE_NAME, args, threads=1)


if __name__ == "__main__":
    raise SystemExit(main())
