"""bench/bench_monitor.py runs, and its vectorized and per-point results agree (no timing
is asserted: the machine is shared; the rates are printed)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parent.parent / "bench" / "bench_monitor.py"


def test_bench_monitor_reports_rates_and_agrees():
    r = subprocess.run([sys.executable, str(BENCH), "--flights", "1", "--naive-updates", "2",
                        "--json"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["points"] == 10_000 and out["slots"] == 600
    assert out["agree"] and out["max_abs_diff"] <= 1e-9
    assert out["monitor_updates_per_s"] > 0 and out["naive_updates_per_s"] > 0
    assert out["ratio"] == out["monitor_updates_per_s"] / out["naive_updates_per_s"]
    print(f"monitor {out['monitor_updates_per_s']:.0f}/s, per-point loop "
          f"{out['naive_updates_per_s']:.1f}/s, ratio {out['ratio']:.1f}")
