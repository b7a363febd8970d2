"""Errors that the CLI reports as one line with exit status 2 (bad input)."""
from .planfile import PlanFileError
from .scenario import ScenarioError


class UsageError(ValueError):
    """A command-line argument is wrong; the message is one line."""


#: Exceptions the CLI turns into `uavjam: <message>` and exit status 2.
INPUT_ERRORS: tuple[type[BaseException], ...] = (UsageError, ScenarioError, PlanFileError)
