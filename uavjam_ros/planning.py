"""make_plan: the one way the CLI, the planner node, sweeps and the demo get a plan.

It builds a baseline or runs the solver, checks the constraints (planfile.require_feasible)
and fills the plan's metrics on the evaluation grid, with `objective_bps_hz` as
`objectives.objective_bps_hz` defines it.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from . import baselines, models, objectives, solver
from .errors import InfeasiblePlanError, ScenarioError
from .metrics import Metrics, evaluate_plan
from .objectives import Objective
from .planfile import Plan, require_feasible
from .scenario import Scenario
from .solver import ProgressFn, SolveResult


@dataclass(frozen=True)
class PlanOutcome:
    """A plan with its metrics, and whether it may be used (`success`, with `message`).

    `metrics` are the plan's figures (`plan.metrics` holds them as the plan file does);
    `result` is the solver's result (None for a baseline); `feasible` is False when the
    plan failed the constraint check (it must then not be written or flown)."""

    plan: Plan
    metrics: Metrics
    success: bool
    message: str
    result: SolveResult | None
    feasible: bool = True


def make_plan(scenario: Scenario, objective: str, *, eve_xy_m=None, init=None,
              progress: ProgressFn | None = None, should_stop: Callable[[], bool] | None = None,
              exact_metrics: bool = True, jobs: int = 1) -> PlanOutcome:
    """Make the plan for `objective` in `scenario` (Eve's position for known/hover).

    Bad input (objective, Eve, init) raises an error in errors.INPUT_ERRORS. A plan that
    fails the constraint check comes back with success False and the reason.
    `exact_metrics` adds the exact ergodic figures (slower) to the metrics; `jobs`: processes
    the solve may use (solver.solve; the same plan for any number).
    """
    objectives.check(objective, eve_xy_m)
    eve = None if eve_xy_m is None else np.asarray(eve_xy_m, float)[:2]
    t0 = time.perf_counter()
    res: SolveResult | None = None
    if objective == Objective.STRAIGHT:
        plan = baselines.straight(scenario)
    elif objective == Objective.HOVER:
        plan = baselines.hover(scenario, eve)
    else:
        res = solver.solve(scenario, objective, eve_xy_m=eve,
                           init=init, progress=progress, should_stop=should_stop, jobs=jobs)
        plan = res.plan
    if res is None:
        plan.solve_s = time.perf_counter() - t0
        success, message = True, f"{objective} baseline"
    else:
        success, message = bool(res.success), res.message
    feasible = True
    try:
        require_feasible(plan)
    except InfeasiblePlanError as e:
        success, message, feasible = False, str(e), False
    m = evaluate_plan(plan, exact=exact_metrics)
    m = m.replace(objective_bps_hz=objectives.objective_bps_hz(
        objective, m, None if res is None else res.fun))
    plan.metrics = m.to_dict()
    if eve is not None and objective in objectives.NEEDS_EVE:
        plan.extra.setdefault("eve_m", [float(eve[0]), float(eve[1]), 0.0])
    return PlanOutcome(plan, m, success, message, res, feasible)


def with_speed_margin(scenario: Scenario, speed_margin: float) -> Scenario:
    """The scenario a plan with a speed margin m is made on: design speed V / (1 + m), so the
    vehicle keeps m V / (1 + m) in hand to catch up (MODEL.md section 9). m = 0: scenario
    itself, unchanged to the bit. ScenarioError for m < 0 or not finite."""
    m = speed_margin
    if isinstance(m, bool) or not isinstance(m, (int, float)) or not 0 <= m < float("inf"):
        raise ScenarioError(f"speed_margin: must be a finite number >= 0, got {m!r}")
    if m == 0:
        return scenario
    return scenario.replace(max_speed_mps=scenario.max_speed_mps / (1.0 + m))


def remainder_scenario(scenario: Scenario, start_xy_m, slots_left: int,
                       energy_used_j: tuple[float, float] | None = None,
                       slot_s: float | None = None,
                       speed_limit_mps: float | None = None) -> Scenario:
    """The scenario of the rest of a flight (a replan from the current state, MODEL.md
    section 9): from start_xy_m, the slots_left slots that remain (of slot_s, default the
    scenario's).

    With energy_used_j = (jammer, Alice) joules spent so far, the average powers are what is
    left of the flight's budgets (P_avg T - E) over the rest, at most the peaks and at least
    1e-12 W; None keeps the averages (the planner node's continuation). With speed_limit_mps
    (the vehicle's), a start too far behind to reach the end at max_speed_mps in the time left
    gets the least speed that can (2 % over), at most that limit."""
    slot_s = scenario.slot_s if slot_s is None else float(slot_s)
    changes: dict = {"slot_s": slot_s, "flight_time_s": slots_left * slot_s,
                     "uav_start_m": [float(start_xy_m[0]), float(start_xy_m[1])]}
    if energy_used_j is not None:
        t_all, t_left = scenario.flight_time_s, slots_left * slot_s
        for key, avg_w, peak_w, used in (
                ("uav_power_avg_dbm", scenario.uav_power_avg_w, scenario.uav_power_peak_w,
                 energy_used_j[0]),
                ("source_power_avg_dbm", scenario.source_power_avg_w,
                 scenario.source_power_peak_w, energy_used_j[1])):
            left_w = min(max((avg_w * t_all - used) / t_left, 1e-12), peak_w)
            changes[key] = float(models.w_to_dbm(left_w))
    if speed_limit_mps is not None:
        need = float(np.hypot(*(scenario.qf_m - np.asarray(start_xy_m, float)[:2]))) / (
            slots_left * slot_s)
        if need > scenario.max_speed_mps:
            changes["max_speed_mps"] = min(1.02 * need, float(speed_limit_mps))
    return scenario.replace(**changes)


def predicted_bps_hz(plan: Plan, eve_xy_m=None) -> float:
    """The figure a replan compares: the plan's secrecy at Eve when the objective needs her,
    else its expected secrecy over E (evaluation grid)."""
    if eve_xy_m is not None and plan.objective in objectives.NEEDS_EVE:
        m = evaluate_plan(replace(plan, scenario=plan.scenario.replace(
            eve_candidates_m=[[float(eve_xy_m[0]), float(eve_xy_m[1]), 0.0]])), exact=False)
        return float(m.at_candidates[0].secrecy_bps_hz)
    return float(evaluate_plan(plan, exact=False).expected_bps_hz)
