"""`planner` node: solves the mission and publishes the plan (``ros2 run uavjam_ros planner``).

Publishes (reliable, transient-local, depth 1, so a late joiner gets the current plan):
  /uavjam/plan  uavjam_msgs/Plan     /uavjam/path  nav_msgs/Path
and /diagnostics (diagnostic_msgs/DiagnosticArray). Subscribes /uav/state (UavState).
Services: ~/replan (std_srvs/Trigger): plan again from the mission start with the current
parameters; ~/replan_from_current (std_srvs/Trigger): plan again from where the UAV will be
a few slots from now, for the rest of the flight (the switch slot is chosen so that the plan
is ready before the UAV gets there; see ``PlannerCore.continuation``).

Every accepted plan passes ``planfile.require_feasible``, is written atomically to
``plan_store_path`` and is republished from there after a restart. A failed solve keeps the
last good plan and is reported in diagnostics. Solving runs on a worker thread.

The logic lives in ``planner_core.PlannerCore`` (no ROS graph needed); this is the adapter.
"""
from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InfeasiblePlanError, SolveFailed
from ..planfile import Plan, require_feasible
from ..scenario import DEFAULT_SCENARIO_PATH, ScenarioError, load_scenario
from . import convert
from .base import Diagnostics, Rejects, set_result
from .convert import Diag
from .params import by_name, declare_all, descriptor, plain
from .planner_core import (NODE_NAME, PLAN_KEYS, PlannerCore, SolveOutcome,
                           SolveRequest, planner_specs, summary_line)

__all__ = ["NODE_NAME", "PlannerCore", "planner_specs", "main"]


@dataclass
class _Job:
    kind: str                      # "replan" or "from_current"
    values: dict[str, Any]
    done: threading.Event = field(default_factory=threading.Event)
    outcome: SolveOutcome | None = None


def _make_node_class() -> type:
    from nav_msgs.msg import Path as PathMsg
    from rclpy.callback_groups import ReentrantCallbackGroup
    from rclpy.node import Node
    from std_srvs.srv import Trigger
    from uavjam_msgs.msg import Plan as PlanMsg
    from uavjam_msgs.msg import UavState

    class PlannerNode(Node):
        """Thin adapter: parameters, topics and services around PlannerCore."""

        def __init__(self, **kwargs: Any) -> None:
            super().__init__(NODE_NAME, **kwargs)
            sf = self.declare_parameter("scenario_file", "",
                                        descriptor(by_name(planner_specs())["scenario_file"])).value
            self.scenario_path = Path(sf).expanduser() if sf else DEFAULT_SCENARIO_PATH
            base = load_scenario(self.scenario_path)  # ScenarioError: main() reports it
            self.specs = [s for s in planner_specs(base) if s.name != "scenario_file"]
            self.spec_by_name = by_name(planner_specs(base))
            declare_all(self, self.specs)
            self.core = PlannerCore(base, self.get_parameter("plan_store_path").value,
                                    log=self.get_logger().info, warn=self.get_logger().warning)
            bad = self.core.check(self._values(), self.spec_by_name)
            if bad:
                raise ScenarioError(bad)
            self.rejects = Rejects(self.get_logger().warning)
            self.add_on_set_parameters_callback(self._on_set_parameters)

            latched = convert.latched_qos()
            self.plan_pub = self.create_publisher(PlanMsg, convert.PLAN_TOPIC, latched)
            self.path_pub = self.create_publisher(PathMsg, convert.PATH_TOPIC, latched)
            self.diag = Diagnostics(self, Diag.PLANNER_TASK, "uavjam_planner", self.rejects)
            self.create_subscription(UavState, convert.STATE_TOPIC, self._on_state,
                                     convert.state_qos(50))
            group = ReentrantCallbackGroup()
            self.create_service(Trigger, "~/replan", self._srv_replan, callback_group=group)
            self.create_service(Trigger, "~/replan_from_current", self._srv_from_current,
                                callback_group=group)
            self._jobs: "queue.Queue[_Job | None]" = queue.Queue()
            self._stop = threading.Event()
            self._worker = threading.Thread(target=self._work, name="planner-solver", daemon=True)
            self._worker.start()
            self._diag_timer = self.create_timer(
                float(self.get_parameter("diagnostics_period_s").value), self._publish_diagnostics)

            restored = self.core.restore() if self.get_parameter("restore_plan").value else None
            if restored is not None:
                self.core.note_restored(restored, self.get_parameter("objective").value)
                self._publish_plan(restored)
            elif self.get_parameter("plan_on_start").value:
                self._jobs.put(_Job("replan", self._values()))
            self._publish_diagnostics()

        # -- parameters ------------------------------------------------------------------
        def _values(self) -> dict[str, Any]:
            return {s.name: plain(self.get_parameter(s.name).value) for s in self.specs}

        def _on_set_parameters(self, params: list[Any]) -> Any:
            values = self._values()
            for p in params:
                values[p.name] = plain(p.value)
            why = self.core.check(values, self.spec_by_name)
            if why:
                self.get_logger().warning(f"rejected parameters: {why}")
                return set_result(why)
            if "diagnostics_period_s" in {p.name for p in params}:
                self._diag_timer.cancel()
                self._diag_timer = self.create_timer(float(values["diagnostics_period_s"]),
                                                     self._publish_diagnostics)
            changed = {p.name for p in params} & set(PLAN_KEYS)
            if changed and values["replan_on_change"]:
                kind = "from_current" if self.core.uav_flying() else "replan"
                self.get_logger().info(f"{', '.join(sorted(changed))} changed: planning again"
                                       + (" from the current state" if kind == "from_current" else ""))
                self._jobs.put(_Job(kind, values))
            return set_result(None)

        # -- UAV state ---------------------------------------------------------------------
        def _on_state(self, msg: Any) -> None:
            self.rejects.take(convert.STATE_TOPIC, self._observe, msg)

        def _observe(self, msg: Any) -> None:
            self.core.observe(convert.state_from_msg(msg, time.monotonic()))

        # -- services ----------------------------------------------------------------------
        def _run_and_wait(self, kind: str, response: Any) -> Any:
            job = _Job(kind, self._values())
            self._jobs.put(job)
            while not job.done.wait(0.5):
                if self._stop.is_set():
                    response.success, response.message = False, "planner shutting down"
                    return response
            assert job.outcome is not None
            response.success, response.message = job.outcome.ok, job.outcome.message
            return response

        def _srv_replan(self, request: Any, response: Any) -> Any:
            return self._run_and_wait("replan", response)

        def _srv_from_current(self, request: Any, response: Any) -> Any:
            return self._run_and_wait("from_current", response)

        # -- worker ------------------------------------------------------------------------
        def _work(self) -> None:
            while not self._stop.is_set():
                job = self._jobs.get()
                if job is None:
                    break
                t0 = time.perf_counter()
                try:
                    plan = (self._plan_from_current(job.values) if job.kind == "from_current"
                            else self._plan_fresh(job.values))
                    out = SolveOutcome(True, summary_line(plan), plan, time.perf_counter() - t0)
                    self.core.last_error = ""
                except SolveFailed as e:
                    out = SolveOutcome(False, str(e), None, time.perf_counter() - t0)
                    self.core.last_error = str(e)
                    self.get_logger().error(f"solve failed ({job.kind}): {e}; keeping the last plan")
                except Exception as e:  # noqa: BLE001 - a bug must not kill the worker
                    out = SolveOutcome(False, f"{type(e).__name__}: {e}", None, time.perf_counter() - t0)
                    self.core.last_error = out.message
                    self.get_logger().error(f"solve crashed ({job.kind}): {out.message}")
                finally:
                    self.core.solving = ""
                self.core.last_outcome = out
                job.outcome = out
                job.done.set()
                self._publish_diagnostics()

        def _progress(self, info: Any) -> None:
            self.get_logger().info(self.core.note_progress(info))

        def _solve(self, req: SolveRequest) -> Plan:
            self.core.solving = (f"solving {req.objective} ({req.reason}, "
                                 f"{req.scenario.n_slots} slots)")
            self.core.progress = {}
            self._publish_diagnostics()
            self.get_logger().info(self.core.solving)
            return self.core.solve(req, progress=self._progress, should_stop=self._stop.is_set)

        def _plan_fresh(self, values: dict[str, Any]) -> Plan:
            try:
                sc = self.core.scenario_for(values)
            except ScenarioError as e:
                raise SolveFailed(str(e)) from None
            plan = self._solve(SolveRequest(sc, str(values["objective"]), self.core.eve_of(values)))
            self._accept(plan)
            return plan

        def _plan_from_current(self, values: dict[str, Any]) -> Plan:
            for attempt in range(4):
                req = self.core.continuation(values, self.core.lead_for(values, attempt))
                self.get_logger().info(
                    f"replan from current: UAV in flight slot {self.core.uav.slot if self.core.uav else '?'}, "
                    f"switch after flight slot {req.switch_flight_slot} at "
                    f"({req.scenario.uav_start_m[0]:.2f}, {req.scenario.uav_start_m[1]:.2f}), "
                    f"{req.scenario.n_slots} slots left")
                plan = self._solve(req)
                if self.core.still_in_time(req):
                    self._accept(plan)
                    return plan
                self.get_logger().warning(f"the UAV passed flight slot {req.switch_flight_slot} "
                                          "while solving; trying again with a longer lead")
            raise SolveFailed("the UAV kept passing the switch slot while solving; "
                              "set replan_lead_slots larger")

        def _accept(self, plan: Plan) -> None:
            try:
                self.core.accept(plan)
            except (OSError, InfeasiblePlanError) as e:
                raise SolveFailed(f"plan not accepted: {e}") from None
            self.get_logger().info(f"accepted {summary_line(plan)}; written to {self.core.store_path}")
            self._publish_plan(plan)

        def _publish_plan(self, plan: Plan) -> None:
            stamp = self.get_clock().now().to_msg()
            require_feasible(plan)  # never publish a plan that fails the check
            self.plan_pub.publish(convert.plan_to_msg(plan, stamp))
            self.path_pub.publish(convert.path_msg(plan, stamp))

        def _publish_diagnostics(self) -> None:
            self.diag.publish(*self.core.diagnostic())

        def shutdown(self) -> None:
            self._stop.set()
            self._jobs.put(None)
            self._worker.join(timeout=5.0)

    return PlannerNode


def main(args: list[str] | None = None) -> int:
    from .runner import run_node

    return run_node(_make_node_class, NODE_NAME, args, threads=4)


if __name__ == "__main__":
    raise SystemExit(main())
