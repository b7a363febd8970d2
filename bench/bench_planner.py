"""Planner benchmark (issue 2): the fast solver against a naive cvxpy reference, and its
scaling in the number of slots N.

    .venv/bin/python bench/bench_planner.py [--quick] [--iterations K] [--json FILE]
    uavjam bench [same options]

(a) Table I (T = 300 s, N = 600, 300 region points), objective `expected`, one start
    (`straight`): `uavjam_ros.solver.solve` and `bench/naive_reference.naive_solve` (cvxpy
    problems rebuilt at every step, every active (slot, point) term explicit, Clarabel) run
    the same number of iterations; prints both times, the per-step breakdown and the ratio.
(b) Scaling: N = 600, 1200, 3000, 6000 (T = 300 s, slot_s = 0.5, 0.25, 0.1, 0.05), the
    planner for a fixed number of iterations; time per iteration, ratio to N = 600, peak RSS.
    `--naive-scaling` also runs the reference at N = 1200.
(c) cvar against expected (issue 12): the planner at N = 600 from the same start, same number
    of iterations, per block and per iteration, in the same run; the ratio is judged (<= 2x).

Every run is a fresh child process (so each peak RSS is its own); the rel_tol stopping rule
is set to 1e-12 so both implementations do exactly the requested number of iterations (the
per-iteration time is what is compared). The machine may be shared: the two implementations
are timed in the same run and only ratios are judged. Goals: >= 10x faster than the
reference; N = 6000 costs <= 12x N = 600 per iteration; peak memory < 2 GiB.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

T_S = 300.0
SCALING_N = (600, 1200, 3000, 6000)
GOAL_RATIO = 10.0
GOAL_SCALING = 12.0
GOAL_PEAK_BYTES = 2 * 1024 ** 3
STEPS = ("source_power", "jam_power", "trajectory")


# ---- one measurement, in a child process ----------------------------------------------------
def _peak_rss_bytes() -> int:
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024  # Linux: KiB


def measure(kind: str, n_slots: int, iterations: int,
            objective: str = "expected") -> dict[str, Any]:
    """Run one solve in this process and return its times (call it in a fresh process)."""
    import numpy as np

    from uavjam_ros import solver
    from uavjam_ros.scenario import Scenario

    sc = Scenario().replace(flight_time_s=T_S, slot_s=T_S / n_slots, max_iterations=iterations,
                            rel_tol=1e-12)
    if kind == "naive":
        from naive_reference import naive_solve
        import warnings
        warnings.filterwarnings("ignore")
    rss_before = _peak_rss_bytes()
    t0 = time.perf_counter()
    if kind == "planner":
        res = solver.solve(sc, objective, init="straight")
        wall = time.perf_counter() - t0
        times, history, nit, extra = res.step_times_s, res.history, res.nit, {}
    elif kind == "naive":
        out = naive_solve(sc, objective, init="straight")
        wall = time.perf_counter() - t0
        times, history, nit = out["times"], out["history"], out["nit"]
        extra = {"breakdown": out["breakdown"],
                 "pairs_mean": {k: float(np.mean(v)) for k, v in out["pairs"].items()}}
    else:
        raise ValueError(kind)
    step_s = {k: float(np.sum(times[k])) for k in STEPS}
    iter_s = sum(step_s.values())
    return {"kind": kind, "n_slots": sc.n_slots, "slot_s": sc.slot_s,
            "points": sc.opt_sample_points,
            "objective": objective, "iterations": nit, "wall_s": wall, "steps_s": step_s,
            "per_iteration_s": iter_s / max(nit, 1),
            "per_step_per_iteration_s": {k: v / max(nit, 1) for k, v in step_s.items()},
            "history": [float(h) for h in history], "peak_rss_bytes": _peak_rss_bytes(),
            "rss_before_solve_bytes": rss_before, **extra}


def run_child(kind: str, n_slots: int, iterations: int, objective: str = "expected",
              timeout_s: float | None = None) -> dict[str, Any]:
    """`measure` in a fresh interpreter; returns its record (or an `error` record)."""
    cmd = [sys.executable, "-W", "ignore", str(Path(__file__).resolve()), "--child", kind,
           "--n", str(n_slots), "--iterations", str(iterations), "--objective", objective]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), str(HERE),
                                                       os.environ.get("PYTHONPATH", "")]))
    t0 = time.perf_counter()
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, env=env)
    except subprocess.TimeoutExpired:
        return {"kind": kind, "n_slots": n_slots, "error": f"timed out after {timeout_s:g} s"}
    if p.returncode != 0:
        tail = (p.stderr or p.stdout).strip().splitlines()[-3:]
        return {"kind": kind, "n_slots": n_slots,
                "error": " | ".join(tail) or f"exit {p.returncode}"}
    rec = json.loads(p.stdout.strip().splitlines()[-1])
    rec["process_s"] = time.perf_counter() - t0
    return rec


# ---- the report ------------------------------------------------------------------------------
def _mib(b: float) -> str:
    return f"{b / 2 ** 20:7.0f} MiB"


def _say(msg: str = "") -> None:
    print(msg, flush=True)


def compare(iterations: int) -> dict[str, Any]:
    _say(f"(a) Table I, T = {T_S:g} s, N = 600, objective expected, init straight, "
         f"{iterations} iterations each")
    fast = run_child("planner", 600, iterations)
    if "error" in fast:
        raise RuntimeError(f"planner run failed: {fast['error']}")
    _say(f"    planner: {fast['wall_s']:8.2f} s  ({fast['per_iteration_s']:.3f} s/iteration), "
         f"peak {_mib(fast['peak_rss_bytes']).strip()}")
    naive = run_child("naive", 600, iterations)
    if "error" in naive:
        raise RuntimeError(f"naive reference run failed: {naive['error']}")
    _say(f"    naive  : {naive['wall_s']:8.2f} s  ({naive['per_iteration_s']:.3f} s/iteration), "
         f"peak {_mib(naive['peak_rss_bytes']).strip()}, "
         f"mean active (slot, point) pairs per step {naive['pairs_mean']['jam_power']:.0f}")
    ratio = naive["per_iteration_s"] / fast["per_iteration_s"]
    _say()
    _say(f"    {'step':<14}{'planner s/it':>14}{'naive s/it':>12}{'ratio':>9}"
         f"{'naive build':>13}{'cvxpy compile':>15}{'Clarabel':>10}")
    for k in STEPS:
        a, b = fast["per_step_per_iteration_s"][k], naive["per_step_per_iteration_s"][k]
        bd = naive["breakdown"][k]
        nit = naive["iterations"]
        _say(f"    {k:<14}{a:14.3f}{b:12.3f}{b / a:9.1f}x{bd['build_s'] / nit:12.3f}"
             f"{bd['compile_s'] / nit:15.3f}{bd['solve_s'] / nit:10.3f}")
    _say(f"    {'total':<14}{fast['per_iteration_s']:14.3f}"
         f"{naive['per_iteration_s']:12.3f}{ratio:9.1f}x")
    hf, hn = fast["history"], naive["history"]
    rel = max(abs(a - b) / max(abs(a), 1e-12) for a, b in zip(hf, hn))
    _say(f"    objective after {iterations} iterations: planner {hf[-1]:.6f}, naive {hn[-1]:.6f} "
         f"bits/s/Hz (max relative difference over the history {rel:.1e})")
    verdict = "MET" if ratio >= GOAL_RATIO else "MISSED"
    _say(f"    speed-up {ratio:.1f}x per iteration (goal >= {GOAL_RATIO:g}x: {verdict})")
    return {"planner": fast, "naive": naive, "ratio_per_iteration": ratio,
            "ratio_wall": naive["wall_s"] / fast["wall_s"], "history_max_rel_diff": rel,
            "goal_met": ratio >= GOAL_RATIO}


def scaling(ns: tuple[int, ...], iterations: int, naive_n: int | None, naive_iterations: int,
            repeat: int = 1) -> dict[str, Any]:
    _say(f"(b) scaling in N (T = {T_S:g} s, 300 region points, planner, {iterations} iterations "
         f"per N, each N in a fresh process, best of {repeat})")
    _say(f"    {'N':>6}{'slot_s':>8}{'s/iteration':>13}{'vs N=600':>10}{'P_a':>8}{'P_u':>8}"
         f"{'Q':>8}{'total s':>9}{'peak RSS':>13}")
    rows = []
    base = None
    for n in ns:
        tries = [run_child("planner", n, iterations) for _ in range(max(1, repeat))]
        good = [t for t in tries if "error" not in t]
        r = min(good, key=lambda t: t["per_iteration_s"]) if good else tries[0]
        if good:
            r["per_iteration_all_s"] = [t["per_iteration_s"] for t in good]
            r["peak_rss_bytes"] = max(t["peak_rss_bytes"] for t in good)
        if "error" in r:
            _say(f"    {n:>6}  failed: {r['error']}")
            rows.append(r)
            continue
        if base is None and n == ns[0]:
            base = r["per_iteration_s"]
        r["ratio_to_first"] = r["per_iteration_s"] / base if base else None
        ps = r["per_step_per_iteration_s"]
        _say(f"    {n:>6}{r['slot_s']:8.3g}{r['per_iteration_s']:13.3f}{r['ratio_to_first']:9.1f}x"
             f"{ps['source_power']:8.3f}{ps['jam_power']:8.3f}{ps['trajectory']:8.3f}"
             f"{r['wall_s']:9.2f}{_mib(r['peak_rss_bytes']):>13}")
        rows.append(r)
    out: dict[str, Any] = {"rows": rows, "iterations": iterations}
    ok = [r for r in rows if "error" not in r]
    first = ok[0] if ok and ok[0]["n_slots"] == ns[0] else None
    last = next((r for r in ok if r["n_slots"] == max(ns)), None)
    if first is not None and last is not None and last is not first:
        growth = last["ratio_to_first"]
        peak = max(r["peak_rss_bytes"] for r in ok)
        out.update(growth=growth, peak_rss_bytes=peak, goal_memory_met=peak < GOAL_PEAK_BYTES)
        if first["n_slots"] == 600 and last["n_slots"] == 6000:
            out["goal_scaling_met"] = growth <= GOAL_SCALING
            verdict = (f" (goal <= {GOAL_SCALING:g}x: "
                       f"{'MET' if out['goal_scaling_met'] else 'MISSED'})")
        else:
            verdict = " (the goal is stated for 6000 vs 600)"
        _say(f"    N = {last['n_slots']} costs {growth:.1f}x N = {first['n_slots']} per iteration"
             f"{verdict}; peak RSS {peak / 2 ** 30:.2f} GiB (goal < 2 GiB: "
             f"{'MET' if out['goal_memory_met'] else 'MISSED'})")
    if naive_n:
        r = run_child("naive", naive_n, naive_iterations)
        out["naive"] = r
        if "error" in r:
            _say(f"    naive reference at N = {naive_n}: failed: {r['error']}")
        else:
            ref = next((x for x in ok if x["n_slots"] == naive_n), None)
            extra = (f", {r['per_iteration_s'] / ref['per_iteration_s']:.1f}x the planner"
                     if ref else "")
            _say(f"    naive reference at N = {naive_n}: {r['per_iteration_s']:.3f} s/iteration "
                 f"({naive_iterations} iterations{extra}), "
                 f"peak {_mib(r['peak_rss_bytes']).strip()}")
    return out


from uavjam_ros.solver.cvar import RU_COLUMNS  # noqa: E402

#: A cvar solve may cost at most this many times an expected solve per iteration (issue 12).
RISK_GOAL_RATIO = 2.0


def risk_compare(iterations: int) -> dict[str, Any]:
    """(c) cvar against expected: the planner at N = 600, same start and iterations, timed in
    this run; only the per-iteration ratio is judged."""
    _say(f"(c) cvar vs expected objective (N = 600, planner, {iterations} iterations each)")
    exp = run_child("planner", 600, iterations, "expected")
    cvar = run_child("planner", 600, iterations, "cvar")
    for r in (exp, cvar):
        if "error" in r:
            _say(f"    {r.get('objective', '?')}: failed: {r['error']}")
            return {"expected": exp, "cvar": cvar, "error": r["error"]}
    ratio = cvar["per_iteration_s"] / exp["per_iteration_s"]
    verdict = "MET" if ratio <= RISK_GOAL_RATIO else "MISSED"
    for name in STEPS:
        e, c = exp["per_step_per_iteration_s"][name], cvar["per_step_per_iteration_s"][name]
        _say(f"    {name:>12}: expected {e * 1e3:7.1f} ms, cvar {c * 1e3:7.1f} ms per iteration"
             + (f" ({c / e:.2f}x)" if e > 0 else ""))
    _say(f"    expected: {exp['per_iteration_s']:.3f} s/iteration, "
         f"cvar: {cvar['per_iteration_s']:.3f} "
         f"s/iteration -> {ratio:.2f}x (goal <= {RISK_GOAL_RATIO:g}x: {verdict}); cvar's steps "
         f"run up to {RU_COLUMNS} weighted expected steps each (solver/cvar.py)")
    return {"expected": exp, "cvar": cvar, "ratio_per_iteration": ratio,
            "goal_met": ratio <= RISK_GOAL_RATIO}


def run_benchmark(*, iterations: int = 5, scaling_iterations: int = 5,
                  ns: tuple[int, ...] = SCALING_N, naive_scaling: bool = False,
                  skip_compare: bool = False, json_path: str | None = None, repeat: int = 1
                  ) -> dict[str, Any]:
    t0 = time.perf_counter()
    import platform
    _say(f"uavjam planner benchmark -- python {platform.python_version()}, "
         f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    result: dict[str, Any] = {"python": platform.python_version(), "cpus": os.cpu_count()}
    if not skip_compare:
        result["compare"] = compare(iterations)
        _say()
    result["scaling"] = scaling(tuple(ns), scaling_iterations, 1200 if naive_scaling else None,
                                min(iterations, 3), repeat)
    _say()
    result["risk"] = risk_compare(scaling_iterations)
    result["total_s"] = time.perf_counter() - t0
    _say()
    _say(f"closing note: measured absolute times on this machine (load average "
         f"{os.getloadavg()[0]:.2f} at the end):")
    if "compare" in result:
        c = result["compare"]
        _say(f"  N = 600: planner {c['planner']['per_iteration_s']:.3f} s/iteration, naive cvxpy "
             f"reference {c['naive']['per_iteration_s']:.3f} s/iteration -> "
             f"{c['ratio_per_iteration']:.1f}x")
    for r in result["scaling"]["rows"]:
        if "error" not in r:
            _say(f"  N = {r['n_slots']:>5}: planner {r['per_iteration_s']:.3f} s/iteration, "
                 f"{r['wall_s']:.2f} s for {r['iterations']} iterations, peak RSS "
                 f"{_mib(r['peak_rss_bytes']).strip()}")
    _say(f"  benchmark total {result['total_s']:.0f} s")
    if json_path:
        Path(json_path).write_text(json.dumps(result, indent=2) + "\n")
        _say(f"  numbers written to {json_path}")
    return result


# ---- command line ------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--iterations", type=int, default=5, metavar="K",
                        help="iterations of both implementations in the comparison (default 5; "
                             "the reference takes ~1 min per iteration at N = 600)")
    parser.add_argument("--scaling-iterations", type=int, default=5, metavar="K",
                        help="planner iterations per N in the scaling table (default 5)")
    parser.add_argument("--ns", default=",".join(str(n) for n in SCALING_N), metavar="N,N,...",
                        help="slot counts of the scaling table "
                             "(T = 300 s; default 600,1200,3000,6000)")
    parser.add_argument("--naive-scaling", action="store_true",
                        help="also time the naive reference at N = 1200 (slow)")
    parser.add_argument("--skip-compare", action="store_true",
                        help="only the scaling table (no naive reference)")
    parser.add_argument("--repeat", type=int, default=2, metavar="R",
                        help="runs per N in the scaling table; the fastest counts (default 2: "
                             "the machine may be shared)")
    parser.add_argument("--quick", action="store_true",
                        help="smoke run: 2 iterations, N = 600, 1200 only")
    parser.add_argument("--json", default=None, metavar="FILE",
                        help="also save every number as JSON")


def run_from_args(args: argparse.Namespace) -> int:
    ns = tuple(int(x) for x in str(args.ns).split(",") if x.strip())
    iters, s_iters = args.iterations, args.scaling_iterations
    if args.quick:
        iters, s_iters, ns = (min(iters, 2), min(s_iters, 2),
                              tuple(n for n in ns if n <= 1200) or (600,))
    for n in ns:
        if n < 2 or abs(T_S / n * n - T_S) > 1e-9:
            raise ValueError(f"--ns: {n} is not a usable slot count")
    res = run_benchmark(iterations=iters, scaling_iterations=s_iters, ns=ns,
                        naive_scaling=args.naive_scaling, skip_compare=args.skip_compare,
                        json_path=args.json, repeat=1 if args.quick else args.repeat)
    return 0 if "error" not in json.dumps(res) else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_arguments(parser)
    parser.add_argument("--child", choices=("planner", "naive"), help=argparse.SUPPRESS)
    parser.add_argument("--n", type=int, default=600, help=argparse.SUPPRESS)
    parser.add_argument("--objective", default="expected", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        print(json.dumps(measure(args.child, args.n, args.iterations, args.objective)), flush=True)
        return 0
    return run_from_args(args)


if __name__ == "__main__":
    sys.exit(main())
