"""make_plan: the one entry point the CLI, the planner node and sweeps use to make a plan
(an optimized objective or a baseline), with its metrics on the evaluation grid."""
from __future__ import annotations

import time

from .errors import UsageError


def make_plan(scenario_path, objective: str, eve_xy=None, flight_time_s=None, init=None,
              progress=None, should_stop=None):
    """The one function the CLI, the planner node and sweeps call to make a plan."""
    from . import baselines, metrics, solver
    from .scenario import load_scenario

    sc = load_scenario(scenario_path, {"flight_time_s": flight_time_s})
    if objective in ("known", "hover") and eve_xy is None:
        raise UsageError(f"--eve: the {objective} objective needs an Eve position X,Y")
    t0 = time.perf_counter()
    if objective == "straight":
        plan = baselines.straight(sc)
    elif objective == "hover":
        plan = baselines.hover(sc, eve_xy)
    else:
        res = solver.solve(sc, objective, eve_xy_m=eve_xy, init=init, progress=progress,
                           should_stop=should_stop)
        plan = res.plan
    if objective in solver.BASELINES:
        plan.solve_s = time.perf_counter() - t0
    m = metrics.evaluate_plan(plan)
    if objective in solver.BASELINES:
        m["objective_bps_hz"] = m["expected_bps_hz"]
    else:
        m["objective_bps_hz"] = plan.metrics["objective_bps_hz"]
    plan.metrics = m
    return plan
