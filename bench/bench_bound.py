"""The certificate of Table I's `expected` plan against a base commit's, in one run.

    .venv/bin/python bench/bench_bound.py [--base bdcbe03] [--reps 3] [--objective expected]

Loads the base commit's `uavjam_ros/bound.py` (from git, into a temporary file, as the module
`uavjam_ros._bound_base`, so its relative imports resolve to this tree's other modules) and
runs `certify(Table I, objective)` of the base and of this tree ALTERNATELY, each in a fresh
process pinned to core 0 (`taskset -c 0`, where present). Prints each run's bound, boxes,
`lam_a`, CPU (`time.process_time`) and wall time and the load average, then the medians and
the median ratio new / base (the machine may be shared: only ratios of the same run count)."""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHILD = r'''
import importlib.util, json, sys, time
from uavjam_ros.scenario import load_scenario
path, objective = sys.argv[1], sys.argv[2]
if path == "-":
    from uavjam_ros import bound as mod
else:
    spec = importlib.util.spec_from_file_location("uavjam_ros._bound_base", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
sc = load_scenario(None)
t, w = time.process_time(), time.perf_counter()
b = mod.certify(sc, objective)
print(json.dumps({"upper": b.upper_bps_hz, "boxes": b.boxes, "lam_a": b.lam_a,
                  "cpu_s": time.process_time() - t, "wall_s": time.perf_counter() - w}))
'''


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", default="bdcbe03")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--objective", default="expected")
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="uavjam-bench-bound."))
    try:
        base = tmp / "bound_base.py"
        base.write_text(subprocess.run(["git", "show", f"{a.base}:uavjam_ros/bound.py"],
                                       cwd=ROOT, check=True, capture_output=True,
                                       text=True).stdout)
        env = dict(os.environ, PYTHONPATH=f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
        pin = ["taskset", "-c", "0"] if shutil.which("taskset") else []
        runs: dict[str, list[dict]] = {"base": [], "new": []}
        for _ in range(a.reps):
            for name, path in (("base", str(base)), ("new", "-")):
                out = subprocess.run(pin + [sys.executable, "-c", CHILD, path, a.objective],
                                     env=env, cwd=tmp, check=True, capture_output=True,
                                     text=True).stdout
                r = json.loads(out.strip().splitlines()[-1])
                runs[name].append(r)
                print(name, r, "load", os.getloadavg(), flush=True)
        for key in ("upper", "cpu_s", "wall_s"):
            b, n = ([r[key] for r in runs[k]] for k in ("base", "new"))
            print(f"{key}: base {statistics.median(b):.6g}, new {statistics.median(n):.6g}, "
                  f"new / base {statistics.median(y / x for x, y in zip(b, n)):.3f}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
