"""The linter, as CI runs it: ruff (pinned in requirements.txt) finds nothing.

The command is the one issue 15 fixed: `ruff check --isolated --select F,E,W --line-length 99
uavjam_ros test bench`. It fails, never skips, when ruff is missing from the venv.
"""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
RUFF_ARGS = ("check", "--isolated", "--select", "F,E,W", "--line-length", "99",
             "--output-format", "concise", "uavjam_ros", "test", "bench")


def _ruff() -> str:
    here = Path(sys.executable).parent / "ruff"
    found = str(here) if here.exists() else shutil.which("ruff")
    assert found, "ruff is not installed in the venv: run scripts/setup.sh (requirements.txt)"
    return found


def test_ruff_finds_nothing():
    r = subprocess.run([_ruff(), *RUFF_ARGS], cwd=REPO, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, f"ruff found problems:\n{r.stdout}{r.stderr}"


def test_ruff_can_fail(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("import os\n" + "x = 1  # " + "y" * 100 + "\n")
    r = subprocess.run([_ruff(), "check", "--isolated", "--select", "F,E,W", "--line-length",
                        "99", str(bad)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "F401" in r.stdout and "E501" in r.stdout, r.stdout
