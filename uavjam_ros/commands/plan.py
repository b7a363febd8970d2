"""`uavjam plan`: solve a mission and write its uavjam.plan/1 file."""
from __future__ import annotations

import argparse
import math
import sys
import time

from .. import objectives
from ..errors import ScenarioError, UsageError
from ..objectives import Objective
from ..outpath import check_output_file, writing
from ..planfile import write_plan
from ..scenario import DEFAULT_SCENARIO_PATH, load_scenario, scenario_warnings


def parse_xy(text: str, what: str = "--eve") -> tuple[float, float]:
    """'X,Y' (or 'X,Y,0') in local metres."""
    parts = text.split(",")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise UsageError(f"{what}: expected X,Y in metres, got {text!r}") from None
    if len(vals) not in (2, 3) or not all(math.isfinite(v) for v in vals):
        raise UsageError(f"{what}: expected two finite numbers X,Y, got {text!r}")
    return vals[0], vals[1]


def warn_about_scenario(command: str, sc) -> None:
    """One line on stderr per legitimate oddity of the scenario (`scenario_warnings`)."""
    for w in scenario_warnings(sc):
        sys.stderr.write(f"uavjam {command}: warning: {w}\n")


def register(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", help="scenario YAML (default: Table I, "
                   f"{DEFAULT_SCENARIO_PATH.name})")
    p.add_argument("--objective", default=Objective.EXPECTED.value, choices=objectives.ALL,
                   help="what to maximize (baselines are not optimized)")
    p.add_argument("--eve", help="Eve position X,Y in metres (known objective, hover baseline)")
    p.add_argument("--flight-time", type=float, help="flight time T in seconds (overrides the "
                   "scenario)")
    p.add_argument("--alpha", type=float,
                   help="CVaR level: the worst share of E the cvar figures average (scenario key "
                        "alpha)")
    p.add_argument("--s-min", type=float,
                   help="secrecy in bps/Hz a point needs to count as covered (scenario key s_min)")
    p.add_argument("--speed-margin", type=float, default=0.0, metavar="M",
                   help="plan at the design speed V/(1+M), leaving the vehicle room to catch "
                        "up in wind (default 0)")
    p.add_argument("--init", action="append",
                   help="start(s): straight or hover:X,Y (repeatable; default: several)")
    p.add_argument("--out", required=True, help="plan file to write (uavjam.plan/1 JSON)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.add_argument("--jobs", type=int, default=1, metavar="J",
                   help="processes for the solve: 2 screens the later starts beside the "
                   "first start's continuation, the same plan as 1; faster only with a free "
                   "core, and the fork costs some CPU (default 1)")
    p.add_argument("--bound", action="store_true", help="also certify an upper bound on the "
                   "objective over all feasible plans (metrics.bound; see uavjam_ros/bound.py)")
    p.set_defaults(func=run)


def with_levels(sc, alpha: float | None, s_min: float | None):
    """`sc` with --alpha / --s-min applied (UsageError naming the option)."""
    changes = {k: v for k, v in (("alpha", alpha), ("s_min", s_min)) if v is not None}
    if not changes:
        return sc
    try:
        return sc.replace(**changes)
    except ScenarioError as e:
        why = str(e)
        for key, opt in (("alpha", "--alpha"), ("s_min", "--s-min")):
            if why.startswith(key + ":"):
                raise UsageError(f"{opt}{why[len(key):]} (scenario key {key})") from None
        raise


def run(args: argparse.Namespace) -> int:
    # Only a solve needs the solver (clarabel, scipy.sparse: ~1 s to import), and
    # `uavjam evaluate` imports this module for its helpers.
    from ..planning import make_plan, with_speed_margin

    eve = parse_xy(args.eve) if args.eve else None
    objectives.check(args.objective, eve, eve_key="--eve")
    ft = args.flight_time
    if ft is not None and not (math.isfinite(ft) and ft > 0):
        raise UsageError("--flight-time: must be a positive number of seconds, got "
                         f"{args.flight_time}")
    jobs = args.jobs
    if jobs < 1:
        raise UsageError(f"--jobs: must be at least 1, got {jobs}")
    t0 = time.perf_counter()

    def progress(info) -> None:
        if not args.quiet:
            sys.stderr.write(f"{info.start}  iter {info.iteration:4d}  objective "
                             f"{info.objective_bps_hz:.6f} bps/Hz"
                             f"  change {info.rel_change:.2e}  ({time.perf_counter() - t0:6.1f} "
                             "s)\n")
            sys.stderr.flush()

    sc = with_levels(load_scenario(args.scenario, {"flight_time_s": args.flight_time}),
                     args.alpha, args.s_min)
    try:
        sc = with_speed_margin(sc, args.speed_margin)
    except ScenarioError as e:
        why = str(e).removeprefix("speed_margin: ")
        raise UsageError(f"--speed-margin: {why}") from None
    # after the inputs (a bad one leaves no folder), before the solve (a bad path costs nothing)
    check_output_file(args.out, "--out")
    out = make_plan(sc, args.objective, eve_xy_m=eve, init=args.init, progress=progress,
                    jobs=jobs)
    plan = out.plan
    if args.speed_margin:
        plan.extra["speed_margin"] = float(args.speed_margin)
    if not out.feasible:
        sys.stderr.write(f"uavjam plan: {out.message}; nothing written\n")
        return 1
    if args.bound:
        from ..bound import attach, sentence

        sys.stderr.write(sentence(attach(plan, plan.metrics)) + "\n")
    with writing(args.out, "--out"):
        write_plan(args.out, plan)
    warn_about_scenario("plan", plan.scenario)
    m = out.metrics
    sys.stderr.write(f"wrote {args.out}: objective {m.objective_bps_hz:.6f}, expected "
                     f"{m.expected_bps_hz:.6f}, worst {m.worst_bps_hz:.6f}, "
                     f"CVaR_{m.alpha:g} {m.cvar_bps_hz:.6f} bps/Hz, coverage "
                     f"{100 * m.coverage:.1f} % at {m.s_min:g} "
                     f"(evaluation grid, prior {m.evaluation_set.prior}), "
                     f"{plan.iterations} iterations, {plan.solve_s:.1f} s\n")
    if not out.success:
        sys.stderr.write(f"uavjam plan: the solve did not succeed: {out.message}\n")
        return 1
    return 0
