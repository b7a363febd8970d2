"""`mavlink_bridge` node: plan -> mission files (+ upload and verify), autopilot -> /uav/pose.

    ros2 run uavjam_ros mavlink_bridge --ros-args --params-file config/mavlink.yaml

Subscribes /uavjam/plan (reliable, transient local, depth 1). On each new plan it builds the
mission (``uavjam_ros.mavlink``), writes the files into ``export_dir`` and, when ``url`` is
set, uploads and verifies it; the outcome goes to /uavjam/upload_status (UploadStatus,
transient local) and /diagnostics. With ``relay_position`` the autopilot's
GLOBAL_POSITION_INT is published on /uav/pose (PoseStamped, local metres about the home) and,
once the vehicle reaches the plan's start waypoint (MISSION_ITEM_REACHED), /uav/state
(UavState) at the end of every slot with the plan's powers, so the monitor follows the real
vehicle in place of sim_uav.

With ``fly_mode`` offboard or mission it FLIES each plan on the autopilot at ``url``
(``BridgeCore.fly_plan``: ``mavlink.flight.fly``, as ``uavjam fly``), publishing /uav/pose,
/uav/state on the slot clock and /alice/source_power (std_msgs/Float64, W); a plan arriving
mid-flight is refused, shutdown commands RTL/LAND first (docs/MAVLINK.md, section 5).

The MAVLink link lives on one worker thread: it pumps the link (relaying positions, also
during an upload), runs one plan at a time, latest plan first, and flies it; the executor
stays free for parameters and plans. ``bridge_core.BridgeCore`` holds the logic without
ROS, for tests.
"""
from __future__ import annotations

import queue
import threading
import time
from typing import Any

from ..errors import LinkError, TransferError
from ..mavlink.transport import Link
from . import convert
from .base import Diagnostics, Rejects, check_params, declare_checked, set_result
from .bridge_core import (LINK_KEYS, NODE_NAME, STATUS_TOPIC, BridgeCore, BridgeResult,
                          bridge_specs, check_values)
from .convert import Diag
from .params import by_name, plain

__all__ = ["NODE_NAME", "BridgeCore", "bridge_specs", "check_values", "main"]


# ======================================================================================
def _make_node_class() -> type:
    from geometry_msgs.msg import PoseStamped
    from rclpy.node import Node
    from std_msgs.msg import Float64
    from uavjam_msgs.msg import Plan as PlanMsg
    from uavjam_msgs.msg import UavState, UploadStatus

    class MavlinkBridgeNode(Node):
        def __init__(self, **kwargs: Any) -> None:
            super().__init__(NODE_NAME, **kwargs)
            self.specs = bridge_specs()
            self.spec_by_name = by_name(self.specs)
            v = declare_checked(self, self.specs)
            why = check_values(v)
            if why:
                raise ValueError(why)
            self.core = BridgeCore(v, log=self.get_logger().info)
            # The worker thread alone touches the link; a parameter change swaps core.values
            # (one reference assignment) and asks for a new link through this event.
            self._relink = threading.Event()
            self._jobs: queue.Queue = queue.Queue(maxsize=1)
            self._stop = threading.Event()
            self._link: Link | None = None
            self._link_retry_s = 0.0
            self._link_error = ""
            self.rejects = Rejects(self.get_logger().warning)
            self.add_on_set_parameters_callback(self._on_set_parameters)
            self.status_pub = self.create_publisher(UploadStatus, STATUS_TOPIC, convert.latched_qos())
            self.diag = Diagnostics(self, Diag.BRIDGE_TASK, "uavjam_mavlink_bridge", self.rejects)
            self.pose_pub = self.create_publisher(PoseStamped, convert.POSE_TOPIC, 100)
            self.state_pub = self.create_publisher(UavState, convert.STATE_TOPIC, convert.state_qos())
            self.alice_pub = self.create_publisher(Float64, convert.ALICE_POWER_TOPIC, convert.state_qos())
            self._last_hold_s = 0.0
            self.create_subscription(PlanMsg, convert.PLAN_TOPIC, self._on_plan, convert.latched_qos())
            self._diag_timer = self.create_timer(float(v["diagnostics_period_s"]), self._publish_diagnostics)
            self._worker = threading.Thread(target=self._work, name="mavlink", daemon=True)
            self._worker.start()
            self.get_logger().info(
                f"home {self.core.home.as_list()}, files to {self.core.export_dir()}, "
                f"url {v['url'] or '(none: export only)'}, relay {'on' if v['relay_position'] else 'off'}, "
                f"fly_mode {v['fly_mode']}")

        # ---- parameters --------------------------------------------------------------
        def _on_set_parameters(self, params: list[Any]) -> Any:
            why = check_params(params, self.spec_by_name)
            new = {**self.core.values, **{p.name: plain(p.value) for p in params
                                          if p.name in self.spec_by_name}}
            why = why or check_values(new)
            if why:
                return set_result(why)
            relink = any(new[k] != self.core.values[k] for k in LINK_KEYS)
            self.core.values = new
            if relink:
                self._relink.set()
            for p in params:
                if p.name == "diagnostics_period_s":
                    self._diag_timer.cancel()
                    self._diag_timer = self.create_timer(float(p.value), self._publish_diagnostics)
            return set_result(None)

        # ---- plans -------------------------------------------------------------------
        def _on_plan(self, msg: Any) -> None:
            plan = self.rejects.take(convert.PLAN_TOPIC, convert.plan_from_msg, msg)
            if plan is None:
                return
            pid = convert.plan_id_of(plan)
            if pid in self.core.flown_ids:  # a repeat of a plan flown or in the air: no news
                self.get_logger().info(f"plan {pid} ignored: already flown")
                return
            if self.core.flying_id is not None:
                why = f"plan {pid} refused: flying plan {self.core.flying_id}; send it after the flight"
                self.get_logger().warning(why)
                self._publish_status(BridgeResult(pid, self.core.values["url"], False, why))
                return
            try:  # latest plan wins: drop a queued one that has not started
                self._jobs.get_nowait()
            except queue.Empty:
                pass
            self._jobs.put_nowait(plan)

        # ---- worker thread: the only user of the link ---------------------------------
        def _now(self) -> float:
            return time.monotonic()

        def _ensure_link(self) -> Link:
            if self._link is None:
                self._link = self.core.open_link()
                self._link.on_message = self._on_mavlink
                self._link_error = ""
            return self._link

        def _drop_link(self) -> None:
            if self._link is not None:
                self._link.close()
                self._link = None

        def _work(self) -> None:
            """Runs plans (latest first) and, between them, pumps the link for the relay."""
            while not self._stop.is_set():
                try:
                    plan = self._jobs.get(timeout=0.02)
                except queue.Empty:
                    plan = None
                if self._relink.is_set():
                    self._relink.clear()
                    self._drop_link()
                try:
                    flying = self.core.values["fly_mode"] != "none"
                    if plan is not None:
                        res = self.core.handle_plan(plan, self._ensure_link)
                        if not (self.core.values["relay_position"] or flying) or not res.success:
                            self._drop_link()  # reconnect next time: fresh ids, no stale state
                        self._publish_status(res)
                        if flying and res.success:
                            self._fly(plan)
                    elif self.core.values["url"] and (self.core.values["relay_position"] or flying):
                        self._pump()
                    self._publish_states()
                except Exception as e:  # keep the node alive; report why
                    self.get_logger().error(f"bridge worker: {type(e).__name__}: {e}")
                    self._drop_link()

        def _pump(self) -> None:
            now = self._now()
            if self._link is None:
                if now < self._link_retry_s:
                    return
                try:
                    self._ensure_link()
                except (LinkError, TransferError) as e:
                    if str(e) != self._link_error:
                        self.get_logger().warning(f"relay: {e}; retrying")
                        self._link_error = str(e)
                    self._link_retry_s = now + 2.0
                    return
            try:
                self._link.recv((), 0.05)  # every message goes to _on_mavlink
            except TransferError as e:
                self.get_logger().warning(f"relay: {e}")
                self._drop_link()

        def _on_mavlink(self, m: Any) -> None:
            out = self.core.on_mavlink(m, self._now())
            if out is not None and (self.core.values["relay_position"]
                                    or self.core.values["fly_mode"] != "none"):
                xyz, yaw = out
                self.pose_pub.publish(convert.pose_msg(xyz, self.get_clock().now().to_msg(), yaw))

        # ---- flying (worker thread) ----------------------------------------------------
        def _fly(self, plan: Any) -> None:
            link = self._link if self._link is not None else self.core.new_link()
            self._link = None  # fly() owns and closes it
            self._publish_status(self.core.fly_plan(plan, link, self._emit, self._now, self._stop))

        def _emit(self, pose: Any, states: list, alice: list) -> None:
            stamp = self.get_clock().now().to_msg()
            if pose is not None:
                self.pose_pub.publish(convert.pose_msg(pose[0], stamp, pose[1]))
            for s in states:
                self.state_pub.publish(convert.state_to_msg(s, stamp))
            for p in alice:
                self.alice_pub.publish(Float64(data=float(p)))

        def _publish_states(self) -> None:
            if self.core.values["fly_mode"] != "none":
                self._emit(None, self.core.hold_states(self._now()), [])
                return
            if not self.core.values["relay_position"]:
                return
            now = self._now()
            states = self.core.due_states(now)
            if states and states[0].holding and getattr(self, "_last_hold_s", 0.0) > now - 0.5:
                return  # holding: 2 Hz is enough
            for s in states:
                self.state_pub.publish(convert.state_to_msg(s, self.get_clock().now().to_msg()))
                if s.holding:
                    self._last_hold_s = now

        # ---- outputs -----------------------------------------------------------------
        def _publish_status(self, r: BridgeResult) -> None:
            m = UploadStatus()
            m.header = convert.header(self.get_clock().now().to_msg())
            m.plan_id, m.url, m.success, m.message = r.plan_id, r.url, bool(r.success), r.message
            m.item_count, m.duration_s = int(r.item_count), float(r.duration_s)
            m.exported_files = list(r.exported_files)
            self.status_pub.publish(m)
            self._publish_diagnostics()

        def _publish_diagnostics(self) -> None:
            self.diag.publish(*self.core.diagnostic(self._now()))

        def destroy_node(self) -> None:
            self._stop.set()
            if self._worker.is_alive():
                self._worker.join(timeout=15)
            self._drop_link()
            super().destroy_node()

    return MavlinkBridgeNode


def main(args: list[str] | None = None) -> int:
    from .runner import run_node

    return run_node(_make_node_class, NODE_NAME, args, threads=1)


if __name__ == "__main__":
    raise SystemExit(main())
