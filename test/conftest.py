"""Shared fixtures: loopback-only DDS, a ROS domain per test, and a hard ROS check.

Import order matters: the environment below is set when pytest imports this conftest,
before any test module (or anything it imports) can load rclpy, so every participant
of this session discovers peers on loopback only.
"""
from __future__ import annotations

import importlib
import itertools
import os
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
if str(REPO_ROOT) not in sys.path:  # `uavjam_ros` also without `pip install -e .`
    sys.path.insert(0, str(REPO_ROOT))

from uavjam_ros import rosenv  # noqa: E402  (no rclpy import)

# ---- environment for the whole session, from the very start -----------------------
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["ROS_STATIC_PEERS"] = ""
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")

_MAX_ID = rosenv.AUTO_DOMAIN_MAX  # ids 1..101: never 0, the default every stray ROS uses
_counter = itertools.count()


def _domain_range() -> tuple[int, int]:
    """The ids this run may use: 1..101, or UAVJAM_TEST_DOMAINS=LO-HI (within
    1..rosenv.MAX_DOMAIN_ID), so that two test runs on one machine stay apart."""
    spec = os.environ.get("UAVJAM_TEST_DOMAINS", "")
    if not spec:
        return 1, _MAX_ID
    try:
        lo, hi = (int(v) for v in spec.split("-"))
    except ValueError:
        raise SystemExit(f"UAVJAM_TEST_DOMAINS: expected LO-HI, got {spec!r}") from None
    if not 1 <= lo <= hi <= rosenv.MAX_DOMAIN_ID:
        raise SystemExit(f"UAVJAM_TEST_DOMAINS: need 1 <= LO <= HI <= "
                         f"{rosenv.MAX_DOMAIN_ID}, got {spec!r}")
    return lo, hi


_LO, _HI = _domain_range()


def _next_domain_id() -> int:
    """A domain id distinct per test within a worker, and spread across worker pids."""
    return _LO + (os.getpid() * 37 + next(_counter)) % (_HI - _LO + 1)


# A session default, so that nothing in this process ever lands on domain 0.
os.environ["ROS_DOMAIN_ID"] = str(_next_domain_id())

_ROS_HINT = (
    "run the tests with `bash scripts/run_tests.sh` (it builds .ros_ws and sources "
    "scripts/env.sh), or `bash scripts/setup.sh && source scripts/env.sh` first"
)


def _check_ros() -> str | None:
    """None when rclpy and uavjam_msgs import, else a one-paragraph reason."""
    problems = []
    for mod in ("rclpy", "uavjam_msgs.msg"):
        try:
            importlib.import_module(mod)
        except Exception as exc:  # ImportError, or OSError from a missing .so
            problems.append(f"cannot import {mod}: {type(exc).__name__}: {exc}")
    if not problems:
        return None
    return ("ROS 2 is not usable in this test process:\n  " + "\n  ".join(problems)
            + f"\n{_ROS_HINT}")


@pytest.fixture(scope="session")
def ros_available() -> None:
    """Fail (never skip) every test that needs ROS when rclpy/uavjam_msgs are missing."""
    reason = _check_ros()
    if reason is not None:
        pytest.fail(reason, pytrace=False)


@pytest.fixture(autouse=True)
def _ros_marker_check(request: pytest.FixtureRequest) -> None:
    if request.node.get_closest_marker("ros") is not None:
        request.getfixturevalue("ros_available")


@pytest.fixture
def ros_domain_id(ros_available: None, monkeypatch: pytest.MonkeyPatch) -> int:
    """A ROS_DOMAIN_ID of this test's own (in 1..101 unless UAVJAM_TEST_DOMAINS says).

    Also set in os.environ for the test.
    """
    domain_id = _next_domain_id()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
    return domain_id


@pytest.fixture
def ros_env(ros_domain_id: int) -> dict[str, str]:
    """Environment for node subprocesses on this test's domain (loopback only)."""
    return rosenv.ros_environment(ros_domain_id)
