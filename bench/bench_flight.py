"""Fly the Table I plans on ArduCopter SITL and report issue 10's targets.

    python bench/bench_flight.py [--known known.json] [--expected expected.json]
                                 [--speedup 10] [--instance 8] [--out bench/results/flight]

Plans are made with `uavjam plan` when not given (known: Eve at 150,250). Each flight starts
its own SITL (-I instance) and stops it. Prints, per target, the measured value, the target,
and by how much it falls short.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from uavjam_ros.mavlink.sitl import Sitl  # noqa: E402

TARGETS = [  # plan, mode, what, target
    ("known", "offboard", "flown/planned secrecy at its Eve", 0.95),
    ("known", "mission", "flown/planned secrecy at its Eve", 0.90),
    ("expected", "offboard", "flown/planned expected secrecy", 0.97),
    ("known", "offboard", "max horizontal error [m]", 5.0),
    ("expected", "offboard", "max horizontal error [m]", 5.0),
]


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uavjam_ros.cli", *args], cwd=REPO,
                          capture_output=True, text=True)


def ensure_plan(path: str | None, objective: str, out: Path) -> Path:
    if path:
        return Path(path)
    p = out / f"{objective}.json"
    if not p.exists():
        print(f"planning {objective} (Table I) ...", flush=True)
        r = cli("plan", "--objective", objective, "--eve", "150,250", "--out", str(p), "--quiet")
        if r.returncode != 0:
            sys.exit(f"bench_flight: uavjam plan failed: {r.stderr.strip()}")
    return p


def fly(plan: Path, mode: str, out: Path, instance: int, speedup: float) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    with Sitl(instance=instance, speedup=speedup) as s:
        r = cli("fly", str(plan), "--connect", s.url, "--mode", mode, "--out", str(out))
    wall = time.monotonic() - t0
    if r.returncode != 0:
        sys.exit(f"bench_flight: fly {plan.name} {mode} failed ({r.returncode}): "
                 f"{r.stderr.strip().splitlines()[-1]}")
    rep = json.loads((out / "flight.json").read_text())
    rep["wall_s"] = wall
    return rep


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--known")
    ap.add_argument("--expected")
    ap.add_argument("--speedup", type=float, default=10.0)
    ap.add_argument("--instance", type=int, default=8)
    ap.add_argument("--out", default=str(REPO / "bench" / "results" / "flight"))
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    plans = {"known": ensure_plan(a.known, "known", out), "expected": ensure_plan(a.expected, "expected", out)}
    reps = {}
    for plan, mode in sorted({(t[0], t[1]) for t in TARGETS}):
        print(f"flying {plan} in {mode} mode at speed-up {a.speedup:g} ...", flush=True)
        reps[(plan, mode)] = fly(plans[plan], mode, out / f"{plan}_{mode}", a.instance, a.speedup)
        r = reps[(plan, mode)]
        print(f"  {r['rows']} rows, wall {r['wall_s']:.1f} s, max error {r['max_horizontal_error_m']:.2f} m, "
              f"max lateness {r['max_lateness_s']:.2f} s", flush=True)
    print()
    print(f"{'plan':9} {'mode':9} {'measure':36} {'value':>8} {'target':>8}  verdict")
    rows = []
    for plan, mode, what, target in TARGETS:
        r = reps[(plan, mode)]
        if what.startswith("max horizontal"):
            v = r["max_horizontal_error_m"]
            ok, short = v <= target, f"{v - target:+.2f} m over" if v > target else "met"
        else:
            v = r["ratio_at_candidates"][0] if "Eve" in what else r["ratio_expected"]
            ok, short = v >= target, f"short by {target - v:.3f}" if v < target else "met"
        rows.append({"plan": plan, "mode": mode, "measure": what, "value": v, "target": target, "met": ok})
        print(f"{plan:9} {mode:9} {what:36} {v:8.3f} {target:8.3f}  {short}")
    (out / "targets.json").write_text(json.dumps(rows, indent=1) + "\n")
    for (plan, mode), r in sorted(reps.items()):
        pl, fl = r["planned"], r["flown"]
        print(f"{plan}/{mode}: expected planned {pl['expected_bps_hz']:.4f} flown {fl['expected_bps_hz']:.4f}; "
              f"at Eve (150,250) planned {pl['at_candidates'][0]['secrecy_bps_hz']:.4f} "
              f"flown {fl['at_candidates'][0]['secrecy_bps_hz']:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
