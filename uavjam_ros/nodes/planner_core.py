"""The planner without ROS (``PlannerCore``): parameters -> scenario, make_plan, accept and
persist, restore, continuation requests, diagnostics. ``planner_node`` is its adapter."""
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

from .. import objectives, planning, prior
from ..errors import InfeasiblePlanError, PlanFileError, SolveFailed, UsageError
from ..planfile import Plan, read_plan, require_feasible, write_plan
from ..scenario import DEFAULT_SCENARIO_PATH, MAX_OPT_SAMPLE_POINTS, Scenario, ScenarioError
from . import convert
from .convert import Diag, StateSample
from .params import ParamSpec, check_value, plain, settings_type

NODE_NAME = "planner"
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
    ("opt_sample_points", 10, MAX_OPT_SAMPLE_POINTS, "Points of Eve's region the optimizer uses."),
    ("eval_grid_spacing_m", 0.1, 1000.0, "Spacing of the evaluation grid [m] (>= 10,000 points)."),
    ("alpha", 0.0, 1.0, "CVaR level in (0, 1]: the `cvar` objective and figures average the "
     "secrecy over the worst alpha share of Eve's region (1 = expected)."),
    ("s_min", 0.0, 100.0, "Secrecy a point of Eve's region needs to count as covered, > 0 "
     "[bit/s/Hz] (the `coverage` objective and figures)."),
)
POINT_PARAMS: tuple[tuple[str, str], ...] = (
    ("uav_start_m", "UAV start q0 [x, y] in metres (x east, y north, Alice at origin)."),
    ("uav_end_m", "UAV end qf [x, y] in metres."),
)
SCENARIO_KEYS = tuple(n for n, *_ in SCENARIO_PARAMS) + tuple(n for n, _ in POINT_PARAMS)
#: The prior over Eve's position, as one line (prior.parse); it sets the scenario's
#: eve_prior* keys.
PRIOR_PARAM = "prior"
#: Parameters whose change means the plan is out of date.
PLAN_KEYS = SCENARIO_KEYS + ("objective", "eve_x_m", "eve_y_m", PRIOR_PARAM, "speed_margin")


def planner_specs(base: Scenario | None = None) -> list[ParamSpec]:
    """The planner's parameters; scenario values default to those of `base` (the file)."""
    base = base or Scenario()
    specs = [
        ParamSpec("scenario_file", "", "Scenario YAML file; empty means Table I "
                  f"({DEFAULT_SCENARIO_PATH.name}). Read at start-up only.", read_only=True),
        ParamSpec("objective", objectives.Objective.EXPECTED.value,
                  "What to maximize: the solver's objectives or a baseline (no optimization).",
                  choices=tuple(objectives.ALL)),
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
    specs.append(ParamSpec(PRIOR_PARAM, prior.spec(base), "Prior over Eve's position, one "
                           "line: uniform | gaussian(x=X, y=Y, sigma=S) (metres, truncated to "
                           "E) | mixture(W*gaussian(...) + W*gaussian(...)) | grid(FILE.csv) "
                           "(rows x_m,y_m,weight). Weights the expected, cvar and coverage "
                           "objectives and figures. Overrides the scenario file."))
    specs.append(ParamSpec("speed_margin", 0.0, "Plan at the design speed max_speed_mps / "
                           "(1 + speed_margin), so the vehicle keeps speed in hand to catch up "
                           "(MODEL.md section 9; as uavjam plan --speed-margin). 0 = plan at "
                           "max_speed_mps.", 0.0, 10.0))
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


#: The planner's frozen settings, one field per row of planner_specs() (Table I defaults).
PlannerSettings = settings_type("PlannerSettings", planner_specs())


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


@dataclass
class PlanJob:
    """One solve for the worker: from the mission start, or (`from_current`) for the rest of
    the flight. `feedback(info)` gets the solver's progress; `cancelled()` true stops the
    solve at the next iteration (the current plan stays)."""

    from_current: bool
    values: dict[str, Any]
    feedback: Callable[[Any], None] | None = None
    cancelled: Callable[[], bool] = lambda: False
    done: threading.Event = field(default_factory=threading.Event)
    outcome: SolveOutcome | None = None

    @property
    def kind(self) -> str:
        return "from_current" if self.from_current else "replan"


class PlannerCore:
    """Everything the planner does except talking to ROS, the solver's worker thread too."""

    HISTORY = 32
    #: Tries of a continuation whose switch slot the UAV passed while solving.
    CONTINUATION_TRIES = 4

    def __init__(self, base: Scenario, store_path: str | Path,
                 log: Callable[[str], None] = print, warn: Callable[[str], None] = print,
                 error: Callable[[str], None] | None = None) -> None:
        self.base = base
        self.store_path = Path(store_path).expanduser()
        self.log, self.warn, self.error = log, warn, error or warn
        self.current: Plan | None = None
        self.plans: OrderedDict[str, Plan] = OrderedDict()
        self.uav: StateSample | None = None
        self.flights: dict[str, convert.FlightPlan] = {}
        self.store_fallback = ""
        self._rate_samples: list[tuple[float, float]] = []
        self.solve_wall_s: dict[str, float] = {}
        self.last_outcome: SolveOutcome | None = None
        self.last_error = ""
        self.solving = ""
        self.progress: dict[str, Any] = {}
        self.lock = threading.RLock()
        self._jobs: "queue.Queue[PlanJob | None]" = queue.Queue()
        self._stop = threading.Event()
        self._worker: threading.Thread | None = None
        self._publish: Callable[[Plan], None] = lambda plan: None
        self._changed: Callable[[], None] = lambda: None

    # ---- the worker thread ----------------------------------------------------------------
    def start_worker(self, publish: Callable[[Plan], None], changed: Callable[[], None]) -> None:
        """Solve submitted jobs on a thread of their own; `publish(plan)` each accepted plan,
        `changed()` after each change of the diagnostics."""
        self._publish, self._changed = publish, changed
        self._worker = threading.Thread(target=self._work, name="planner-solver", daemon=True)
        self._worker.start()

    def submit(self, job: PlanJob) -> PlanJob:
        self._jobs.put(job)
        return job

    def stopping(self) -> bool:
        return self._stop.is_set()

    def stop_worker(self, timeout_s: float = 5.0) -> None:
        self._stop.set()
        self._jobs.put(None)
        if self._worker is not None:
            self._worker.join(timeout=timeout_s)

    def _work(self) -> None:
        while not self._stop.is_set():
            job = self._jobs.get()
            if job is None:
                break
            self.run_job(job)

    def run_job(self, job: PlanJob) -> SolveOutcome:
        """Solve one job and accept its plan; a failure keeps the current plan."""
        t0 = time.perf_counter()
        try:
            plan = self._plan_from_current(job) if job.from_current else self._plan_fresh(job)
            out = SolveOutcome(True, summary_line(plan), plan, time.perf_counter() - t0)
        except SolveFailed as e:
            out = SolveOutcome(False, str(e), None, time.perf_counter() - t0)
            self.error(f"solve failed ({job.kind}): {e}; keeping the last plan")
        except Exception as e:  # noqa: BLE001 - a bug must not kill the worker
            out = SolveOutcome(False, f"{type(e).__name__}: {e}", None, time.perf_counter() - t0)
            self.error(f"solve crashed ({job.kind}): {out.message}")
        with self.lock:
            self.solving = ""
            self.last_error = "" if out.ok else out.message
            self.last_outcome = out
        job.outcome = out
        job.done.set()
        self._changed()
        return out

    def _solve_job(self, req: SolveRequest, job: PlanJob) -> Plan:
        with self.lock:
            self.solving = (f"solving {req.objective} ({req.reason}, "
                            f"{req.scenario.n_slots} slots)")
            self.progress = {}
        self._changed()
        self.log(self.solving)

        def progress(info: Any) -> None:
            self.log(self.note_progress(info))
            if job.feedback is not None:
                job.feedback(info)
        return self.solve(req, progress=progress,
                          should_stop=lambda: self._stop.is_set() or job.cancelled())

    def _plan_fresh(self, job: PlanJob) -> Plan:
        try:
            sc = self.scenario_for(job.values)
        except ScenarioError as e:
            raise SolveFailed(str(e)) from None
        plan = self._solve_job(SolveRequest(sc, str(job.values["objective"]),
                                            self.eve_of(job.values)), job)
        self._accept_and_publish(plan)
        return plan

    def _plan_from_current(self, job: PlanJob) -> Plan:
        """A continuation; tried again with a longer lead while the UAV passes its switch."""
        for attempt in range(self.CONTINUATION_TRIES):
            req = self.continuation(job.values, self.lead_for(job.values, attempt))
            self.log(f"replan from current: UAV in flight slot "
                     f"{self.uav.slot if self.uav else '?'}, switch after flight slot "
                     f"{req.switch_flight_slot} at ({req.scenario.uav_start_m[0]:.2f}, "
                     f"{req.scenario.uav_start_m[1]:.2f}), {req.scenario.n_slots} slots left")
            plan = self._solve_job(req, job)
            if self.still_in_time(req):
                self._accept_and_publish(plan)
                return plan
            self.warn(f"the UAV passed flight slot {req.switch_flight_slot} while solving; "
                      "trying again with a longer lead")
        raise SolveFailed("the UAV kept passing the switch slot while solving; "
                          "set replan_lead_slots larger")

    def _accept_and_publish(self, plan: Plan) -> None:
        try:
            self.accept(plan)
        except (OSError, InfeasiblePlanError) as e:
            raise SolveFailed(f"plan not accepted: {e}") from None
        self.log(f"accepted {summary_line(plan)}; written to {self.store_path}")
        self._publish(plan)

    # ---- parameters -> scenario -----------------------------------------------------------
    def scenario_for(self, values: dict[str, Any]) -> Scenario:
        """The scenario file with the parameter overrides (ScenarioError if invalid)."""
        changes = {k: plain(values[k]) for k in SCENARIO_KEYS if k in values}
        text = values.get(PRIOR_PARAM)
        if text is not None and text != prior.spec(self.base):  # else keep the file's (its rows)
            changes.update(prior.parse(text, PRIOR_PARAM))
        sc, m = self.base.replace(**changes), plain(values.get("speed_margin", 0.0))
        try:
            return planning.with_speed_margin(sc, m)
        except ScenarioError as e:  # name the parameter that made the scenario infeasible
            why = str(e).removeprefix("speed_margin: ")
            raise ScenarioError(f"speed_margin: {why}") from None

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
            why = str(e)
            return f"{PRIOR_PARAM}: {why}" if why.startswith("eve_prior") else why
        return None

    @staticmethod
    def eve_of(values: dict[str, Any]) -> np.ndarray:
        return np.array([float(values["eve_x_m"]), float(values["eve_y_m"])])

    # ---- solving --------------------------------------------------------------------------
    def solve(self, req: SolveRequest, progress: Callable[[Any], None] | None = None,
              should_stop: Callable[[], bool] | None = None) -> Plan:
        """make_plan, check and label one request; raise SolveFailed with the reason."""
        t0 = time.perf_counter()
        try:
            eve = req.eve_xy_m if objectives.needs_eve(req.objective) else None
            out = planning.make_plan(req.scenario, req.objective, eve_xy_m=eve, progress=progress,
                                     should_stop=should_stop, exact_metrics=False)
        except (ScenarioError, UsageError, ValueError, ArithmeticError) as e:
            raise SolveFailed(f"make_plan raised {type(e).__name__}: {e}") from None
        if should_stop is not None and should_stop():
            raise SolveFailed("solve cancelled")
        if not out.feasible:
            raise SolveFailed(f"rejected: {out.message}")
        if not out.success:
            raise SolveFailed(f"solver failed: {out.message}")
        plan = out.plan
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
        self.flights[pid] = convert.FlightPlan.of(plan)
        while len(self.plans) > self.HISTORY:
            self.flights.pop(self.plans.popitem(last=False)[0], None)

    def restore(self) -> Plan | None:
        """The stored plan, if there is one that passes the checks."""
        if not self.store_path.exists():
            return None
        try:
            plan = read_plan(self.store_path)
            require_feasible(plan)
            _check_stored(plan)
        except (PlanFileError, InfeasiblePlanError, ValueError, TypeError, AttributeError,
                KeyError) as e:  # any wrongly typed field: solve instead, and say so
            why = " ".join(str(e).split()).removeprefix(f"{self.store_path}: ") or type(e).__name__
            self.store_fallback = (f"stored plan not used ({self.store_path}: {why}); solving "
                                   "instead")
            self.last_error = self.store_fallback
            self.warn(self.store_fallback)
            return None
        if not isinstance(plan.extra.get(convert.PLAN_ID_KEY),
                          str) or not plan.extra[convert.PLAN_ID_KEY]:
            plan.extra[convert.PLAN_ID_KEY] = convert.new_plan_id(plan, salt="restored")
        with self.lock:
            self.current = plan
            self._remember(plan)
        return plan

    def note_restored(self, plan: Plan, objective: str) -> None:
        self.log(f"restored {summary_line(plan)} from {self.store_path}")
        if plan.objective != objective:
            self.warn(f"the stored plan was made for objective {plan.objective!r}; "
                      "call ~/replan to plan for the current parameters")

    # ---- fleet (issue 18 item 5) -----------------------------------------------------------
    @staticmethod
    def vehicle_plans(plan: Plan) -> list[tuple[str, Plan]]:
        """(vehicle id, its own one-UAV plan) for each vehicle of a fleet plan (K > 1), with
        the fleet plan's flight bookkeeping, the fleet's metrics (a vehicle alone is not
        scored) and an id of its own ("<fleet id>.<vehicle id>"), so one sim_uav or
        mavlink_bridge per namespace flies it unchanged; [] for one UAV."""
        if plan.k == 1:
            return []
        pid = convert.plan_id_of(plan)
        out = []
        for k, vid in enumerate(plan.scenario.vehicle_ids):
            vp = plan.vehicle_plan(k)
            vp.metrics = dict(plan.metrics)
            vp.extra.update({key: plan.extra[key] for key in (convert.OFFSET_KEY,
                                                              convert.PARENT_KEY)
                             if key in plan.extra})
            vp.extra[convert.PLAN_ID_KEY] = f"{pid}.{vid}"
            out.append((vid, vp))
        return out
    # ---- end fleet ------------------------------------------------------------------------

    # ---- the UAV --------------------------------------------------------------------------
    def observe(self, obs: StateSample) -> None:
        """Take a UAV state (``wall_s``: when it was received, monotonic); MessageError for a
        flying state outside the slots of a plan this planner knows."""
        fp = self.flights.get(obs.plan_id)
        if fp is not None and not obs.holding:
            convert.check_state_in_plan(obs, fp)
        with self.lock:
            self.uav = obs
            if obs.holding or obs.finished:
                self._rate_samples.clear()
                return
            # stamps, not receipt times: a burst of transient-local history has the
            # simulator's own timing
            self._rate_samples.append((obs.wall_s if obs.stamp_s is None else obs.stamp_s,
                                       obs.t_s))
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
        est = self.solve_wall_s.get(objective, 0.2 if objective in objectives.BASELINES else 5.0)
        lead_s = self.flight_rate() * (2.0 * est + 1.0)
        return max(3, int(math.ceil(lead_s / slot_s)))

    def lead_for(self, values: dict[str, Any], attempt: int) -> int:
        """Lead slots of a continuation's try `attempt` (0, 1, ...): longer after each miss;
        the automatic lead uses the solve time just measured."""
        lead = int(values.get("replan_lead_slots") or 0)
        if lead:
            return lead * 2 ** attempt
        u = self.uav
        flown = self.plans.get(u.plan_id) if u is not None else None
        slot_s = flown.slot_s if flown is not None else self.base.slot_s
        return int(math.ceil(self.auto_lead_slots(str(values["objective"]), slot_s)
                             * (1 + 0.5 * attempt)))

    def note_progress(self, info: Any) -> str:
        """Keep the solver's progress for diagnostics; the log line."""
        it = getattr(info, "iteration", "?")
        obj = getattr(info, "objective_bps_hz", float("nan"))
        rel = getattr(info, "rel_change", float("nan"))
        start = getattr(info, "start", "")
        with self.lock:
            self.progress = {"iteration": it, "objective_bps_hz": f"{obj:.6g}",
                             "rel_change": f"{rel:.3g}", "start": start}
        return (f"{self.solving}: {start} iteration {it}, objective {obj:.6f} bps/Hz, "
                f"relative change {rel:.3g}")

    def continuation(self, values: dict[str, Any], lead_slots: int) -> SolveRequest:
        """A request for the rest of the flight, from the UAV's position `lead_slots` ahead.

        The UAV is in flight slot k (last reported); it switches to the new plan after flight
        slot K = k + lead, at the position q[K] of the plan it flies, which is the new plan's
        q0; the new plan has the slots that remain until the flight's end time.
        """
        if self.base.k > 1:
            raise SolveFailed("a fleet is planned from the mission start only; use ~/replan")
        with self.lock:
            u = self.uav
            if u is None:
                raise SolveFailed("no UAV state received on /uav/state yet")
            if u.finished or u.holding:
                raise SolveFailed("the UAV is not flying (finished or holding); use ~/replan")
            flown = self.plans.get(u.plan_id)
        if flown is None:
            raise SolveFailed(f"the UAV flies plan {u.plan_id!r}, which this planner does not "
                              "know")
        slot_s = flown.slot_s
        first = int(round(convert.flight_offset_of(flown) / slot_s))
        k_switch = u.slot + max(1, int(lead_slots))
        j = k_switch - first
        remaining = flown.n_slots - 1 - j
        if remaining < 2:
            raise SolveFailed(f"too close to the end of the flight to replan (switch at flight "
                              f"slot {k_switch}, {max(remaining, 0)} slots would remain)")
        try:
            sc = planning.remainder_scenario(self.scenario_for(values), flown.q_xy_m[j],
                                             remaining, slot_s=slot_s)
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
        kv[Diag.SOLVING] = solving or "no"
        kv.update({f"{Diag.PROGRESS}{k}": str(v) for k, v in prog.items()})
        if self.store_fallback:
            kv[Diag.STORE_FALLBACK] = self.store_fallback
        if out is not None:
            kv[Diag.LAST_SOLVE] = "ok" if out.ok else "failed"
            kv[Diag.LAST_SOLVE_MESSAGE] = out.message
            kv["last_solve_wall_s"] = f"{out.wall_s:.3f}"
        kv["last_error"] = err
        if cur is None:
            level = 2 if err else 1
            msg = f"no plan: {err}" if err else ("solving" if solving else "no plan yet")
        elif out is not None and not out.ok:
            level = 1
            msg = f"last solve failed, keeping plan {convert.plan_id_of(cur)}: {out.message}"
        else:
            level = 0
            msg = (f"plan {convert.plan_id_of(cur)} ({cur.objective})"
                   + (" ; solving" if solving else ""))
        return level, msg, kv


def _check_stored(plan: Plan) -> None:
    """The fields a restored plan is used by, with their types (ValueError otherwise)."""
    m = plan.metrics
    if not isinstance(m, dict) or not all(isinstance(m.get(k), (int,
                                                                float)) and math.isfinite(m[k])
                                          for k in ("expected_bps_hz", "worst_bps_hz")):
        raise ValueError("metrics: expected_bps_hz and worst_bps_hz must be finite numbers")
    pid = plan.extra.get(convert.PLAN_ID_KEY, "")
    if not isinstance(pid, str):
        raise ValueError(f"{convert.PLAN_ID_KEY}: must be a string, got {pid!r}")
    off = plan.extra.get(convert.OFFSET_KEY, 0.0)
    if isinstance(off, bool) or not isinstance(off, (int,
                                                     float)) or not math.isfinite(off) or off < 0:
        raise ValueError(f"{convert.OFFSET_KEY}: must be a number >= 0, got {off!r}")
    if not isinstance(plan.extra.get(convert.PARENT_KEY, ""), str):
        raise ValueError(f"{convert.PARENT_KEY}: must be a string")
    if plan.objective not in objectives.ALL:
        raise ValueError(f"objective: {plan.objective!r} is not one of "
                         f"{', '.join(objectives.ALL)}")
    summary_line(plan)


def summary_line(plan: Plan) -> str:
    m = plan.metrics or {}
    return (f"plan {convert.plan_id_of(plan)}: {plan.objective}, {plan.n_slots} slots, expected "
            f"{m.get('expected_bps_hz', float('nan')):.6f}, worst "
            f"{m.get('worst_bps_hz', float('nan')):.6f} bps/Hz, {plan.iterations} iterations, "
            f"{plan.solve_s:.2f} s")


