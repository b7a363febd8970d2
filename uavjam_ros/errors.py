"""The one error hierarchy of uavjam_ros, and the exit status each branch maps to.

    UavjamError                 root: everything the package raises on purpose
    +-- InputError              bad input (options, files, parameters, messages): exit 2
    |   +-- UsageError          a command-line argument is wrong
    |   |   +-- ObjectiveError  an unknown objective, or one without the Eve it needs
    |   |   +-- StartError      a solver start (`--init`) that cannot be parsed
    |   |   +-- BagError        a bag cannot be written or read
    |   +-- ScenarioError       a scenario value is wrong (names the key)
    |   +-- PlanFileError       a plan file (or Plan message) is malformed
    |   |   +-- MessageError    a message field is unusable (names the field)
    |   +-- BoundError          no certified bound for this objective or scenario
    +-- VehicleError            the link or the autopilot failed (no answer, refused, lost): 1
    +-- SolveError              the solver or a conic program failed: exit 1
        +-- ConicError          the conic solver gave no usable point
        +-- SolveFailed         a solve gave no acceptable plan (the planner says why)
        +-- BlockStepError      a solver block step returned no point (a bug)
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


class BoundError(InputError):
    """No certified bound for this objective or scenario."""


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


class BlockStepError(SolveError):
    """A block step returned no point: a bug (not implemented), never "no improvement"."""


class InfeasiblePlanError(SolveError):
    """A plan failed the constraint check; it is never returned, written or published."""


def exit_code(exc: BaseException) -> int:
    """The exit status for an error: 2 for bad input, 1 for anything else."""
    return EXIT_INPUT if isinstance(exc, InputError) else EXIT_FAILURE


#: Exceptions the CLI turns into `uavjam: <message>` and exit status 2.
INPUT_ERRORS: tuple[type[BaseException], ...] = (InputError,)


# ---- mavlink/: the link, the mission and the flight ------------------------------------------
#
#   InputError
#   +-- LinkError            a malformed autopilot URL or link timing
#   +-- SigningError         a signing key or passphrase that cannot be used
#   +-- HomeError            a home that is not a latitude, longitude, altitude
#   +-- MissionBuildError    mission options are invalid, or the mission cannot express the plan
#   +-- ExportError          mission files cannot be written where asked
#   +-- FlightOptionsError   a flight setting is invalid
#   +-- HomeTooFar           the plan's home is too far from the vehicle's position
#   VehicleError
#   +-- TransferError        the autopilot did not answer, refused (NACK), or read back wrong
#   |   +-- NoAutopilot      nobody at the URL: cannot open it, or no heartbeat
#   +-- FlightError          the flight could not start or finish (refused, not in time)
#   |   +-- LinkLost         no telemetry mid-flight
#   |   +-- VehicleAborted   the vehicle changed mode on its own (fence, battery, RC, EKF)
#   +-- SitlError            the bundled ArduCopter SITL failed to start
#       +-- SitlNotFound     the SITL bundle is not where we looked
#   Interrupted              the caller's stop event: handled like Ctrl-C (exit status 130)
#   Terminated               SIGTERM or SIGHUP (a KeyboardInterrupt): like Ctrl-C, 128 + signal

#: Exit status of a flight stopped by Ctrl-C or by the caller's stop event.
EXIT_INTERRUPTED = 130


class LinkError(InputError):
    """An autopilot URL is malformed, or the link timing is invalid; one line."""


class SigningError(InputError):
    """A signing key or passphrase cannot be used; one line."""


class HomeError(InputError):
    """A home position is not a valid latitude, longitude, altitude; one line."""


class MissionBuildError(InputError):
    """Mission options are invalid or the plan does not fit a mission; one line."""


class ExportError(InputError):
    """Mission files cannot be written where asked; one line."""


class FlightOptionsError(InputError):
    """A flight setting (mode, end action) is invalid; one line."""


class HomeTooFar(InputError):
    """The plan's home is further from the vehicle's reported position than the limit."""


class TransferError(VehicleError):
    """The autopilot stopped answering, refused (NACK), or the mission read back differs.
    `kind` is 'timeout', 'nack', 'mismatch', 'signing' or 'protocol'."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


class NoAutopilot(TransferError):
    """Nobody answers at the URL: it cannot be opened, or no autopilot heartbeat came."""

    def __init__(self, message: str):
        super().__init__("timeout", message)


class FlightError(VehicleError):
    """The flight could not start or finish; one line. `exit_code`: the flight's status."""

    exit_code = EXIT_FAILURE


class LinkLost(FlightError):
    """No telemetry (or a closed connection) mid-flight."""


class VehicleAborted(FlightError):
    """The vehicle left the mode the flight commanded on its own (a failsafe): the flight is
    over and the vehicle is not commanded again."""


class SitlError(VehicleError):
    """The bundled ArduCopter SITL did not start or listen; one line."""


class SitlNotFound(SitlError):
    """The SITL bundle is not where we looked; the message says where and how to fix it."""


class Interrupted(UavjamError):
    """The caller's `stop` event was set (a node shutting down): not a failure, but a request
    to stop, handled like Ctrl-C (end action, logs kept, exit status 130)."""

    exit_code = EXIT_INTERRUPTED


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised in the main thread: handled like Ctrl-C, exit 128 + signal."""

    def __init__(self, signum: int):
        super().__init__(f"signal {signum}")
        self.exit_code = 128 + int(signum)
