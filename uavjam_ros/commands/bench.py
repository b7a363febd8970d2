"""`uavjam bench [--quick] [--iterations K] [--json FILE]`: the planner benchmark of issue 2.

Runs `bench/bench_planner.py` of the source tree (the benchmark and its naive cvxpy reference
are not installed with the package): the planner against the naive reference on Table I,
and the planner's scaling in N (600, 1200, 3000, 6000 slots) with peak memory.
"""
from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

BENCH_DIR = Path(__file__).resolve().parents[2] / "bench"


def _load():
    path = BENCH_DIR / "bench_planner.py"
    if not path.is_file():
        raise FileNotFoundError(f"bench: {path} not found (uavjam bench needs the source tree)")
    if str(BENCH_DIR) not in sys.path:
        sys.path.insert(0, str(BENCH_DIR))
    spec = importlib.util.spec_from_file_location("bench_planner", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def register(parser: argparse.ArgumentParser) -> None:
    try:
        _load().add_arguments(parser)
    except FileNotFoundError:
        pass  # run() reports it
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    return int(_load().run_from_args(args))
