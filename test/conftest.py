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

_MAX_ID = rosenv.MAX_DOMAIN_ID  # ids 1..101: never 0, the default every stray ROS uses
_counter = itertools.count()


def _next_domain_id() -> int:
    """A domain id distinct per test within a worker, and spread across worker pids."""
    return 1 + (os.getpid() * 37 + next(_counter)) % _MAX_ID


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
    return "ROS 2 is not usable in this test process:\n  " + "\n  ".join(problems) + f"\n{_ROS_HINT}"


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
    """A ROS_DOMAIN_ID in 1..101 of this test's own; also set in os.environ for the test."""
    domain_id = _next_domain_id()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
    return domain_id


@pytest.fixture
def ros_env(ros_domain_id: int) -> dict[str, str]:
    """Environment for node subprocesses on this test's domain (loopback only)."""
    return rosenv.ros_environment(ros_domain_id)
