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

With ``fly_mode`` offboard or mission it exports each plan and FLIES one when asked by the
~/fly_plan action (uavjam_msgs/action/FlyPlan; goal: the plan id, '' for the latest plan),
on the autopilot at ``url`` (``BridgeCore.fly_plan``: ``mavlink.flight.fly``, as ``uavjam
fly``), publishing /uav/pose, /uav/state on the slot clock and /alice/source_power
(std_msgs/Float64, W). Feedback after every slot: slot, lateness, horizontal error, running
flown secrecy; the result: a status code (FINISHED, ABORTED_BY_VEHICLE, LINK_LOST, CANCELLED,
REFUSED), flown and planned secrecy, the largest error. A goal during a flight is refused; a
cancel ends the flight with RTL/LAND, as a shutdown does (docs/MAVLINK.md, section 5).

The MAVLink link lives on one worker thread (``bridge_core.BridgeWorker``): it pumps the
link (relaying positions, also during an upload), runs one plan at a time, latest plan
first, and flies the goals' plans; the executor stays free for parameters, plans and goals.
``bridge_core.BridgeCore`` holds the logic without ROS, for tests.
"""
from __future__ import annotations

import json
import math
import time
from typing import Any

from geometry_msgs.msg import PoseStamped
from rclpy.action import ActionServer, CancelResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from uavjam_msgs.action import FlyPlan
from std_msgs.msg import Float64, String
from uavjam_msgs.msg import Plan as PlanMsg
from uavjam_msgs.msg import UavState, UploadStatus

from . import convert
from .base import Diagnostics, Rejects, declare_settings, watch_parameters
from .bridge_core import (FLEET_TOPIC, LINK_KEYS, NODE_NAME, REFUSED, STATUS_TOPIC, BridgeCore,
                          BridgeOutputs, BridgeResult, BridgeSettings, BridgeWorker,
                          FlightFeedback, FlyJob, bridge_specs, check_values,
                          fleet_event_from_text)
from .convert import Diag

__all__ = ["NODE_NAME", "BridgeCore", "bridge_specs", "check_values", "main"]


# ======================================================================================
class MavlinkBridgeNode(Node):
    """Thin adapter: parameters, topics and the ~/fly_plan action around BridgeCore and its
    BridgeWorker (the thread that owns the link)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.settings = declare_settings(self, BridgeSettings)
        v = self.settings.as_dict()
        why = check_values(v)
        if why:
            raise ValueError(why)
        log = self.get_logger()
        self.core = BridgeCore(v, log=log.info)
        self.rejects = Rejects(log.warning)
        watch_parameters(self, lambda: self.settings, self._apply,
                         lambda new: check_values(new.as_dict()))
        self.status_pub = self.create_publisher(UploadStatus, STATUS_TOPIC, convert.latched_qos())
        self.diag = Diagnostics(self, Diag.BRIDGE_TASK, "uavjam_mavlink_bridge", self.rejects)
        self.pose_pub = self.create_publisher(PoseStamped, convert.POSE_TOPIC, 100)
        self.state_pub = self.create_publisher(UavState, convert.STATE_TOPIC, convert.state_qos())
        self.alice_pub = self.create_publisher(Float64, convert.ALICE_POWER_TOPIC,
                                               convert.state_qos())
        self.create_subscription(PlanMsg, convert.PLAN_TOPIC, self._on_plan, convert.latched_qos())
        # a fleet's bridges: one slot clock, and RTL together (bridge_core.FLEET_TOPIC)
        self.fleet_pub = self.create_publisher(String, FLEET_TOPIC, convert.state_qos(64))
        self.create_subscription(String, FLEET_TOPIC, self._on_fleet_event,
                                 convert.state_qos(64))
        self.core.announce = self._announce
        self._diag_timer = self.create_timer(self.settings.diagnostics_period_s,
                                             self._publish_diagnostics)
        self._fly_server = ActionServer(self, FlyPlan, "~/fly_plan", self._execute_fly,
                                        cancel_callback=lambda goal: CancelResponse.ACCEPT,
                                        callback_group=ReentrantCallbackGroup())
        self.worker = BridgeWorker(self.core, BridgeOutputs(
            self._publish_status, self._publish_pose, self._emit, self._publish_diagnostics,
            log.warning, log.error)).start()
        # (issue 16, fault 5) SIGTERM/SIGINT shut the context down at once (rclpy's signal
        # handler, which calls no on_shutdown callback): the worker stops with it (a flight
        # commands its end action, a wait for the autopilot ends) through `shutdown`, which
        # run_node calls first, and `_live`, on the worker's next output.
        log.info(f"home {self.core.home.as_list()}, files to {self.core.export_dir()}, "
                 f"url {v['url'] or '(none: export only)'}, "
                 f"relay {'on' if v['relay_position'] else 'off'}, fly_mode {v['fly_mode']}")

    # ---- parameters: checked on set, applied after -----------------------------------
    def _apply(self, v: Any, names: set[str]) -> None:
        relink = bool(set(LINK_KEYS) & self.settings.changed(v))
        self.settings = v
        self.core.values = v.as_dict()  # the worker sees one new dict
        if relink:
            self.worker.relink.set()
        if "diagnostics_period_s" in names:
            self._diag_timer.cancel()
            self._diag_timer = self.create_timer(v.diagnostics_period_s,
                                                 self._publish_diagnostics)

    # ---- plans -------------------------------------------------------------------
    def _on_plan(self, msg: Any) -> None:
        plan = self.rejects.take(convert.PLAN_TOPIC, convert.plan_from_msg, msg)
        refused = self.worker.offer_plan(plan) if plan is not None else None
        if refused is not None:
            self._publish_status(refused)

    def _on_fleet_event(self, msg: Any) -> None:
        ev = self.rejects.take(FLEET_TOPIC, lambda m: fleet_event_from_text(m.data), msg)
        if ev is not None:
            self.core.on_fleet_event(ev)

    def _announce(self, ev: dict) -> None:
        if self._live():
            self.fleet_pub.publish(String(data=json.dumps(ev)))

    # ---- the ~/fly_plan action (an executor thread) ---------------------------------
    def _execute_fly(self, goal: Any) -> Any:
        pid = goal.request.plan_id
        plan, why = self.worker.claim(pid)
        if plan is None:
            self.get_logger().warning(f"fly_plan: {why}")
            goal.abort()
            return FlyPlan.Result(status=REFUSED, plan_id=pid, message=why)

        def feedback(f: FlightFeedback) -> None:
            if not self._live():
                return
            goal.publish_feedback(FlyPlan.Feedback(
                slot=f.slot, lateness_s=f.lateness_s, horizontal_error_m=f.horizontal_error_m,
                running_secrecy_bps_hz=f.running_secrecy_bps_hz))

        job = self.worker.fly(FlyJob(plan, feedback))
        while not job.done.wait(0.2):
            if self._cancel_requested(goal):
                job.cancel.set()
        r = job.result
        if not self._live():  # shut down mid-flight: no goal state to publish any more
            return _fly_result(r) if r is not None else FlyPlan.Result(status=REFUSED,
                                                                       plan_id=pid)
        if r is None:  # the worker failed before the flight (logged)
            goal.abort()
            return FlyPlan.Result(status=REFUSED, plan_id=pid, message="the flight did not start")
        if r.status == FlyPlan.Result.FINISHED:
            goal.succeed()
        elif r.status == FlyPlan.Result.CANCELLED and goal.is_cancel_requested:
            goal.canceled()
        else:
            goal.abort()
        return _fly_result(r)

    def _cancel_requested(self, goal: Any) -> bool:
        """The goal's cancel flag; False once a signal has shut the context down under it
        (the goal handle is gone; the worker ends the flight with its end action anyway)."""
        try:
            return self._live() and bool(goal.is_cancel_requested)
        except Exception:  # noqa: BLE001 - rclpy raises its RCLError once shut down
            if self.context.ok():
                raise
            return False

    # ---- outputs (the worker thread) ---------------------------------------------
    def _live(self) -> bool:
        """False once the context is shut down (a signal): publishing would raise, and the
        flight must still reach its end action, so outputs are dropped instead."""
        if self.context.ok():
            return True
        self.worker.stop.set()
        return False

    def _publish_pose(self, xyz: Any, yaw: float) -> None:
        if self._live():
            self.pose_pub.publish(convert.pose_msg(xyz, self.get_clock().now().to_msg(), yaw))

    def _emit(self, pose: Any, states: list, alice: list) -> None:
        if not self._live():
            return
        stamp = self.get_clock().now().to_msg()
        if pose is not None:
            self.pose_pub.publish(convert.pose_msg(pose[0], stamp, pose[1]))
        for s in states:
            self.state_pub.publish(convert.state_to_msg(s, stamp))
        for p in alice:
            self.alice_pub.publish(Float64(data=float(p)))

    def _publish_status(self, r: BridgeResult) -> None:
        if not self._live():
            return
        m = UploadStatus()
        m.header = convert.header(self.get_clock().now().to_msg())
        m.plan_id, m.url, m.success, m.message = r.plan_id, r.url, bool(r.success), r.message
        m.item_count, m.duration_s = int(r.item_count), float(r.duration_s)
        m.exported_files = list(r.exported_files)
        self.status_pub.publish(m)
        self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        if self._live():
            self.diag.publish(*self.core.diagnostic(time.monotonic()))

    def shutdown(self) -> None:
        """run_node's first step on the way out: the worker stops (a flight ends with its end
        action) before the node is destroyed."""
        self.worker.stop.set()

    def destroy_node(self) -> None:
        self.worker.close()
        super().destroy_node()


def _fly_result(r: BridgeResult) -> Any:
    """The FlyPlan result of a flight's BridgeResult (flight.json's figures; NaN if none)."""
    rep = r.flight_report

    def fig(side: str, key: str) -> float:
        v = (rep.get(side) or {}).get(key)
        return math.nan if v is None else float(v)
    err = rep.get("max_horizontal_error_m")
    return FlyPlan.Result(
        status=int(r.status), plan_id=r.plan_id, message=r.message,
        flown_expected_bps_hz=fig("flown", "expected_bps_hz"),
        flown_worst_bps_hz=fig("flown", "worst_bps_hz"),
        planned_expected_bps_hz=fig("planned", "expected_bps_hz"),
        planned_worst_bps_hz=fig("planned", "worst_bps_hz"),
        max_horizontal_error_m=math.nan if err is None else float(err),
        flight_files=list(r.exported_files))


def main(args: list[str] | None = None) -> int:
    from .runner import run_node

    # several threads: a FlyPlan goal blocks its executor thread for the whole flight, and
    # the plan subscription must still run (a plan sent mid-flight is refused at once)
    return run_node(MavlinkBridgeNode, NODE_NAME, args, threads=4)


if __name__ == "__main__":
    raise SystemExit(main())
