"""The objectives a plan can be made for (MODEL.md sections 4-6), defined once.

`SOLVED` are optimized by the solver; `BASELINES` are fixed plans with constant powers.
`objective_bps_hz(name, ...)` says what the plan's `metrics.objective_bps_hz` holds.
"""
from __future__ import annotations

import enum
from typing import TYPE_CHECKING, Any

from .errors import ObjectiveError

if TYPE_CHECKING:  # a type only: metrics.py sits above this module
    from .metrics import Metrics



class Objective(str, enum.Enum):
    """Every objective a plan can be made for. A `str` enum: `Objective.EXPECTED ==
    "expected"`, so the names read and write as plain strings (plan files, messages, YAML)."""

    EXPECTED = "expected"
    WORST = "worst"
    KNOWN = "known"
    PAPER = "paper"
    CVAR = "cvar"
    COVERAGE = "coverage"
    STRAIGHT = "straight"
    HOVER = "hover"

    def __str__(self) -> str:
        return self.value


SOLVED = tuple(o.value for o in (Objective.EXPECTED, Objective.WORST, Objective.KNOWN,
                                 Objective.PAPER, Objective.CVAR, Objective.COVERAGE))
BASELINES = (Objective.STRAIGHT.value, Objective.HOVER.value)
ALL = SOLVED + BASELINES
#: Objectives that need Eve's position (the sweep expands them over the Eve candidates).
NEEDS_EVE = (Objective.KNOWN.value, Objective.HOVER.value)

#: What `metrics.objective_bps_hz` means, per objective (docs and `--help` quote these).
MEANING: dict[Objective, str] = {
    Objective.EXPECTED: "the solver's objective: mean secrecy over the optimization sample of E",
    Objective.WORST: "the solver's objective: minimum secrecy over the optimization sample of "
                     "E (points no plan can protect left out)",
    Objective.KNOWN: "the solver's objective: secrecy at the given Eve position",
    Objective.PAPER: "the solver's objective: the seed paper's rate model (MODEL.md section 5)",
    Objective.CVAR: "the solver's objective: mean secrecy over the worst alpha share of the "
                    "optimization sample of E under the prior (CVaR_alpha)",
    Objective.COVERAGE: "the solver's objective: a smooth (logistic) surrogate of the share of "
                        "the optimization sample of E with secrecy >= s_min under the prior "
                        "(metrics.coverage holds the true share)",
    Objective.STRAIGHT: "the expected secrecy on the evaluation grid (a baseline is not "
                        "optimized)",
    Objective.HOVER: "the expected secrecy on the evaluation grid (a baseline is not optimized)",
}


def check(name: Any, eve_xy_m: Any = None, *, eve_key: str = "eve") -> str:
    """`name` if it is an objective and has the Eve position it needs; else ObjectiveError
    (naming the Eve input as `eve_key`, e.g. the CLI's `--eve`)."""
    if needs_eve(name) and eve_xy_m is None:
        raise ObjectiveError(f"{eve_key}: the {name} objective needs an Eve position X,Y")
    return name


def _known(name: Any) -> str:
    if name not in ALL:
        raise ObjectiveError(f"objective: must be one of {', '.join(ALL)}, got {name!r}")
    return name


def needs_eve(name: str) -> bool:
    """True for the objectives defined by one Eve position (`known`, `hover`)."""
    return _known(name) in NEEDS_EVE


def is_baseline(name: str) -> bool:
    """True for the plans that are not optimized (`straight`, `hover`)."""
    return _known(name) in BASELINES


def objective_bps_hz(name: str, metrics: "Metrics", solver_fun: float | None = None
                     ) -> float:
    """The plan's `objective_bps_hz` (see MEANING): the solver's value for a solved
    objective, the evaluation grid's expected secrecy for a baseline."""
    if is_baseline(name):
        return float(metrics.expected_bps_hz)
    if solver_fun is None:
        raise ValueError(f"objective_bps_hz: the {name} objective needs the solver's value")
    return float(solver_fun)
