"""One-UAV plan files whose bytes must not change with the fleet (issue 18: K = 1 unchanged).

The cases below use only the API of main at ed1e42f (before the fleet). Their digests in
test_fleet_plan.py were made by running this file with a checkout without the fleet code
first on the path (ed1e42f for the plan file commit; main at e27cfad, which has the plan file
but not the fleet's solver and metrics, after main's own one-UAV changes):

    git archive REV uavjam_ros config | tar -x -C /tmp/ref
    cd /tmp && OPENBLAS_CORETYPE=Haswell PYTHONPATH=/tmp/ref \
        python WORKTREE/test/fleet_reference.py

test_fleet_plan.py runs the same cases with this checkout, in a fresh interpreter with
BLAS_ENV, and compares the SHA-256 of each file.
"""
from __future__ import annotations

import hashlib
import json
import sys
import tempfile
from pathlib import Path

#: OpenBLAS's kernels picked by name, not by CPU: they round differently (test_fleet_plan.py)
BLAS_ENV = {"OPENBLAS_CORETYPE": "Haswell"}
SHORT = "sitl_short.yaml"
#: A 60 s flight of 2 s slots (30) on 60 points: worst and cvar in a few seconds.
SHORT_60S = {"max_iterations": 3, "flight_time_s": 60.0, "slot_s": 2.0, "opt_sample_points": 60}
#: (name, scenario file, overrides, objective, Eve for known/hover)
CASES = (
    ("straight-table1", "table1.yaml", {}, "straight", None),
    ("hover-table1", "table1.yaml", {}, "hover", (300.0, 70.0)),
    ("expected-short", SHORT, {"max_iterations": 3}, "expected", None),
    ("known-short", SHORT, {"max_iterations": 3}, "known", (300.0, 70.0)),
    ("coverage-short", SHORT, {"max_iterations": 2}, "coverage", None),
    ("worst-short", SHORT, SHORT_60S, "worst", None),
    ("cvar-short", SHORT, SHORT_60S, "cvar", None),
)


def case_digest(case: tuple, extra_overrides: dict | None = None) -> str:
    """The SHA-256 of the plan file `uavjam plan` would write for the case (solve_s and the
    solver's step_times_s zeroed: the only fields that depend on the clock)."""
    from uavjam_ros.planfile import write_plan
    from uavjam_ros.planning import make_plan
    from uavjam_ros.resources import default_file
    from uavjam_ros.scenario import load_scenario

    _, file, overrides, objective, eve = case
    sc = load_scenario(default_file("scenarios", file), {**overrides, **(extra_overrides or {})})
    plan = make_plan(sc, objective, eve_xy_m=eve, exact_metrics=False).plan
    plan.solve_s = 0.0
    _zero_clock(plan.extra)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "plan.json"
        write_plan(path, plan)
        return hashlib.sha256(path.read_bytes()).hexdigest()


def short_path():
    from uavjam_ros.resources import default_file
    return default_file("scenarios", SHORT)


def _zero_clock(d) -> None:
    if isinstance(d, dict):
        for k, v in d.items():
            if k == "step_times_s":
                d[k] = {name: 0.0 for name in v}
            else:
                _zero_clock(v)
    elif isinstance(d, list):
        for v in d:
            _zero_clock(v)


if __name__ == "__main__":
    json.dump({c[0]: case_digest(c) for c in CASES}, sys.stdout, indent=1)
    print()
