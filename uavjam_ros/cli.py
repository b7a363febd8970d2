"""uavjam: plan, evaluate, export, upload and sweep UAV jamming missions, without ROS.

Each subcommand lives in its own module under `uavjam_ros.commands` and exposes
`register(parser)`; this file only dispatches.

Exit status: 0 success, 1 a run that failed (solver, link, autopilot), 2 bad input (one line,
no traceback), 130 interrupted; `errors.exit_code` maps an error's branch to its status.
"""
from __future__ import annotations

import argparse
import importlib
import re
import signal
import sys

from .errors import UavjamError, exit_code

#: (name, module) of every subcommand; modules are imported lazily so `uavjam evaluate` does
#: not pay for cvxpy or pymavlink.
SUBCOMMANDS: list[tuple[str, str, str]] = [
    ("plan", "uavjam_ros.commands.plan", "solve a mission and write a uavjam.plan/1 file"),
    ("evaluate", "uavjam_ros.commands.evaluate", "print the metrics of any plan file"),
    ("bench", "uavjam_ros.commands.bench", "benchmark the planner against a naive reference"),
    ("export", "uavjam_ros.commands.export", "export a plan as mission files"),
    ("upload", "uavjam_ros.commands.upload", "upload a plan to an autopilot and verify it"),
    ("fly", "uavjam_ros.commands.fly", "fly a plan on an ArduPilot autopilot (SITL) and score it"),
    ("sweep", "uavjam_ros.commands.sweep", "run a grid of scenarios and objectives"),
    ("figures", "uavjam_ros.commands.figures", "draw the paper's figures from sweep results"),
    ("demo", "uavjam_ros.commands.demo", "plan, fly, monitor and export the Table I mission"),
]


#: argparse takes "-25,-74" for an option; a number or a comma list of numbers that starts
#: with a minus is a value, so `--eve -25,-74` and `--home -35.36,149.16,584` work as typed.
NEGATIVE_VALUES = re.compile(r"^-\d*\.?\d+([eE][-+]?\d+)?(,\s*[-+]?\d*\.?\d+([eE][-+]?\d+)?)*$")


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs) -> None:
        kwargs["allow_abbrev"] = False  # `--time-scal` is an error, never `--time-scale`
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = NEGATIVE_VALUES

    def error(self, message: str) -> None:  # one line, exit 2, like every other bad input
        message = " ".join(message.split())
        sys.stderr.write(f"{self.prog}: {message} (see {self.prog} --help)\n")
        raise SystemExit(2)


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    parser = _Parser(prog="uavjam", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    wanted = None
    if argv:
        wanted = next((a for a in argv if not a.startswith("-")), None)
    for name, module, help_text in SUBCOMMANDS:
        if wanted in {n for n, _, _ in SUBCOMMANDS} and name != wanted:
            sub.add_parser(name, help=help_text)
            continue
        mod = importlib.import_module(module)
        mod.register(sub.add_parser(name, help=help_text, description=help_text))
    return parser


#: glibc's mallopt parameters (malloc.h) and the freed heap memory a process keeps.
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD, KEEP_FREED_BYTES = -1, -3, 32 << 20


def keep_freed_memory() -> bool:
    """Let the C library keep up to KEEP_FREED_BYTES of freed memory for the next allocation
    instead of giving it back to the system at once. The N x M sums (metrics._secure_sum)
    allocate and free chunk-sized temporaries (~0.5 MB) thousands of times; by default each
    comes back from the system as fresh pages, and their faults were ~0.1 s of system time
    in a Table I `uavjam evaluate` (issue 17 item 2). No number changes. False where the C
    library has no mallopt (not glibc)."""
    import ctypes

    try:
        libc = ctypes.CDLL(None)
        return bool(libc.mallopt(_M_MMAP_THRESHOLD, KEEP_FREED_BYTES)
                    and libc.mallopt(_M_TRIM_THRESHOLD, KEEP_FREED_BYTES))
    except (OSError, AttributeError):
        return False


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    keep_freed_memory()
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        names = ", ".join(n for n, _, _ in SUBCOMMANDS)
        sys.stderr.write(f"uavjam: a command is needed: one of {names} (see uavjam --help)\n")
        return 2
    try:
        return int(args.func(args) or 0)
    except UavjamError as e:  # the one place a branch becomes an exit status (errors.exit_code)
        sys.stderr.write(f"uavjam {args.command}: {e}\n")
        return exit_code(e)
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a further Ctrl-C must not turn 130 into -2
        sys.stderr.write(f"uavjam {args.command}: interrupted\n")
        return 130


if __name__ == "__main__":
    sys.exit(main())
