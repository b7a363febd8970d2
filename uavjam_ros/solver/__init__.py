"""Algorithm 1 (MODEL.md section 6): block coordinate ascent with successive convex
approximation over Alice's power P_a, the UAV's jamming power P_u and its path Q.

API (stable; others build on it):
    solve(sc, objective="expected", *, eve_xy_m=None, init=None, progress=None,
          should_stop=None) -> SolveResult

Modules: `api` (solve, settings), `result` (SolveResult, Run, StopReason, IterationInfo),
`problem` (ProblemData, Phase), `power` (P_a and P_u steps), `trajectory` (the Q step),
`worst` (the worst case's steps), `starts` (--init forms, default starts), `ascent` (the loop
and the multistart screen).
"""
from ..errors import StartError
from ..objectives import BASELINES, SOLVED as OBJECTIVES
from .api import VERSION, settings, solve
from .problem import Phase, ProblemData
from .result import IterationInfo, ProgressFn, Run, SolveResult, StopReason
from .starts import Start, default_inits, initial_point, parse_start

__all__ = ["BASELINES", "OBJECTIVES", "VERSION", "IterationInfo", "Phase", "ProblemData",
           "ProgressFn", "Run", "SolveResult", "Start", "StartError", "StopReason",
           "default_inits", "initial_point", "parse_start", "settings", "solve"]
