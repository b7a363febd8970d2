"""Fly the Table I plans on ArduCopter SITL and report issue 10's targets.

    python bench/bench_flight.py [--known known.json] [--expected expected.json]
                                 [--speedup 10] [--instance 8] [--out bench/results/flight]

    python bench/bench_flight.py --wind [--speeds 0,4,8,12] [--dirs 0,90,180,270]
                                 [--scenario config/scenarios/sitl_short.yaml]

Plans are made with `uavjam plan` when not given (known: Eve at 150,250). Each flight starts
its own SITL (-I instance) and stops it. Prints, per target, the measured value, the target,
and by how much it falls short. With --wind (issue 16 item 5): offboard flights of both plans
in SITL wind (`uavjam fly --wind`; turbulence speed/4, at most 3 m/s) from each direction,
and the known plan in mission mode; prints the table (flown/planned, largest error,
lateness) and issue 16's targets. --angle-max-deg 45 flies with a 45 deg lean limit.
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


WIND_TARGETS = [  # plan, mode, wind m/s, what, target (>= for ratios, <= for errors)
    ("known", "offboard", 8.0, "ratio", 0.97), ("known", "offboard", 8.0, "error_m", 10.0),
    ("known", "offboard", 12.0, "ratio", 0.93), ("known", "offboard", 12.0, "error_m", 15.0),
    ("expected", "offboard", 12.0, "ratio", 0.99), ("known", "mission", 8.0, "ratio", 0.95),
]


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uavjam_ros.cli", *args], cwd=REPO,
                          capture_output=True, text=True)


def ensure_plan(path: str | None, objective: str, out: Path, scenario: str | None = None
                ) -> Path:
    if path:
        return Path(path)
    p = out / f"{objective}.json"
    if not p.exists():
        print(f"planning {objective} ({scenario or 'Table I'}) ...", flush=True)
        sc = ["--scenario", scenario] if scenario else []
        r = cli("plan", *sc, "--objective", objective, "--eve", "150,250", "--out", str(p),
                "--quiet")
        if r.returncode != 0:
            sys.exit(f"bench_flight: uavjam plan failed: {r.stderr.strip()}")
    return p


def fly(plan: Path, mode: str, out: Path, instance: int, speedup: float,
        wind: str | None = None, extra: tuple[str, ...] = (), retry: bool = True) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    with Sitl(instance=instance, speedup=speedup) as s:
        r = cli("fly", str(plan), "--connect", s.url, "--mode", mode, "--out", str(out),
                *(["--wind", wind] if wind else []), *extra)
    wall = time.monotonic() - t0
    if r.returncode != 0 and retry:
        print(f"  fly failed ({r.returncode}: {r.stderr.strip().splitlines()[-1]}); once more",
              flush=True)
        return fly(plan, mode, out, instance, speedup, wind, extra, retry=False)
    if r.returncode != 0:
        sys.exit(f"bench_flight: fly {plan.name} {mode} failed ({r.returncode}): "
                 f"{r.stderr.strip().splitlines()[-1]}")
    rep = json.loads((out / "flight.json").read_text())
    rep["wall_s"] = wall
    return rep


def wind_cells(speeds: list[float], dirs: list[float]) -> list[tuple[str, str, float, float]]:
    """(plan, mode, speed, from) to fly: both plans offboard and the known plan in mission
    mode, at every speed and direction (calm once)."""
    cells = []
    for v in speeds:
        for d in (dirs[:1] if v == 0 else dirs):
            cells += [("known", "offboard", v, d), ("expected", "offboard", v, d),
                      ("known", "mission", v, d)]
    return cells


def wind_bench(a: argparse.Namespace, out: Path) -> int:
    """Issue 16 item 5: the table of flights in wind and its targets."""
    plans = {o: ensure_plan(getattr(a, o), o, out, a.scenario) for o in ("known", "expected")}
    res = []
    for plan, mode, v, d in wind_cells([float(x) for x in a.speeds.split(",")],
                                       [float(x) for x in a.dirs.split(",")]):
        turb = min(v / 4, 3.0)
        print(f"flying {plan} {mode} in wind {v:g} m/s from {d:g} deg, turbulence {turb:g} ...",
              flush=True)
        extra = ("--angle-max-deg", f"{a.angle_max_deg:g}") if a.angle_max_deg else ()
        cell = out / f"{plan}_{mode}_w{v:g}_{d:g}"
        if a.resume and (cell / "flight.json").is_file():
            r = {**json.loads((cell / "flight.json").read_text()), "wall_s": float("nan")}
        else:
            r = fly(plans[plan], mode, cell, a.instance, a.speedup, f"{v:g},{d:g},{turb:g}",
                    extra)
        ratio = r["ratio_at_candidates"][0] if plan == "known" else r["ratio_expected"]
        tr = r["tracking"]
        res.append({"plan": plan, "mode": mode, "wind_mps": v, "from_deg": d, "turb_mps": turb,
                    "ratio": ratio, "error_m": tr["error_m"]["max"],
                    "error_p95_m": tr["error_m"]["p95"], "late_p95_s": tr["lateness_s"]["p95"],
                    "late_max_s": tr["lateness_s"]["max"], "wall_s": r["wall_s"],
                    "setpoint_gaps": r.get("setpoint_gaps", [])})
        print(f"  flown/planned {ratio:.3f}, largest error {tr['error_m']['max']:.1f} m, "
              f"lateness p95 {tr['lateness_s']['p95']:.1f} s (wall {r['wall_s']:.0f} s)",
              flush=True)
    print("\n| plan | mode | wind | flown / planned | largest error | error p95 | late p95 | "
          "late max |\n|---|---|---|---|---|---|---|---|")
    for c in res:
        print(f"| {c['plan']} | {c['mode']} | {c['wind_mps']:g} m/s from {c['from_deg']:g}, "
              f"turb {c['turb_mps']:g} | {c['ratio']:.3f} | {c['error_m']:.1f} m | "
              f"{c['error_p95_m']:.1f} m | {c['late_p95_s']:.1f} s | {c['late_max_s']:.1f} s |")
    print("\ntargets (worst over the directions flown):")
    for plan, mode, v, what, target in WIND_TARGETS:
        got = [c[what] for c in res if (c["plan"], c["mode"], c["wind_mps"]) == (plan, mode, v)]
        if not got:
            print(f"  {plan} {mode} {v:g} m/s {what}: not flown")
            continue
        worst = min(got) if what == "ratio" else max(got)
        ok = worst >= target if what == "ratio" else worst <= target
        print(f"  {plan} {mode} {v:g} m/s {what}: {worst:.3f} vs {target:g}: "
              f"{'met' if ok else f'missed by {abs(worst - target):.3f}'}")
    (out / "wind.json").write_text(json.dumps(res, indent=1) + "\n")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--known")
    ap.add_argument("--expected")
    ap.add_argument("--speedup", type=float, default=10.0)
    ap.add_argument("--instance", type=int, default=8)
    ap.add_argument("--out", default=str(REPO / "bench" / "results" / "flight"))
    ap.add_argument("--wind", action="store_true", help="issue 16's flights in SITL wind")
    ap.add_argument("--speeds", default="0,4,8,12", help="--wind: wind speeds, m/s")
    ap.add_argument("--dirs", default="0,90,180,270", help="--wind: where it comes from, deg")
    ap.add_argument("--scenario", help="plan on this scenario instead of Table I")
    ap.add_argument("--resume", action="store_true",
                    help="--wind: keep the flights already in --out (their flight.json)")
    ap.add_argument("--angle-max-deg", type=float, default=0.0,
                    help="--wind: fly with this lean-angle limit (uavjam fly --angle-max-deg; "
                         "default 0: the vehicle's, 30 deg)")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    if a.wind:
        return wind_bench(a, out)
    plans = {"known": ensure_plan(a.known, "known", out),
             "expected": ensure_plan(a.expected, "expected", out)}
    reps = {}
    for plan, mode in sorted({(t[0], t[1]) for t in TARGETS}):
        print(f"flying {plan} in {mode} mode at speed-up {a.speedup:g} ...", flush=True)
        reps[(plan, mode)] = fly(plans[plan], mode, out / f"{plan}_{mode}", a.instance, a.speedup)
        r = reps[(plan, mode)]
        print(f"  {r['rows']} rows, wall {r['wall_s']:.1f} s, max error "
              f"{r['max_horizontal_error_m']:.2f} m, "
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
        rows.append({"plan": plan, "mode": mode, "measure": what, "value": v, "target": target,
                     "met": ok})
        print(f"{plan:9} {mode:9} {what:36} {v:8.3f} {target:8.3f}  {short}")
    (out / "targets.json").write_text(json.dumps(rows, indent=1) + "\n")
    for (plan, mode), r in sorted(reps.items()):
        pl, fl = r["planned"], r["flown"]
        print(f"{plan}/{mode}: expected planned {pl['expected_bps_hz']:.4f} flown "
              f"{fl['expected_bps_hz']:.4f}; "
              f"at Eve (150,250) planned {pl['at_candidates'][0]['secrecy_bps_hz']:.4f} "
              f"flown {fl['at_candidates'][0]['secrecy_bps_hz']:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
