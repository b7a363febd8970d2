"""`planner` node: solves the mission and publishes the plan (``ros2 run uavjam_ros planner``).

Publishes (reliable, transient-local, depth 1, so a late joiner gets the current plan):
  /uavjam/plan  uavjam_msgs/Plan     /uavjam/path  nav_msgs/Path
and /diagnostics (diagnostic_msgs/DiagnosticArray). Subscribes /uav/state (UavState).
A fleet scenario (`uavs:`, K > 1) is solved whole; each vehicle's own plan
(``PlannerCore.vehicle_plans``) goes to /<id>/uavjam/plan and /<id>/uavjam/path (Plan.msg
carries one trajectory, so /uavjam/plan stays empty), replans from the mission start only.
Action ~/replan (uavjam_msgs/action/Replan): plan again, from the mission start with the
current parameters (an empty goal '{}'), or with ``from_current: true`` from where the UAV
will be a few slots from now, for the rest of the flight (the switch slot is chosen so that
the plan is ready before the UAV gets there; see ``PlannerCore.continuation``). Feedback:
the solver's iteration, objective and start; a cancel stops the solve at its next iteration
and keeps the current plan; the result: success, plan id and message.

Every accepted plan passes ``planfile.require_feasible``, is written atomically to
``plan_store_path`` and is republished from there after a restart. A failed solve keeps the
last good plan and is reported in diagnostics. Solving runs on the core's worker thread.

The logic lives in ``planner_core.PlannerCore`` (no ROS graph needed); this is the adapter.
"""
from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

from nav_msgs.msg import Path as PathMsg
from rclpy.action import ActionServer, CancelResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from uavjam_msgs.action import Replan
from uavjam_msgs.msg import Plan as PlanMsg
from uavjam_msgs.msg import UavState

from ..planfile import Plan, require_feasible
from ..scenario import DEFAULT_SCENARIO_PATH, ScenarioError, load_scenario
from . import convert
from .base import Diagnostics, Rejects, declare_settings, watch_parameters
from .convert import Diag
from .params import by_name, descriptor
from .planner_core import (NODE_NAME, PLAN_KEYS, PlanJob, PlannerCore, PlannerSettings,
                           planner_specs)

__all__ = ["NODE_NAME", "PlannerCore", "PlannerNode", "planner_specs", "main"]


class PlannerNode(Node):
    """Thin adapter: parameters, topics and the ~/replan action around PlannerCore."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        sf = self.declare_parameter("scenario_file", "",
                                    descriptor(by_name(planner_specs())["scenario_file"])).value
        self.scenario_path = Path(sf).expanduser() if sf else DEFAULT_SCENARIO_PATH
        base = load_scenario(self.scenario_path)  # ScenarioError: main() reports it
        specs = [s for s in planner_specs(base) if s.name != "scenario_file"]
        self.settings = declare_settings(self, PlannerSettings, specs, {"scenario_file": sf})
        v = self.settings
        log = self.get_logger()
        self.core = PlannerCore(base, v.plan_store_path, log=log.info, warn=log.warning,
                                error=log.error)
        bad = self._check(v)
        if bad:
            raise ScenarioError(bad)
        self.rejects = Rejects(log.warning)
        watch_parameters(self, lambda: self.settings, self._apply, self._check)

        latched = convert.latched_qos()
        self._vehicle_pubs: dict[str, tuple[Any, Any]] = {}
        self.plan_pub = self.create_publisher(PlanMsg, convert.PLAN_TOPIC, latched)
        self.path_pub = self.create_publisher(PathMsg, convert.PATH_TOPIC, latched)
        self.diag = Diagnostics(self, Diag.PLANNER_TASK, "uavjam_planner", self.rejects)
        self.create_subscription(UavState, convert.STATE_TOPIC, self._on_state,
                                 convert.state_qos(50))
        self._replan = ActionServer(self, Replan, "~/replan", self._execute_replan,
                                    cancel_callback=lambda goal: CancelResponse.ACCEPT,
                                    callback_group=ReentrantCallbackGroup())
        self.core.start_worker(self._publish_plan, self._publish_diagnostics)
        self._diag_timer = self.create_timer(v.diagnostics_period_s, self._publish_diagnostics)

        restored = self.core.restore() if v.restore_plan else None
        if restored is not None:
            self.core.note_restored(restored, v.objective)
            self._publish_plan(restored)
        elif v.plan_on_start:
            self.core.submit(PlanJob(False, v.as_dict()))
        self._publish_diagnostics()

    # -- parameters: checked on set, applied after ------------------------------------------
    def _check(self, v: Any) -> str | None:
        return self.core.check(v.as_dict(), {})

    def _apply(self, v: Any, names: set[str]) -> None:
        self.settings = v
        if "diagnostics_period_s" in names:
            self._diag_timer.cancel()
            self._diag_timer = self.create_timer(v.diagnostics_period_s,
                                                 self._publish_diagnostics)
        changed = names & set(PLAN_KEYS)
        if changed and v.replan_on_change:
            from_current = self.core.uav_flying()
            self.get_logger().info(f"{', '.join(sorted(changed))} changed: planning again"
                                   + (" from the current state" if from_current else ""))
            self.core.submit(PlanJob(from_current, v.as_dict()))

    # -- UAV state ------------------------------------------------------------------------
    def _on_state(self, msg: Any) -> None:
        self.rejects.take(convert.STATE_TOPIC, self._observe, msg)

    def _observe(self, msg: Any) -> None:
        self.core.observe(convert.state_from_msg(msg, time.monotonic()))

    # -- the ~/replan action ----------------------------------------------------------------
    def _execute_replan(self, goal: Any) -> Any:
        """Runs on an executor thread: submit the job, relay its progress, wait for it."""
        def feedback(info: Any) -> None:
            obj = float(getattr(info, "objective_bps_hz", math.nan))
            goal.publish_feedback(Replan.Feedback(
                iteration=max(int(getattr(info, "iteration", 0) or 0), 0),
                objective_bps_hz=obj, start=str(getattr(info, "start", ""))))

        job = self.core.submit(PlanJob(bool(goal.request.from_current),
                                       self.settings.as_dict(), feedback,
                                       lambda: goal.is_cancel_requested))
        while not job.done.wait(0.2):
            if self.core.stopping():
                goal.abort()
                return Replan.Result(success=False, message="planner shutting down")
        out = job.outcome
        plan_id = convert.plan_id_of(out.plan) if out.ok and out.plan is not None else ""
        if goal.is_cancel_requested and not out.ok:
            goal.canceled()
        elif out.ok:
            goal.succeed()
        else:
            goal.abort()
        return Replan.Result(success=out.ok, plan_id=plan_id, message=out.message)

    # -- outputs --------------------------------------------------------------------------
    def _publish_plan(self, plan: Plan) -> None:
        stamp = self.get_clock().now().to_msg()
        require_feasible(plan)  # never publish a plan that fails the check
        vehicles = self.core.vehicle_plans(plan)
        if not vehicles:
            self.plan_pub.publish(convert.plan_to_msg(plan, stamp))
            self.path_pub.publish(convert.path_msg(plan, stamp))
        # a fleet: Plan.msg carries one trajectory, so each vehicle's plan goes to its own
        # namespace (/<id>/uavjam/plan, /<id>/uavjam/path) and nothing to /uavjam/plan
        for vid, vp in vehicles:
            if vid not in self._vehicle_pubs:
                self._vehicle_pubs[vid] = tuple(
                    self.create_publisher(t, convert.topic_in(vid, name), convert.latched_qos())
                    for t, name in ((PlanMsg, convert.PLAN_TOPIC), (PathMsg, convert.PATH_TOPIC)))
            plan_pub, path_pub = self._vehicle_pubs[vid]
            plan_pub.publish(convert.plan_to_msg(vp, stamp))
            path_pub.publish(convert.path_msg(vp, stamp))

    def _publish_diagnostics(self) -> None:
        self.diag.publish(*self.core.diagnostic())

    def shutdown(self) -> None:
        self.core.stop_worker()


def main(args: list[str] | None = None) -> int:
    from .runner import run_node

    return run_node(PlannerNode, NODE_NAME, args, threads=4)


if __name__ == "__main__":
    raise SystemExit(main())
