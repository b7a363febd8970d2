"""End-to-end speed of the CLI against a base commit (issue 17 item 2), in one run.

    .venv/bin/python bench/bench_e2e.py [--base 438f540] [--reps 3] [--cases a,b]
                                        [--sweep [--sweep-reps 2]]

Makes a git worktree of the base commit in a temporary folder (removed at the end) and runs
the base code and this tree's code ALTERNATELY, with the same venv, as users run them: each
command a fresh process (imports included) with PYTHONPATH at one tree, in a neutral working
folder, with both trees byte-compiled beforehand into one cache under the temporary folder
(as an installed package is; the environment may set PYTHONDONTWRITEBYTECODE, and then every
run would compile the modules it imports again). Cases (Table I): `plan` with the expected,
known (Eve at 150,250) and cvar objectives,
and `evaluate` (of the base's expected plan, with the exact ergodic rates); `--sweep` adds
the paper sweep (the base's `config/sweeps/paper.yaml` run by both, 2 workers; minutes; the
base's `worst` rows were wrong, issue 17 item 1, and there only the objective is checked: not
lower). Prints per-case median times and
their ratio (base / new; the machine may be shared, so only ratios of the same run count),
the same for their CPU time (user + system, less noisy on a shared machine), and checks
that every number the two report agrees: 1e-6 relative (1e-12 absolute near 0),
the exact ergodic rates 1e-9, and no objective below the base's.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import os
import resource
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
REL_TOL, EXACT_TOL, ABS_TOL = 1e-6, 1e-9, 1e-12
CASES = {
    "plan expected": ["plan", "--quiet"],
    "plan known": ["plan", "--quiet", "--objective", "known", "--eve", "150,250"],
    "plan cvar": ["plan", "--quiet", "--objective", "cvar"],
    "evaluate": ["evaluate", "--json"],
}


def children_cpu_s() -> float:
    """User + system CPU seconds of the waited-for child processes so far."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def tree_env(tree: Path, pycache: Path) -> dict[str, str]:
    """The environment of a run of `tree`: it first on the path, byte code read from (and
    written to) `pycache`."""
    env = dict(os.environ, PYTHONPYCACHEPREFIX=str(pycache), PYTHONPATH=os.pathsep.join(
        [str(tree)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def compile_tree(tree: Path, pycache: Path) -> None:
    """Byte-compile the tree's package into `pycache` (untimed), as `pip install` does."""
    subprocess.run([sys.executable, "-m", "compileall", "-q", str(tree / "uavjam_ros")],
                   env=tree_env(tree, pycache), check=True, stdout=subprocess.DEVNULL)


def run(tree: Path, args: list[str], cwd: Path, timeout_s: float) -> tuple[float, float, str]:
    """Wall and CPU time of `python -m uavjam_ros.cli ARGS` with `tree` first on the path
    (CPU: user + system of it and the processes it waited for, less noisy on a shared
    machine than the wall time), byte code from the cache next to `cwd` (`compile_tree`)."""
    env = tree_env(tree, cwd.parent / "pycache")
    c0, t0 = children_cpu_s(), time.perf_counter()
    # its own session, so a timeout stops the sweep's worker processes too
    r = subprocess.Popen([sys.executable, "-m", "uavjam_ros.cli", *args], cwd=cwd, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    try:
        out, err = r.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(r.pid, signal.SIGKILL)
        r.communicate()
        raise RuntimeError(f"{tree.name}: {' '.join(args)}: over {timeout_s:g} s") from None
    dt, cpu = time.perf_counter() - t0, children_cpu_s() - c0
    if r.returncode != 0:
        raise RuntimeError(f"{tree.name}: {' '.join(args)}: exit {r.returncode}: "
                           f"{(err.strip().splitlines() or [''])[-1]}")
    return dt, cpu, out


def compare(a, b, path: str = "", exact: bool = False) -> list[str]:
    """Every number of `a` against `b` (nested dicts and lists): the differences too large."""
    if isinstance(a, dict):
        return [m for k in a if k not in ("solve_s", "wall_s", "timing", "history")
                for m in compare(a[k], b.get(k), f"{path}.{k}", exact or k == "exact_ergodic")]
    if isinstance(a, list):
        if not isinstance(b, list) or len(a) != len(b):
            return [f"{path}: lengths differ"]
        return [m for i, (x, y) in enumerate(zip(a, b))
                for m in compare(x, y, f"{path}[{i}]", exact)]
    if isinstance(a, float) and not isinstance(a, bool):
        tol = EXACT_TOL if exact else REL_TOL
        if b is None or not math.isclose(a, b, rel_tol=tol, abs_tol=ABS_TOL):
            return [f"{path}: {a!r} vs {b!r}"]
    return []


def plan_checks(old_file: Path, new_file: Path) -> list[str]:
    """The plan files' metrics agree, and the new objective is not below the base's."""
    old, new = (json.loads(f.read_text()) for f in (old_file, new_file))
    bad = compare(old["metrics"], new["metrics"], "metrics")
    o, n = old["metrics"]["objective_bps_hz"], new["metrics"]["objective_bps_hz"]
    if n < o - ABS_TOL - REL_TOL * abs(o):
        bad.append(f"objective fell: {o!r} -> {n!r}")
    return bad


# The base's `worst` plans are wrong (issue 17 item 1: its Q step never moved the path), so
# their numbers may move; they may only not get worse.
FIXED_METHODS = ("worst",)
NOT_NUMBERS = ("index", "point_id", "eve_index", "key", "plan_file", "message")
# Issue 17 item 1: no jamming in the slots where Alice is silent, so the mean jamming power
# may fall (every other number, the objectives included, must still agree).
MAY_FALL = ("jam_power_mean_w",)


def sweep_checks(old_dir: Path, new_dir: Path) -> list[str]:
    """rows.csv of the two sweeps: every numeric cell agrees (times excluded), except in the
    rows of FIXED_METHODS, whose objective may only not be lower, and the MAY_FALL columns,
    which may be lower (printed)."""
    def rows(d):
        with open(d / "rows.csv", newline="") as f:
            return {r["index"]: r for r in csv.DictReader(f)}  # grid order, no wall times
    old, new = rows(old_dir), rows(new_dir)
    bad = [f"sweep: row {k} missing" for k in old if k not in new]
    fell: list[str] = []
    for k, r in old.items():
        if k not in new:
            continue
        if r["method"] != new[k]["method"] or r["group"] != new[k]["group"]:
            bad.append(f"sweep row {k}: {r['group']}/{r['method']} vs "
                       f"{new[k]['group']}/{new[k]['method']}")
            continue
        if r["method"] in FIXED_METHODS:
            o, n = float(r["objective_bps_hz"]), float(new[k]["objective_bps_hz"])
            if n < o - ABS_TOL - REL_TOL * abs(o):
                bad.append(f"sweep {k} {r['method']}: objective fell: {o!r} -> {n!r}")
            continue
        for col, v in r.items():
            if col in NOT_NUMBERS:
                continue
            try:
                x, y = float(v), float(new[k][col])
            except (TypeError, ValueError):
                continue
            tol = EXACT_TOL if col.startswith("exact_") else REL_TOL
            if col in MAY_FALL and y < x:
                fell.append(f"sweep {k} {r['group']}/{r['method']} {col}: {x:.6g} -> {y:.6g}")
            elif not math.isclose(x, y, rel_tol=tol, abs_tol=ABS_TOL):
                bad.append(f"sweep {k} {r['group']}/{r['method']} {col}: {x!r} vs {y!r}")
    if fell:
        print(f"{len(fell)} sweep cells fell as item 1 allows ({', '.join(MAY_FALL)}):")
        for line in fell:
            print("  " + line)
    return bad


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", default="438f540", help="the commit to compare with")
    ap.add_argument("--reps", type=int, default=3, help="repetitions per case and tree")
    ap.add_argument("--cases", default=",".join(CASES), help="comma-separated case names")
    ap.add_argument("--sweep", action="store_true", help="also the paper sweep (minutes)")
    ap.add_argument("--sweep-reps", type=int, default=1, help="repetitions of the sweep")
    ap.add_argument("--timeout", type=float, default=1800.0, help="seconds per command")
    args = ap.parse_args()
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    with tempfile.TemporaryDirectory(prefix="uavjam-bench-e2e.") as tmp_s:
        tmp = Path(tmp_s)
        base = tmp / "base"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(base),
                        args.base], check=True)
        try:
            return bench(base, tmp, cases, args)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)],
                           check=False)


def bench(base: Path, tmp: Path, cases: list[str], args) -> int:
    trees = {"base": base, "new": ROOT}
    work = tmp / "work"
    work.mkdir()
    for tree in trees.values():
        compile_tree(tree, tmp / "pycache")
    times: dict[str, dict[str, list[float]]] = {}
    cpus: dict[str, dict[str, list[float]]] = {}
    bad: list[str] = []
    ref_plan = work / "ref.plan.json"
    run(base, CASES["plan expected"] + ["--out", str(ref_plan)], work, args.timeout)
    todo = [(c, CASES[c]) for c in cases] + ([("sweep paper", None)] if args.sweep else [])
    for case, cmd in todo:
        reps = args.sweep_reps if cmd is None else args.reps
        times[case], cpus[case] = {"base": [], "new": []}, {"base": [], "new": []}
        outs: dict[str, object] = {}
        for rep in range(reps):
            for name in (("base", "new") if rep % 2 == 0 else ("new", "base")):
                if cmd is None:
                    out = work / f"sweep-{name}"
                    # the base's sweep file for both: the same grid (main's adds groups)
                    argv = ["sweep", str(base / "config" / "sweeps" / "paper.yaml"), "--out",
                            str(out), "--workers", "2",
                            "--no-progress", "--recompute"]
                elif case == "evaluate":
                    out, argv = None, cmd + [str(ref_plan)]
                else:
                    out = work / f"{case.replace(' ', '-')}-{name}.plan.json"
                    argv = cmd + ["--out", str(out)]
                dt, cpu, stdout = run(trees[name], argv, work, args.timeout)
                times[case][name].append(dt)
                cpus[case][name].append(cpu)
                outs[name] = out if out is not None else json.loads(stdout)
                print(f"  {case:<14} {name:<4} rep {rep + 1}: {dt:7.2f} s wall, {cpu:7.2f} s CPU",
                      flush=True)
        if cmd is None:
            bad += sweep_checks(outs["base"], outs["new"])
        elif case == "evaluate":
            bad += compare(outs["base"], outs["new"], "evaluate")
        else:
            bad += plan_checks(outs["base"], outs["new"])
    report(times, cpus, bad, args.base)
    return 1 if bad else 0


def report(times, cpus, bad, base_name) -> None:
    print(f"\n{'case':<14} {'base ' + base_name:>14} {'new':>10} {'ratio':>7}   "
          f"{'CPU base':>9} {'new':>8} {'ratio':>7}  (medians, s)")
    summary = {}
    for case, t in times.items():
        tb, tn = statistics.median(t["base"]), statistics.median(t["new"])
        cb, cn = statistics.median(cpus[case]["base"]), statistics.median(cpus[case]["new"])
        summary[case] = {"base_s": tb, "new_s": tn, "ratio": tb / tn, "runs": len(t["new"]),
                         "base_cpu_s": cb, "new_cpu_s": cn, "cpu_ratio": cb / cn}
        print(f"{case:<14} {tb:>14.2f} {tn:>10.2f} {tb / tn:>6.2f}x   "
              f"{cb:>9.2f} {cn:>8.2f} {cb / cn:>6.2f}x")
    print(f"numbers agree (1e-6 relative, exact ergodic 1e-9, objectives not lower): "
          f"{'yes' if not bad else 'NO'}")
    for b in bad[:20]:
        print("  " + b)
    print(json.dumps(summary))


if __name__ == "__main__":
    sys.exit(main())
