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

The logic lives in ``PlannerCore`` (no ROS graph needed); ``PlannerNode`` is the adapter.
"""
from __future__ import annotations

import math
import queue
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .. import baselines, metrics
from ..planfile import InfeasiblePlanError, Plan, PlanFileError, read_plan, require_feasible, write_plan
from ..scenario import DEFAULT_SCENARIO_PATH, Scenario, ScenarioError, load_scenario
from . import convert
from .params import ParamSpec, by_name, check_value, declare_all, plain

NODE_NAME = "planner"
SOLVER_OBJECTIVES = ("expected", "worst", "known", "paper")
BASELINE_OBJECTIVES = ("straight", "hover")
OBJECTIVES = SOLVER_OBJECTIVES + BASELINE_OBJECTIVES
DEFAULT_STORE = "~/.ros/uavjam/plan.json"

#: Scenario values the planner exposes as parameters (name, min, max, description).
SCENARIO_PARAMS: tuple[tuple[str, float, float, str], ...] = (
    ("flight_time_s", 1.0, 36000.0, "Flight time T [s]; a whole number of slots."),
    ("slot_s", 0.01, 60.0, "Slot length delta [s]."),
    ("max_speed_mps", 0.1, 100.0, "Maximum UAV speed V [m/s]."),
    ("altitude_m", 1.0, 10000.0, "UAV altitude H [m]."),
    ("beta0_db", 0.0, 200.0, "Reference SNR at 1 m per watt [dB]."),
    ("path_loss_exponent", 1.0, 8.0, "Ground path-loss exponent psi."),
    ("eve_mean_gain_db", -50.0, 100.0, "Eve's mean channel gain y_e of the paper model [dB]."),
    ("uav_power_avg_dbm", -50.0, 50.0, "UAV average jamming power [dBm]."),
    ("uav_power_peak_dbm", -50.0, 60.0, "UAV peak jamming power [dBm]."),
    ("source_power_avg_dbm", -50.0, 60.0, "Alice's average power [dBm]."),
    ("source_power_peak_dbm", -50.0, 70.0, "Alice's peak power [dBm]."),
    ("ellipse_a_m", 1.0, 100000.0, "Coverage ellipse parameter a [m]."),
    ("guard_bob_m", 0.0, 10000.0, "Guard radius around Bob where Eve is assumed absent [m]."),
    ("guard_alice_m", 0.0, 10000.0, "Guard radius around Alice where Eve is assumed absent [m]."),
    ("rel_tol", 1e-12, 1.0, "Stopping rule theta: relative change of the objective."),
    ("max_iterations", 1, 100000, "Stopping rule m_max: iterations of Algorithm 1."),
    ("opt_sample_points", 10, 1000000, "Points of Eve's region the optimizer uses."),
    ("eval_grid_spacing_m", 0.1, 1000.0, "Spacing of the evaluation grid [m] (>= 10,000 points)."),
)
POINT_PARAMS: tuple[tuple[str, str], ...] = (
    ("uav_start_m", "UAV start q0 [x, y] in metres (x east, y north, Alice at origin)."),
    ("uav_end_m", "UAV end qf [x, y] in metres."),
)
SCENARIO_KEYS = tuple(n for n, *_ in SCENARIO_PARAMS) + tuple(n for n, _ in POINT_PARAMS)
#: Parameters whose change means the plan is out of date.
PLAN_KEYS = SCENARIO_KEYS + ("objective", "eve_x_m", "eve_y_m")


def planner_specs(base: Scenario | None = None) -> list[ParamSpec]:
    """The planner's parameters; scenario values default to those of `base` (the file)."""
    base = base or Scenario()
    specs = [
        ParamSpec("scenario_file", "", "Scenario YAML file; empty means Table I "
                  f"({DEFAULT_SCENARIO_PATH.name}). Read at start-up only.", read_only=True),
        ParamSpec("objective", "expected", "What to maximize: the solver's objectives or a "
                  "baseline (no optimization).", choices=OBJECTIVES),
        ParamSpec("eve_x_m", 150.0, "Eve's x for the `known` and `hover` objectives [m].",
                  -100000.0, 100000.0),
        ParamSpec("eve_y_m", 250.0, "Eve's y for the `known` and `hover` objectives [m].",
                  -100000.0, 100000.0),
    ]
    for name, lo, hi, text in SCENARIO_PARAMS:
        v = getattr(base, name)
        default = int(v) if isinstance(lo, int) and not isinstance(lo, bool) else float(v)
        specs.append(ParamSpec(name, default, text + " Overrides the scenario file.", lo, hi))
    for name, text in POINT_PARAMS:
        specs.append(ParamSpec(name, [float(x) for x in getattr(base, name)],
                               text + " Overrides the scenario file.", -100000.0, 100000.0,
                               length=2))
    specs += [
        ParamSpec("plan_store_path", DEFAULT_STORE, "Where each accepted plan is written "
                  "(atomically); republished from there after a restart.", read_only=True),
        ParamSpec("restore_plan", True, "At start-up, republish the plan in plan_store_path.",
                  read_only=True),
        ParamSpec("plan_on_start", True, "At start-up, solve when no stored plan was restored.",
                  read_only=True),
        ParamSpec("replan_on_change", True, "Plan again when a planning parameter changes "
                  "(from the current state if the UAV is flying)."),
        ParamSpec("replan_lead_slots", 0, "Slots between the UAV's current slot and the "
                  "switch to a plan from ~/replan_from_current; 0 = estimate from the solve "
                  "time and the UAV's time scale.", 0, 1000000),
        ParamSpec("diagnostics_period_s", 1.0, "Period of /diagnostics [s].", 0.05, 3600.0),
    ]
    return specs


class SolveFailed(RuntimeError):
    """A solve did not give an acceptable plan; the message says why (one line)."""


@dataclass
class UavObservation:
    slot: int
    t_s: float
    xy_m: np.ndarray
    plan_id: str
    finished: bool
    holding: bool
    wall_s: float                 # when it was received (monotonic clock)
    stamp_s: float | None = None  # the simulator's header stamp (ROS time)


@dataclass
class SolveRequest:
    scenario: Scenario
    objective: str
    eve_xy_m: np.ndarray | None = None
    flight_offset_s: float = 0.0
    parent_plan_id: str = ""
    switch_flight_slot: int | None = None   # continuation: the UAV must not have passed it
    reason: str = "replan"


@dataclass
class SolveOutcome:
    ok: bool
    message: str
    plan: Plan | None = None
    wall_s: float = 0.0


class PlannerCore:
    """Everything the planner does except talking to ROS."""

    HISTORY = 32

    def __init__(self, base: Scenario, store_path: str | Path,
                 log: Callable[[str], None] = print, warn: Callable[[str], None] = print) -> None:
        self.base = base
        self.store_path = Path(store_path).expanduser()
        self.log, self.warn = log, warn
        self.current: Plan | None = None
        self.plans: OrderedDict[str, Plan] = OrderedDict()
        self.uav: UavObservation | None = None
        self._rate_samples: list[tuple[float, float]] = []
        self.solve_wall_s: dict[str, float] = {}
        self.last_outcome: SolveOutcome | None = None
        self.last_error = ""
        self.solving = ""
        self.progress: dict[str, Any] = {}
        self.lock = threading.RLock()

    # ---- parameters -> scenario -----------------------------------------------------------
    def scenario_for(self, values: dict[str, Any]) -> Scenario:
        """The scenario file with the parameter overrides (ScenarioError if invalid)."""
        changes = {k: plain(values[k]) for k in SCENARIO_KEYS if k in values}
        return self.base.replace(**changes)

    def check(self, values: dict[str, Any], specs: dict[str, ParamSpec]) -> str | None:
        """Reason the parameter set is unacceptable, or None."""
        for name, v in values.items():
            spec = specs.get(name)
            if spec is not None:
                why = check_value(spec, plain(v))
                if why:
                    return why
        try:
            self.scenario_for(values)
        except ScenarioError as e:
            return str(e)
        return None

    @staticmethod
    def eve_of(values: dict[str, Any]) -> np.ndarray:
        return np.array([float(values["eve_x_m"]), float(values["eve_y_m"])])

    # ---- solving --------------------------------------------------------------------------
    def solve(self, req: SolveRequest, progress: Callable[[Any], None] | None = None,
              should_stop: Callable[[], bool] | None = None) -> Plan:
        """Solve, evaluate and check one request; raise SolveFailed with the reason."""
        sc = req.scenario
        t0 = time.perf_counter()
        fun = None
        if req.objective == "straight":
            plan = baselines.straight(sc)
        elif req.objective == "hover":
            plan = baselines.hover(sc, req.eve_xy_m if req.eve_xy_m is not None else
                                   np.array(sc.eve_candidates_m[0][:2]))
        elif req.objective in SOLVER_OBJECTIVES:
            from .. import solver

            kw: dict[str, Any] = {"progress": progress, "should_stop": should_stop}
            if req.objective == "known":
                kw["eve_xy_m"] = req.eve_xy_m
            try:
                res = solver.solve(sc, req.objective, **kw)
            except (ScenarioError, ValueError, ArithmeticError) as e:
                raise SolveFailed(f"solver raised {type(e).__name__}: {e}") from None
            if not res.success:
                raise SolveFailed(f"solver failed: {res.message}")
            plan, fun = res.plan, res.fun
        else:
            raise SolveFailed(f"unknown objective {req.objective!r}")
        if should_stop is not None and should_stop():
            raise SolveFailed("solve cancelled")
        try:
            require_feasible(plan)
        except InfeasiblePlanError as e:
            raise SolveFailed(f"rejected: {e}") from None
        m = dict(plan.metrics or {})
        if "expected_bps_hz" not in m or "worst_bps_hz" not in m:
            ev = metrics.evaluate_plan(plan, exact=False)
            ev["objective_bps_hz"] = m.get("objective_bps_hz", fun)
            m.update({k: v for k, v in ev.items() if k not in m or m[k] is None})
        if m.get("objective_bps_hz") is None:
            m["objective_bps_hz"] = fun if fun is not None else m["expected_bps_hz"]
        plan.metrics = m
        wall = time.perf_counter() - t0
        if not plan.solve_s:
            plan.solve_s = wall
        plan.extra[convert.OFFSET_KEY] = float(req.flight_offset_s)
        plan.extra[convert.PARENT_KEY] = req.parent_plan_id
        plan.extra["reason"] = req.reason
        plan.extra[convert.PLAN_ID_KEY] = convert.new_plan_id(plan)
        self.solve_wall_s[req.objective] = wall
        return plan

    def accept(self, plan: Plan) -> None:
        """Persist (atomically; raises on failure) and make `plan` the current plan."""
        write_plan(self.store_path, plan)  # checks the constraints again
        with self.lock:
            self.current = plan
            self._remember(plan)

    def _remember(self, plan: Plan) -> None:
        pid = convert.plan_id_of(plan)
        self.plans[pid] = plan
        self.plans.move_to_end(pid)
        while len(self.plans) > self.HISTORY:
            self.plans.popitem(last=False)

    def restore(self) -> Plan | None:
        """The stored plan, if there is one that passes the checks."""
        if not self.store_path.exists():
            return None
        try:
            plan = read_plan(self.store_path)
            require_feasible(plan)
        except (PlanFileError, InfeasiblePlanError) as e:
            self.last_error = f"stored plan not used: {e}"
            self.warn(self.last_error)
            return None
        if not convert.plan_id_of(plan):
            plan.extra[convert.PLAN_ID_KEY] = convert.new_plan_id(plan, salt="restored")
        with self.lock:
            self.current = plan
            self._remember(plan)
        return plan

    # ---- the UAV --------------------------------------------------------------------------
    def observe(self, obs: UavObservation) -> None:
        with self.lock:
            self.uav = obs
            if obs.holding or obs.finished:
                self._rate_samples.clear()
                return
            # stamps, not receipt times: a burst of transient-local history has the
            # simulator's own timing
            self._rate_samples.append((obs.wall_s if obs.stamp_s is None else obs.stamp_s, obs.t_s))
            del self._rate_samples[:-20]

    def flight_rate(self) -> float:
        """Flight seconds per wall second (the simulator's time scale), 1.0 if unknown."""
        with self.lock:
            s = list(self._rate_samples)
        if len(s) >= 2 and s[-1][0] > s[0][0]:
            r = (s[-1][1] - s[0][1]) / (s[-1][0] - s[0][0])
            if r > 0 and math.isfinite(r):
                return r
        return 1.0

    def uav_flying(self) -> bool:
        with self.lock:
            u = self.uav
        return bool(u is not None and not u.finished and not u.holding and u.plan_id in self.plans
                    and time.monotonic() - u.wall_s < 5.0)

    def auto_lead_slots(self, objective: str, slot_s: float) -> int:
        est = self.solve_wall_s.get(objective, 0.2 if objective in BASELINE_OBJECTIVES else 5.0)
        lead_s = self.flight_rate() * (2.0 * est + 1.0)
        return max(3, int(math.ceil(lead_s / slot_s)))

    def continuation(self, values: dict[str, Any], lead_slots: int) -> SolveRequest:
        """A request for the rest of the flight, from the UAV's position `lead_slots` ahead.

        The UAV is in flight slot k (last reported); it switches to the new plan after flight
        slot K = k + lead, at the position q[K] of the plan it flies, which is the new plan's
        q0; the new plan has the slots that remain until the flight's end time.
        """
        with self.lock:
            u = self.uav
            if u is None:
                raise SolveFailed("no UAV state received on /uav/state yet")
            if u.finished or u.holding:
                raise SolveFailed("the UAV is not flying (finished or holding); use ~/replan")
            flown = self.plans.get(u.plan_id)
        if flown is None:
            raise SolveFailed(f"the UAV flies plan {u.plan_id!r}, which this planner does not know")
        slot_s = flown.slot_s
        first = int(round(convert.flight_offset_of(flown) / slot_s))
        k_switch = u.slot + max(1, int(lead_slots))
        j = k_switch - first
        remaining = flown.n_slots - 1 - j
        if remaining < 2:
            raise SolveFailed(f"too close to the end of the flight to replan (switch at flight "
                              f"slot {k_switch}, {max(remaining, 0)} slots would remain)")
        start = flown.q_xy_m[j]
        try:
            sc = self.scenario_for(values).replace(
                slot_s=slot_s, flight_time_s=remaining * slot_s,
                uav_start_m=[float(start[0]), float(start[1])])
        except ScenarioError as e:
            raise SolveFailed(f"cannot replan from the current state: {e}") from None
        return SolveRequest(sc, str(values["objective"]), self.eve_of(values),
                            flight_offset_s=(k_switch + 1) * slot_s, parent_plan_id=u.plan_id,
                            switch_flight_slot=k_switch, reason="replan_from_current")

    def still_in_time(self, req: SolveRequest) -> bool:
        """True if the UAV has not yet reached the switch slot of a continuation."""
        if req.switch_flight_slot is None:
            return True
        with self.lock:
            u = self.uav
        return (u is not None and u.plan_id == req.parent_plan_id and not u.finished
                and u.slot < req.switch_flight_slot - 1)

    # ---- diagnostics ----------------------------------------------------------------------
    def diagnostic(self) -> tuple[int, str, dict[str, str]]:
        """(level 0/1/2, message, key values) of the planner's state."""
        with self.lock:
            cur, out, err = self.current, self.last_outcome, self.last_error
            solving, prog = self.solving, dict(self.progress)
        kv: dict[str, str] = {}
        if cur is not None:
            m = cur.metrics or {}
            kv.update(plan_id=convert.plan_id_of(cur), objective=cur.objective,
                      slots=str(cur.n_slots), slot_s=f"{cur.slot_s:g}",
                      expected_bps_hz=f"{m.get('expected_bps_hz', float('nan')):.6g}",
                      worst_bps_hz=f"{m.get('worst_bps_hz', float('nan')):.6g}",
                      flight_offset_s=f"{convert.flight_offset_of(cur):g}",
                      plan_store_path=str(self.store_path))
        kv["solving"] = solving or "no"
        kv.update({f"progress_{k}": str(v) for k, v in prog.items()})
        if out is not None:
            kv["last_solve"] = "ok" if out.ok else "failed"
            kv["last_solve_message"] = out.message
            kv["last_solve_wall_s"] = f"{out.wall_s:.3f}"
        kv["last_error"] = err
        if cur is None:
            level = 2 if err else 1
            msg = f"no plan: {err}" if err else ("solving" if solving else "no plan yet")
        elif out is not None and not out.ok:
            level, msg = 1, f"last solve failed, keeping plan {convert.plan_id_of(cur)}: {out.message}"
        else:
            level = 0
            msg = f"plan {convert.plan_id_of(cur)} ({cur.objective})" + (" ; solving" if solving else "")
        return level, msg, kv


def summary_line(plan: Plan) -> str:
    m = plan.metrics or {}
    return (f"plan {convert.plan_id_of(plan)}: {plan.objective}, {plan.n_slots} slots, expected "
            f"{m.get('expected_bps_hz', float('nan')):.6f}, worst "
            f"{m.get('worst_bps_hz', float('nan')):.6f} bps/Hz, {plan.iterations} iterations, "
            f"{plan.solve_s:.2f} s")


# ======================================================================================
# ROS adapter
# ======================================================================================
@dataclass
class _Job:
    kind: str                      # "replan" or "from_current"
    values: dict[str, Any]
    done: threading.Event = field(default_factory=threading.Event)
    outcome: SolveOutcome | None = None


def _make_node_class() -> type:
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from nav_msgs.msg import Path as PathMsg
    from rcl_interfaces.msg import SetParametersResult
    from rclpy.callback_groups import ReentrantCallbackGroup
    from rclpy.node import Node
    from std_srvs.srv import Trigger
    from uavjam_msgs.msg import Plan as PlanMsg
    from uavjam_msgs.msg import UavState

    class PlannerNode(Node):
        """Thin adapter: parameters, topics and services around PlannerCore."""

        def __init__(self, **kwargs: Any) -> None:
            super().__init__(NODE_NAME, **kwargs)
            sf = self.declare_parameter("scenario_file", "", _descriptor_of("scenario_file")).value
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
            self.add_on_set_parameters_callback(self._on_set_parameters)

            latched = convert.latched_qos()
            self.plan_pub = self.create_publisher(PlanMsg, convert.PLAN_TOPIC, latched)
            self.path_pub = self.create_publisher(PathMsg, convert.PATH_TOPIC, latched)
            self.diag_pub = self.create_publisher(DiagnosticArray, convert.DIAGNOSTICS_TOPIC, 10)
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
                self.get_logger().info(f"restored {summary_line(restored)} from {self.core.store_path}")
                if restored.objective != self.get_parameter("objective").value:
                    self.get_logger().warning(
                        f"the stored plan was made for objective {restored.objective!r}; "
                        "call ~/replan to plan for the current parameters")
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
                return SetParametersResult(successful=False, reason=why)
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
            return SetParametersResult(successful=True, reason="")

        # -- UAV state ---------------------------------------------------------------------
        def _on_state(self, msg: Any) -> None:
            self.core.observe(UavObservation(int(msg.slot), float(msg.t_s),
                                             np.array([msg.position.x, msg.position.y]),
                                             msg.plan_id, bool(msg.finished), bool(msg.holding),
                                             time.monotonic(), convert.stamp_to_s(msg.header.stamp)))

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
            it = getattr(info, "iteration", "?")
            obj = getattr(info, "objective_bps_hz", float("nan"))
            rel = getattr(info, "rel_change", float("nan"))
            start = getattr(info, "start", "")
            self.core.progress = {"iteration": it, "objective_bps_hz": f"{obj:.6g}",
                                  "rel_change": f"{rel:.3g}", "start": start}
            self.get_logger().info(f"{self.core.solving}: {start} iteration {it}, objective "
                                   f"{obj:.6f} bps/Hz, relative change {rel:.3g}")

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
            lead = int(values.get("replan_lead_slots") or 0)
            for attempt in range(4):
                slot_s = self._flown_slot_s()
                # after a miss the automatic lead uses the solve time just measured
                n_lead = lead * (2 ** attempt) if lead else int(math.ceil(
                    self.core.auto_lead_slots(str(values["objective"]), slot_s) * (1 + 0.5 * attempt)))
                req = self.core.continuation(values, n_lead)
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

        def _flown_slot_s(self) -> float:
            u = self.core.uav
            p = self.core.plans.get(u.plan_id) if u is not None else None
            return p.slot_s if p is not None else self.core.base.slot_s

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
            level, message, kv = self.core.diagnostic()
            st = DiagnosticStatus(level=bytes([level]), name=f"uavjam: {self.get_name()}",
                                  message=message, hardware_id="uavjam_planner",
                                  values=[KeyValue(key=k, value=str(v)) for k, v in kv.items()])
            arr = DiagnosticArray()
            arr.header.stamp = self.get_clock().now().to_msg()
            arr.status = [st]
            try:
                self.diag_pub.publish(arr)
            except Exception:  # noqa: BLE001 - publisher gone at shutdown
                pass

        def shutdown(self) -> None:
            self._stop.set()
            self._jobs.put(None)
            self._worker.join(timeout=5.0)

    return PlannerNode


def _descriptor_of(name: str) -> Any:
    from .params import descriptor

    return descriptor(by_name(planner_specs())[name])


def main(args: list[str] | None = None) -> int:
    from .runner import run_node

    return run_node(_make_node_class, NODE_NAME, args, threads=4)


if __name__ == "__main__":
    raise SystemExit(main())
