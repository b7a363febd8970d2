"""`main()` of every node: init, spin, clean shutdown on Ctrl-C, one-line start-up errors.

Uses ``rclpy.init(args=...)`` / ``rclpy.try_shutdown()`` in try/finally (Jazzy has no
``with rclpy.init():``). A bad parameter or scenario at start-up is one line on stderr and
exit status 2, like the CLI.

A node whose fully-qualified name (namespace and name) is taken in its ROS domain refuses to
start (``check_name_free``: one line naming it, exit status 2): two planners of one name
would both answer ~/replan and both publish plans.

Ctrl-C in a terminal running ``ros2 launch`` reaches every node twice: the terminal sends
SIGINT to the whole process group, and launch forwards its own. The first one stops the
node; SIGINT is then ignored, so the second cannot break the clean-up with a
``KeyboardInterrupt`` traceback. rclpy keeps handling SIGTERM. The Python handler runs
only between the executor's waits, hence the bounded wait.
"""
from __future__ import annotations

import os
import signal
import sys
import time
from typing import Any

from ..errors import UsageError

#: How long a starting node listens for a node of its own name [s] (discovery on loopback).
NAME_CHECK_S = float(os.environ.get("UAVJAM_NAME_CHECK_S", "2.0"))


def run_node(node_class: type, name: str, args: list[str] | None = None,
             threads: int = 1) -> int:
    import rclpy
    from rclpy.exceptions import ParameterException
    from rclpy.executors import (ExternalShutdownException, MultiThreadedExecutor,
                                 SingleThreadedExecutor)
    from rclpy.signals import SignalHandlerOptions

    from ..planfile import PlanFileError
    from ..scenario import ScenarioError

    die_with_parent()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.SIGTERM)
    signal.signal(signal.SIGINT, _interrupt_once)  # also if inherited ignored, as rclpy's own
    node: Any = None
    code = 0
    try:
        check_name_free(name)
        node = node_class()
        executor = (MultiThreadedExecutor(num_threads=threads) if threads > 1
                    else SingleThreadedExecutor())
        executor.add_node(node)
        while rclpy.ok():  # executor.spin(), waking at least every 0.2 s for a Ctrl-C
            executor.spin_once(timeout_sec=0.2)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ScenarioError, PlanFileError, ParameterException, ValueError) as e:
        msg = " ".join(str(e).split())
        sys.stderr.write(f"{name}: {msg}\n")
        code = 2
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        if node is not None:
            stop = getattr(node, "shutdown", None)
            if callable(stop):
                stop()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def check_name_free(name: str, wait_s: float = NAME_CHECK_S) -> None:
    """UsageError if a node of the fully-qualified name this node would get (its name and
    namespace after the command line's remappings) is in the graph: a probe node of a name
    of its own watches discovery for `wait_s` first."""
    import rclpy

    fqn = _resolved_name(name)  # first: gone from the graph before the probe looks
    probe = rclpy.create_node(f"uavjam_name_check_{os.getpid()}", use_global_arguments=False,
                              start_parameter_services=False, enable_rosout=False)
    try:
        deadline = time.monotonic() + wait_s
        while True:
            found = {(ns.rstrip("/") + "/" + n) for n, ns in probe.get_node_names_and_namespaces()}
            if fqn in found:
                raise UsageError(f"a node named {fqn} is already running in ROS domain "
                                 f"{_domain()}; stop it, or start this "
                                 "one with another name (-r __node:=NAME) or namespace "
                                 "(-r __ns:=/NS)")
            if time.monotonic() >= deadline:
                return
            time.sleep(0.1)
    finally:
        probe.destroy_node()


def _resolved_name(name: str) -> str:
    """The fully-qualified name a node `name` gets from the global remapping arguments."""
    import rclpy

    n = rclpy.create_node(name, start_parameter_services=False, enable_rosout=False)
    try:
        return n.get_fully_qualified_name()
    finally:
        n.destroy_node()


def _domain() -> int:
    return int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)


def _interrupt_once(signum: int, frame: Any) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    raise KeyboardInterrupt


def die_with_parent() -> None:
    """A node started by procs.start_node (the demo, the tests) gets SIGTERM, which rclpy turns
    into a clean shutdown, when its starter dies, even by SIGKILL or a crash: no node outlives
    the run that started it. Linux only (prctl PR_SET_PDEATHSIG); elsewhere nothing."""
    from .procs import PARENT_PID_ENV

    starter = os.environ.get(PARENT_PID_ENV, "")
    if not starter.isdigit() or not sys.platform.startswith("linux"):
        return
    import ctypes

    ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG = 1
    if os.getppid() != int(starter):  # the starter died before prctl could take effect
        sys.exit(0)
