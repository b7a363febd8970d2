"""solve(): Algorithm 1 from one or several starts, the best plan, and an honest result."""
from __future__ import annotations

import time
from typing import Any, Callable

import numpy as np

from ..errors import UsageError
from ..objectives import Objective
from ..planfile import Plan, check_plan
from ..scenario import Scenario
from . import ascent as ascent_mod, problem, starts, worst
from .ascent import ascent, multistart
from .fleet import FleetData, fleet_starts
from .power import silence_jam
from .problem import ProblemData
from .result import ProgressFn, Run, SolveResult, StopReason
from .starts import default_inits, parse_start

VERSION = "bca-sca/1"


def settings() -> dict[str, Any]:
    """The solver's fixed settings (not scenario inputs), for cache keys and plan records."""
    return {"version": VERSION,
            "length_scale_m": problem.LENGTH_SCALE_M, "step_margin": problem.STEP_MARGIN,
            "ellipse_margin_m": problem.ELLIPSE_MARGIN_M, "monotone_tol": problem.MONOTONE_TOL,
            "phase1_max_iterations": problem.PHASE1_MAX_ITERATIONS,
            "ellipse_watch_m": problem.ELLIPSE_WATCH_M,
            "screen_iterations": ascent_mod.SCREEN_ITERATIONS,
            "screen_drop_factor": ascent_mod.SCREEN_DROP_FACTOR,
            "q_proximal": ascent_mod.Q_PROXIMAL,
            "cut_start": worst.CUT_START, "cut_add": worst.CUT_ADD, "cut_rounds": worst.CUT_ROUNDS,
            "hover_start_grid_m": starts.HOVER_GRID_M, "hover_start_levels": starts.HOVER_LEVELS}


def solve(sc: Scenario, objective: str = "expected", *, eve_xy_m=None,
          init: str | list[str] | None = None, progress: ProgressFn | None = None,
          should_stop: Callable[[], bool] | None = None, jobs: int = 1) -> SolveResult:
    """Run Algorithm 1 from one or several feasible starts and keep the best plan.

    `history` holds the true objective after each iteration of the best start and never
    decreases. A bad objective, Eve or start raises an input error (errors.INPUT_ERRORS)
    before any work; `success` is False when the run was stopped on request or the plan
    fails the constraint check (`message` says which). `jobs` >= 2: one UAV's multistart
    (objectives other than worst, no `should_stop`) uses a second process, with the same
    result (ascent.multistart).
    """
    t0 = time.perf_counter()
    eve = None if eve_xy_m is None else np.asarray(eve_xy_m, float)[:2]
    if sc.k > 1:  # MODEL.md section 8
        d = FleetData(sc, objective, eve)
        runs = _solve_fleet(sc, d, eve, init, progress, should_stop)
    elif objective == Objective.WORST:
        d = ProblemData(sc, objective, eve)
        runs = _solve_worst(sc, d, init, progress, should_stop)
    else:
        d = ProblemData(sc, objective, eve)
        inits = [init] if isinstance(init, str) else (list(init) if init else default_inits(d))
        for text in inits:  # a bad start is an input error before any work is done
            parse_start(sc, text)
        runs = multistart(d, inits, progress, should_stop, jobs=jobs)
    best = max(runs, key=lambda r: (r.f, r.tiebreak))
    # No jamming where Alice is silent: worth nothing there, so the objective is unchanged
    # to the bit, and the budget it held is left unspent (docs/SOLVER.md, "Silent slots").
    best.pu = silence_jam(best.pa, best.pu)
    plan = Plan(sc, objective, best.q, best.pa, best.pu,
                history=[{"iteration": i, "objective_bps_hz": v}
                         for i, v in enumerate(best.history)],
                converged=best.converged, iterations=best.nit)
    rep = check_plan(plan)
    success = rep.ok and best.stop.acceptable
    message = best.message if rep.ok else f"plan violates constraints: {rep}"
    solve_s = time.perf_counter() - t0
    plan.solve_s = solve_s
    plan.metrics = {"objective_bps_hz": best.f}
    plan.extra = {
        "solver": {"version": VERSION, "init": best.init, "point_set": d.point_set,
                   "conic_statuses": dict(d.conic_statuses),
                   "starts": [{"init": r.init, "objective_bps_hz": r.f, "iterations": r.nit,
                               "converged": r.converged, "screened_only": r.screened_only}
                              for r in runs],
                   "step_times_s": {k: float(np.sum(v)) for k, v in best.times.items()}},
    }
    if eve_xy_m is not None:
        e = np.asarray(eve_xy_m, float)
        plan.extra["eve_m"] = [float(e[0]), float(e[1]), 0.0]
    return SolveResult(plan=plan, fun=best.f, nit=best.nit, success=success,
                       converged=best.converged, message=message, history=best.history,
                       step_times_s=best.times, solve_s=solve_s, stop=best.stop)


def _solve_fleet(sc: Scenario, d: FleetData, eve, init, progress, should_stop) -> list[Run]:
    """The fleet from its starts (fleet.fleet_starts): first each vehicle's single-UAV
    optimum with the others silent, so the fleet never ends below the best of those plans;
    `worst` lexicographically, as for one UAV (_solve_worst), from the fleet's `expected`
    optimum and from those starts."""
    if init is not None:
        raise UsageError("init: a fleet starts from its own starts (docs/SOLVER.md, "
                         "\"A fleet\"); --init is for one UAV")
    singles = [solve(sc.vehicle(k), d.objective, eve_xy_m=eve, progress=progress,
                     should_stop=should_stop).plan for k in range(sc.k)]
    inits = fleet_starts(d, singles)
    if not inits:
        raise UsageError("uavs: no separated start for this fleet (the straight paths, and "
                         "each vehicle's optimum with the others parked, come closer than "
                         "separation_m)")
    if d.objective == Objective.WORST:
        return _solve_worst(sc, d, None, progress, should_stop, seeds=inits)
    return multistart(d, inits, progress, should_stop)


def _solve_worst(sc: Scenario, d: ProblemData, init, progress, should_stop, seeds=()
                 ) -> list[Run]:
    """Lexicographic: maximize the worst case; among plans with the same worst case (often
    all 0), prefer the larger expected secrecy. So start from the `expected` optimum and
    climb the worst case from there; if it stays at 0, the expected optimum is the answer.
    A fleet also climbs from its `seeds` (each vehicle's single-UAV worst-case plan, the
    others parked: fleet.fleet_starts), each kept too when the climb cannot beat it."""
    exp = solve(sc, Objective.EXPECTED, init=init, progress=progress, should_stop=should_stop)
    p = exp.plan
    de = type(d)(sc, Objective.EXPECTED, None)
    name = f"expected optimum ({exp.plan.extra['solver']['init']})"
    start = (p.q_xy_m.copy(), p.source_power_w.copy(), p.jam_power_w.copy())
    run = ascent(d, (name, start), progress, should_stop, "worst case from the expected optimum")
    run.tiebreak = de.objective_value(run.q, run.pa, run.pu)
    keep = _kept(d, (name, start), run, exp.fun, "the expected optimum's")
    if exp.stop is StopReason.STOPPED:  # the expected solve was cut short: so is this one
        keep.stop, run.stop = StopReason.STOPPED, StopReason.STOPPED
    runs = [run, keep]
    if seeds:
        more = multistart(d, list(seeds), progress, should_stop)
        for r in more:
            r.tiebreak = de.objective_value(r.q, r.pa, r.pu)
        by_name = {r.init: r for r in more}
        runs += more + [_kept(d, s, by_name[s[0]], de.objective_value(*s[1]),
                              f"that of the start {s[0]!r}")
                        for s in seeds if s[0] in by_name]
    return runs


def _kept(d: ProblemData, start: tuple, run: Run, tiebreak: float, whose: str) -> Run:
    """`start` (name, iterate) kept as the plan: it reports the iterations the worst-case
    ascent `run` from it spent (and logged) trying to beat it, with their history (never
    above the start's value, or that run would have won)."""
    name, x = start
    return Run(x[0], x[1], x[2], d.objective_value(*x), list(run.history), run.times,
               StopReason.KEPT_START,
               f"the worst case did not rise above {whose} in {run.nit} iterations; kept "
               "that plan", run.nit, name, tiebreak=tiebreak, moves=run.moves)
