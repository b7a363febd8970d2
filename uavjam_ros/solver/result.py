"""What a solve reports: per-iteration progress, the run of one start, and the result."""
from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..planfile import Plan


@dataclass
class IterationInfo:
    """What `progress` receives after every iteration."""

    iteration: int
    objective_bps_hz: float
    rel_change: float
    step_times_s: dict[str, float]
    start: str = ""


ProgressFn = Callable[[IterationInfo], None]


class StopReason(enum.Enum):
    """Why a run stopped. CONVERGED, MAX_ITERATIONS (the scenario's budget, spent on a
    feasible, never-decreasing history) and KEPT_START (the worst case could not improve on
    the expected optimum it started from) are acceptable; STOPPED (on request) is not."""

    CONVERGED = "converged"
    MAX_ITERATIONS = "max_iterations"
    KEPT_START = "kept_start"
    STOPPED = "stopped"

    @property
    def acceptable(self) -> bool:
        return self is not StopReason.STOPPED


@dataclass
class Run:
    """One start's ascent: the final iterate, its true objective `f` (bits/s/Hz) and how it
    got there (`history` of the true objective, step times, why it stopped)."""

    q: np.ndarray
    pa: np.ndarray
    pu: np.ndarray
    f: float
    history: list[float]
    times: dict[str, list[float]]
    stop: StopReason
    message: str
    nit: int
    init: str
    #: Second sort key among runs with equal f (the worst case's expected secrecy).
    tiebreak: float = 0.0
    #: True for a start that only ran the screening iterations (another start went on).
    screened_only: bool = False
    #: Per block, the iterations in which its step changed the iterate (the others could
    #: not improve it, or their candidate was refused).
    moves: dict[str, int] = field(default_factory=dict)

    @property
    def converged(self) -> bool:
        return self.stop in (StopReason.CONVERGED, StopReason.KEPT_START)


@dataclass
class SolveResult:
    """scipy.optimize-style result: `x` is the plan, `fun` the objective it reached.

    `success` is True when the best run stopped for an acceptable reason (StopReason) and
    the plan passed the constraint check; `message` says why not otherwise."""

    plan: Plan
    fun: float
    nit: int
    success: bool
    converged: bool
    message: str
    history: list[float] = field(default_factory=list)
    step_times_s: dict[str, list[float]] = field(default_factory=dict)
    solve_s: float = 0.0
    stop: StopReason | None = None

    @property
    def x(self) -> Plan:
        return self.plan
