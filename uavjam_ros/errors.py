"""The one error hierarchy of uavjam_ros, and the exit status each branch maps to.

    UavjamError                 root: everything the package raises on purpose
    +-- InputError              bad input (options, files, parameters, messages): exit 2
    |   +-- UsageError          a command-line argument is wrong
    |   +-- ScenarioError       a scenario value is wrong (names the key)
    |   |   +-- ObjectiveError  an unknown objective, or one without the Eve it needs
    |   |   +-- StartError      a solver start (`--init`) that cannot be parsed
    |   |   +-- BagError        a bag cannot be written or read
    |   +-- ScenarioError       a scenario value is wrong (names the key)
    |   +-- PlanFileError       a plan file (or Plan message) is malformed
    |       +-- MessageError    a message field is unusable (names the field)
    +-- VehicleError            the link or the autopilot failed (no answer, refused, lost): 1
    +-- SolveError              the solver or a conic program failed: exit 1
        +-- ConicError          the conic solver gave no usable point
        +-- SolveFailed         a solve gave no acceptable plan (the planner says why)
        +-- InfeasiblePlanError a plan failed the constraint check (never written or flown)

Every message is one line. The CLI maps a branch to its exit status in one place
(`exit_code`). Every error class of the package is defined here, under one of the branches
(the MAVLink ones in the section at the end); modules import them from here. This module
imports nothing from the package: every other module may import it.
"""
from __future__ import annotations

#: Exit status of a command that ends with an error of each branch.
EXIT_INPUT = 2
EXIT_FAILURE = 1


class UavjamError(Exception):
    """The root of every error the package raises on purpose; the message is one line."""


class InputError(UavjamError, ValueError):
    """Bad input: an option, a file, a parameter or a message (exit status 2)."""


class VehicleError(UavjamError, RuntimeError):
    """The link or the autopilot failed: no answer, a refusal, a lost link (exit status 1)."""


class SolveError(UavjamError, RuntimeError):
    """The solver or a conic program failed (exit status 1)."""


class UsageError(InputError):
    """A command-line argument is wrong; the message is one line."""


class ScenarioError(InputError):
    """A scenario value is wrong; the message names the key."""


class PlanFileError(InputError):
    """A plan file (or a Plan message) is malformed or violates the schema."""


class ObjectiveError(UsageError):
    """An unknown objective, or one that needs an Eve position without one."""


class StartError(UsageError):
    """A start (`--init`) that is not `straight` or `hover:X,Y`, with an optional suffix."""


class BagError(UsageError):
    """A bag cannot be written or read; the message is one line."""


class MessageError(PlanFileError):
    """A message field is unusable; ``field`` names it, the text is one line."""

    def __init__(self, field: str, why: str) -> None:
        super().__init__(f"{field}: {why}")
        self.field = field


class ConicError(SolveError):
    """The conic solver failed in a way that gives no usable point."""


class SolveFailed(SolveError):
    """A solve did not give an acceptable plan; the message says why (one line)."""


class InfeasiblePlanError(SolveError):
    """A plan failed the constraint check; it is never returned, written or published."""


def exit_code(exc: BaseException) -> int:
    """The exit status for an error: 2 for bad input, 1 for anything else."""
    return EXIT_INPUT if isinstance(exc, InputError) else EXIT_FAILURE


#: Exceptions the CLI turns into `uavjam: <message>` and exit status 2.
INPUT_ERRORS: tuple[type[BaseException], ...] = (InputError,)
