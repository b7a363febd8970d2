"""Starting node processes and stopping every one of them (the demo and the tests).

Each node runs as ``python -m uavjam_ros.nodes.<name>_node --ros-args ...`` in a process
group of its own (``start_new_session``), so stopping it (SIGINT, then SIGTERM, then
SIGKILL, each to the whole group) also ends anything it started. This module does not
import rclpy.
"""
from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Iterator, Sequence

from ..rosenv import AUTO_DOMAIN_MAX, ros_environment

NODE_MODULES = {
    "planner": "uavjam_ros.nodes.planner_node",
    "sim_uav": "uavjam_ros.nodes.sim_uav_node",
    "monitor": "uavjam_ros.nodes.monitor_node",
    "mavlink_bridge": "uavjam_ros.nodes.mavlink_bridge_node",
}


def ros_args(params: dict[str, Any] | None = None, params_file: str | Path | None = None,
             name: str | None = None, namespace: str | None = None) -> list[str]:
    """``--ros-args`` for a node: ``-p name:=value`` per parameter (YAML literals)."""
    out = ["--ros-args"]
    if name:
        out += ["-r", f"__node:={name}"]
    if namespace:
        out += ["-r", f"__ns:=/{namespace.strip('/')}"]
    if params_file:
        out += ["--params-file", str(params_file)]
    for k, v in (params or {}).items():
        out += ["-p", f"{k}:={_literal(v)}"]
    return out


def _literal(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(float(v))  # always with a dot: ROS types 20 as an integer
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(_literal(float(x) if isinstance(x, int) else x) for x in v) + "]"
    if isinstance(v, str):
        return v if v else "''"
    return str(v)


@dataclass
class NodeProcess:
    name: str
    popen: subprocess.Popen
    log_path: Path | None = None
    _log: IO[str] | None = field(default=None, repr=False)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def alive(self) -> bool:
        return self.popen.poll() is None

    def log_text(self) -> str:
        if self._log is not None:
            self._log.flush()
        return (self.log_path.read_text(errors="replace")
                if self.log_path and self.log_path.exists() else "")

    def stop(self, timeout_s: float = 10.0) -> int | None:
        """SIGINT the process group, then SIGTERM, then SIGKILL; return the exit code."""
        for sig, wait in ((signal.SIGINT, timeout_s), (signal.SIGTERM, 3.0),
                          (signal.SIGKILL, 3.0)):
            if self.popen.poll() is not None:
                break
            try:
                os.killpg(self.popen.pid, sig)
            except ProcessLookupError:
                break
            try:
                self.popen.wait(wait)
            except subprocess.TimeoutExpired:
                continue
        # anything left in the group (it is ours: the group id is the child's pid)
        try:
            os.killpg(self.popen.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        if self._log is not None:
            self._log.close()
            self._log = None
        return self.popen.poll()


#: The starter's pid, for the node's parent-death signal (runner.die_with_parent).
PARENT_PID_ENV = "UAVJAM_PARENT_PID"


def start_node(kind: str, env: dict[str, str], *, params: dict[str, Any] | None = None,
               params_file: str | Path | None = None, log_path: str | Path | None = None,
               name: str | None = None, namespace: str | None = None,
               extra_args: Sequence[str] = ()) -> NodeProcess:
    """Start node `kind` (planner, sim_uav, monitor) as a process of its own. It ends with
    the calling thread's process, even one killed by SIGKILL (call it from a thread that
    lives as long as the node should: Linux ties the parent-death signal to that thread)."""
    cmd = [sys.executable, "-u", "-m", NODE_MODULES[kind],
           *ros_args(params, params_file, name, namespace), *extra_args]
    log = None
    if log_path is not None:
        log_path = Path(log_path)
        log_path.parent.mkdir(parents=True, exist_ok=True)
        log = open(log_path, "a", buffering=1)
    env = dict(env)
    env.setdefault("PYTHONUNBUFFERED", "1")
    env[PARENT_PID_ENV] = str(os.getpid())  # runner.run_node: the node ends with its starter
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    p = subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL,
                         stdout=log if log is not None else subprocess.DEVNULL,
                         stderr=subprocess.STDOUT, start_new_session=True)
    return NodeProcess(kind, p, Path(log_path) if log_path else None, log)


@contextlib.contextmanager
def interrupts_deferred() -> Iterator[None]:
    """Hold SIGINT during a clean-up: the clean-up always finishes, then one
    KeyboardInterrupt is raised if Ctrl-C was pressed meanwhile (the caller exits 130)."""
    if threading.current_thread() is not threading.main_thread() or _deferring:
        yield  # nested: the outermost block holds and raises
        return
    got: list[int] = []
    old = signal.signal(signal.SIGINT, lambda signum, frame: got.append(signum))
    _deferring.append(True)
    try:
        yield
    finally:
        _deferring.clear()
        signal.signal(signal.SIGINT, old)
        if got and sys.exc_info()[0] is None:
            raise KeyboardInterrupt


_deferring: list[bool] = []


def stop_all(procs: Sequence[NodeProcess], timeout_s: float = 10.0) -> None:
    """SIGINT every group at once, give them time, then stop each for good (a Ctrl-C
    meanwhile waits until every process is stopped)."""
    with interrupts_deferred():
        _stop_all(procs, timeout_s)


def _stop_all(procs: Sequence[NodeProcess], timeout_s: float) -> None:
    for p in procs:
        if p.alive():
            try:
                os.killpg(p.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + timeout_s
    for p in procs:
        try:
            p.popen.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    for p in procs:
        p.stop(timeout_s=2.0)


def domain_in_use(domain_id: int) -> bool:
    """True if a DDS participant on this machine holds the domain's first unicast port.

    Fast DDS participant 0 of domain d listens on UDP 7400 + 250 d + 10 (metatraffic
    unicast); probing binds on 127.0.0.1 only and sends nothing.
    """
    port = 7400 + 250 * int(domain_id) + 10
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", port))
    except OSError:
        return True
    finally:
        s.close()
    return False


def pick_domain_id(seed: int | None = None) -> int:
    """A domain id in 1..AUTO_DOMAIN_MAX derived from `seed` (default: the pid), not in use."""
    seed = os.getpid() if seed is None else int(seed)
    for i in range(AUTO_DOMAIN_MAX):
        d = 1 + (seed + 7 * i) % AUTO_DOMAIN_MAX
        if not domain_in_use(d):
            return d
    return 1 + seed % AUTO_DOMAIN_MAX


def node_environment(domain_id: int) -> dict[str, str]:
    """`rosenv.ros_environment` for node processes (loopback-only DDS on `domain_id`)."""
    env = ros_environment(domain_id)
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    return env
