"""The mavlink_bridge node always ends on SIGTERM (and SIGINT), promptly, whatever it does
(issue 16, fault 5), with real processes: waiting for an autopilot that never answers, flying
(RTL first; the autopilot is fakepeer.FakeVehicle, which records the modes commanded), and
after the process that started it was SIGKILLed."""
from __future__ import annotations

import contextlib
import glob
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from uavjam_ros.baselines import straight
from uavjam_ros.mavlink.fakepeer import FakeVehicle, VehicleBehaviour
from uavjam_ros.nodes import convert, procs
from uavjam_ros.scenario import load_scenario

REPO = Path(__file__).resolve().parent.parent
SHORT = REPO / "config" / "scenarios" / "sitl_short.yaml"
RTL = 6
#: A bridge must be gone this long after the signal when it was not flying.
PROMPT_S = 10.0
#: A flight's end action must be commanded this soon after SIGTERM (typically 0.2 s; the
#: rest is for a loaded CI machine), and the bridge gone after FLIGHT_END_S (flight.json and
#: flight.png are written first: ~1 s and ~5 s here).
RTL_S, FLIGHT_END_S = 5.0, 40.0


def silent_udp_url() -> tuple[socket.socket, str]:
    """A bound UDP port nobody answers on (kept open: no ICMP unreachable either)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s, f"udpout:127.0.0.1:{s.getsockname()[1]}"


def wait_log(p: procs.NodeProcess, text: str, timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    while text not in p.log_text():
        assert p.alive(), p.log_text()[-3000:]
        assert time.monotonic() < end, p.log_text()[-3000:]
        time.sleep(0.05)


def ended_within(popen: subprocess.Popen, timeout_s: float) -> float:
    t0 = time.monotonic()
    try:
        popen.wait(timeout_s)
    except subprocess.TimeoutExpired:
        pytest.fail(f"the bridge (pid {popen.pid}) still runs {timeout_s:g} s after the signal")
    return time.monotonic() - t0


def bridge(ros_env, tmp_path, url: str, **params) -> procs.NodeProcess:
    return procs.start_node("mavlink_bridge", ros_env, log_path=tmp_path / "bridge.log",
                            params={"export_dir": str(tmp_path / "missions"), "url": url,
                                    "fly_mode": "offboard", "flight_dir": str(tmp_path),
                                    **params})


@pytest.mark.ros
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_bridge_waiting_for_a_silent_autopilot_ends_on_the_signal(ros_env, tmp_path, sig):
    """The worker sits in the link's 60 s heartbeat wait: the signal still ends it at once."""
    s, url = silent_udp_url()
    p = bridge(ros_env, tmp_path, url, heartbeat_timeout_s=60.0)
    try:
        wait_log(p, "fly_mode offboard", 60)
        time.sleep(1.0)  # the worker is in connect() now
        os.kill(p.pid, sig)
        took = ended_within(p.popen, PROMPT_S)
    finally:
        p.stop()
        s.close()
    assert took < PROMPT_S


@pytest.mark.ros
def test_a_flying_bridge_commands_rtl_and_ends_on_sigterm(ros_env, ros_domain_id, tmp_path):
    from uavjam_msgs.action import FlyPlan
    from uavjam_msgs.msg import Plan as PlanMsg

    from uavjam_ros.nodes.probe import Probe

    plan = straight(load_scenario(SHORT))
    plan.extra[convert.PLAN_ID_KEY] = "sig1"
    with FakeVehicle(VehicleBehaviour(speedup=1.0)) as fake, \
            Probe(ros_domain_id, "test_bridge_signals") as probe:
        p = bridge(ros_env, tmp_path, fake.url)
        try:
            pub = probe.node.create_publisher(PlanMsg, convert.PLAN_TOPIC, convert.latched_qos())
            pub.publish(convert.plan_to_msg(plan))
            wait_log(p, "ready to fly", 60)
            def send() -> None:  # the bridge is killed mid-goal: no result comes
                with contextlib.suppress(Exception):  # the probe closes under it
                    probe.send_goal(FlyPlan, "/mavlink_bridge/fly_plan",
                                    FlyPlan.Goal(plan_id="sig1"), 60)
            threading.Thread(target=send, daemon=True).start()
            end = time.monotonic() + 60
            while not glob.glob(str(tmp_path / "flight_sig1" / ".flight.csv.part")):
                assert time.monotonic() < end and p.alive(), p.log_text()[-3000:]
                time.sleep(0.05)
            time.sleep(1.0)  # in the air, on the slot clock
            n_before = len(fake.modes)
            log_at_signal = len(p.log_text())
            os.kill(p.pid, signal.SIGTERM)
            end = time.monotonic() + RTL_S
            while RTL not in fake.modes[n_before:] and time.monotonic() < end:
                time.sleep(0.02)
            assert RTL in fake.modes[n_before:], (
                f"modes commanded {fake.modes}; the bridge's log from the signal on:\n"
                + p.log_text()[log_at_signal:])
            ended_within(p.popen, FLIGHT_END_S)
        finally:
            p.stop()
    assert (tmp_path / "flight_sig1" / "flight.csv").exists()  # the log kept


@pytest.mark.ros
def test_a_bridge_whose_starter_was_sigkilled_ends(ros_env, tmp_path):
    """The starter (a demo, here a small script) is SIGKILLed while its bridge waits for a
    silent autopilot: the bridge ends too (it does not spin on alone)."""
    s, url = silent_udp_url()
    pid_file = tmp_path / "bridge.pid"
    code = (
        "import sys, time\n"
        "from uavjam_ros.nodes import procs\n"
        f"p = procs.start_node('mavlink_bridge', dict(__import__('os').environ), "
        f"log_path={str(tmp_path / 'bridge.log')!r}, params={{'url': {url!r}, "
        "'fly_mode': 'offboard', 'heartbeat_timeout_s': 60.0, "
        f"'export_dir': {str(tmp_path / 'missions')!r}}})\n"
        f"open({str(pid_file)!r}, 'w').write(str(p.pid))\n"
        "time.sleep(600)\n")
    starter = subprocess.Popen([sys.executable, "-c", code], env=ros_env, cwd=REPO,
                               start_new_session=True)
    bridge_pid = None
    try:
        end = time.monotonic() + 60
        log = tmp_path / "bridge.log"
        while not (log.exists() and "fly_mode offboard" in log.read_text()):
            assert time.monotonic() < end and starter.poll() is None
            time.sleep(0.05)
        bridge_pid = int(pid_file.read_text())
        time.sleep(1.0)
        starter.kill()
        starter.wait(5)
        end = time.monotonic() + PROMPT_S
        while _alive(bridge_pid) and time.monotonic() < end:
            time.sleep(0.05)
        assert not _alive(bridge_pid), log.read_text()[-3000:]
    finally:
        if bridge_pid is not None and _alive(bridge_pid):
            os.kill(bridge_pid, signal.SIGKILL)
        if starter.poll() is None:
            starter.kill()
        s.close()


def _alive(pid: int) -> bool:
    """The process exists and is not a zombie (an orphan is reaped by init, not by us)."""
    try:
        return "zombie" not in Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
