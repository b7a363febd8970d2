"""The `worst` objective's speed (issue 17): this checkout against a base commit, in one run.

    .venv/bin/python bench/bench_worst.py [--base REV] [--repeat R] [--e2e] [--table1-e2e]
                                          [--json FILE]

(a) Block steps: from each scenario's `expected` optimum (where the `worst` climb starts;
    Table I, config/scenarios/sitl_short.yaml, and Table I with 5 s slots, 80 points and
    `guard_alice_m: 400`), one `pa_step_worst`, `pu_step_worst` and `q_step_worst` each, by
    the base code and by this checkout, alternately, in fresh child processes; prints both
    times, the ratio base/new and the objective (in the phase the ascent climbs) after each.
(b) `--e2e`: `solver.solve(sc, "worst")` by both on sitl_short and guard-400 (`--table1-e2e`
    adds Table I, ~8 min for the base code): time, ratio, and the largest relative difference
    of the objective, the tie-break and the history.

The base code is `git archive REV` unpacked in a temporary directory and put first on the
children's PYTHONPATH (same venv). The machine may be shared: only ratios are judged.
"""
from __future__ import annotations

import argparse
import json
import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
#: The commit before the worst-case speed work (main after the solverfix helper's fix).
DEFAULT_BASE = "352a9e4"
SCENARIOS = ("table1", "sitl_short", "guard400")
STEPS = ("source_power", "jam_power", "trajectory")


def scenario(name: str):
    from uavjam_ros.scenario import Scenario, load_scenario
    if name == "table1":
        return Scenario()
    if name == "sitl_short":
        return load_scenario(ROOT / "config" / "scenarios" / "sitl_short.yaml")
    return Scenario(slot_s=5.0, opt_sample_points=80).replace(guard_alice_m=400.0)


# ---- children (run with the code under test first on sys.path) -----------------------------
def child_steps(iterate_file: str) -> dict[str, Any]:
    from uavjam_ros.solver import worst
    from uavjam_ros.solver.problem import Phase, ProblemData
    with open(iterate_file, "rb") as fh:
        sc, q, pa, pu = pickle.load(fh)
    d = ProblemData(sc, "worst", None)
    phase = Phase.LOWER_BOUND if d.objective_value(q, pa, pu) <= 0.0 else Phase.TRUE
    out: dict[str, Any] = {"phase": phase.name, "f0": d.objective_value(q, pa, pu, phase)}
    steps = {"source_power": lambda: (q, worst.pa_step_worst(d, q, pa, pu, phase), pu),
             "jam_power": lambda: (q, pa, worst.pu_step_worst(d, q, pa, pu, phase)),
             "trajectory": lambda: (worst.q_step_worst(d, q, pa, pu, 1e-5, phase), pa, pu)}
    for name, step in steps.items():
        t0 = time.perf_counter()
        cand = step()
        out[name + "_s"] = time.perf_counter() - t0
        out[name + "_f"] = d.objective_value(*cand, phase)
    return out


def child_solve(name: str) -> dict[str, Any]:
    from uavjam_ros import solver
    t0 = time.perf_counter()
    r = solver.solve(scenario(name), "worst")
    p = r.plan
    return {"wall_s": time.perf_counter() - t0, "fun": r.fun, "nit": r.nit,
            "history": [float(h) for h in r.history], "message": r.message,
            "q": p.q_xy_m.tolist(), "pa": p.source_power_w.tolist(), "pu": p.jam_power_w.tolist()}


# ---- parent --------------------------------------------------------------------------------
def run_child(code: Path, args: list[str], timeout_s: float = 3600.0) -> dict[str, Any]:
    env = dict(os.environ, PYTHONPATH=f"{code}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    p = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", *args],
                       capture_output=True, text=True, timeout=timeout_s, env=env, cwd=code)
    if p.returncode != 0:
        raise RuntimeError(f"child {args} in {code} failed: {p.stderr.strip()[-2000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def unpack(rev: str, into: Path) -> Path:
    arch = subprocess.run(["git", "-C", str(ROOT), "archive", rev], capture_output=True,
                          check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=arch, check=True)
    return into


def rel_diff(a: float, b: float) -> float:
    return abs(a - b) / max(abs(a), abs(b), 1e-300) if a != b else 0.0


def bench_steps(codes: dict[str, Path], tmp: Path, repeat: int) -> dict[str, Any]:
    from uavjam_ros import solver
    res: dict[str, Any] = {}
    for name in SCENARIOS:
        sc = scenario(name)
        p = solver.solve(sc, "expected").plan
        it_file = tmp / f"{name}.pkl"
        with open(it_file, "wb") as fh:
            pickle.dump((sc, p.q_xy_m, p.source_power_w, p.jam_power_w), fh)
        runs: dict[str, list[dict[str, Any]]] = {k: [] for k in codes}
        for _ in range(repeat):
            for k, code in codes.items():  # alternate, so load changes hit both alike
                runs[k].append(run_child(code, ["steps", str(it_file)]))
        best = {k: {s: min(r[s + "_s"] for r in v) for s in STEPS} for k, v in runs.items()}
        res[name] = {"runs": runs, "best_s": best}
        print(f"\n{name} ({runs['new'][0]['phase']} phase, objective at the start "
              f"{runs['new'][0]['f0']:.6g})")
        print(f"  {'step':<13} {'base s':>8} {'new s':>8} {'ratio':>7}   objective after: "
              "base / new")
        for s in STEPS:
            fb, fn = runs["base"][0][s + "_f"], runs["new"][0][s + "_f"]
            print(f"  {s:<13} {best['base'][s]:8.3f} {best['new'][s]:8.3f} "
                  f"{best['base'][s] / best['new'][s]:6.1f}x   {fb:.9g} / {fn:.9g}")
        tb, tn = (sum(best[k].values()) for k in ("base", "new"))
        print(f"  {'one iteration':<13} {tb:8.3f} {tn:8.3f} {tb / tn:6.1f}x")
    return res


def bench_e2e(codes: dict[str, Path], names: list[str]) -> dict[str, Any]:
    import numpy as np
    res: dict[str, Any] = {}
    for name in names:
        r = {k: run_child(code, ["solve", name]) for k, code in codes.items()}
        b, n = r["base"], r["new"]
        hist = (max(rel_diff(x, y) for x, y in zip(b["history"], n["history"]))
                if len(b["history"]) == len(n["history"]) else float("nan"))
        dq = float(np.abs(np.array(b["q"]) - np.array(n["q"])).max())
        res[name] = {"base": b, "new": n, "ratio": b["wall_s"] / n["wall_s"],
                     "fun_rel": rel_diff(b["fun"], n["fun"]), "history_rel": hist,
                     "path_max_m": dq}
        print(f"\n{name}: solve(worst) base {b['wall_s']:.1f} s ({b['nit']} it), new "
              f"{n['wall_s']:.1f} s ({n['nit']} it), ratio {res[name]['ratio']:.1f}x")
        print(f"  objective base {b['fun']:.12g} new {n['fun']:.12g} (rel diff "
              f"{res[name]['fun_rel']:.1e}); history rel diff {hist:.1e}; path differs by "
              f"{dq:.2e} m at most")
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", default=DEFAULT_BASE, help="the commit to compare with")
    ap.add_argument("--repeat", type=int, default=2, help="runs of each step benchmark")
    ap.add_argument("--e2e", action="store_true", help="also solve(worst) end to end")
    ap.add_argument("--table1-e2e", action="store_true", help="... on Table I too (slow)")
    ap.add_argument("--json", default=None, metavar="FILE")
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        kind, arg = args.child
        print(json.dumps(child_steps(arg) if kind == "steps" else child_solve(arg)))
        return 0
    sys.path.insert(0, str(ROOT))
    with tempfile.TemporaryDirectory(prefix="bench_worst_") as td:
        tmp = Path(td)
        (tmp / "base").mkdir()
        codes = {"base": unpack(args.base, tmp / "base"), "new": ROOT}
        out: dict[str, Any] = {"base": args.base, "steps": bench_steps(codes, tmp, args.repeat)}
        if args.e2e or args.table1_e2e:
            names = ["sitl_short", "guard400"] + (["table1"] if args.table1_e2e else [])
            out["e2e"] = bench_e2e(codes, names)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
