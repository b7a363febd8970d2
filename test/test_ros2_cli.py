"""The README's ROS 2 commands, exactly as typed there, with the real `ros2` command (the
ros2cli bundle that scripts/setup.sh builds into .ros2cli_ws; Kilted only), in a temporary
workspace made by a plain `colcon build` of both packages (no --symlink-install), once per
session. A missing bundle fails these tests; it never skips them.

Every command runs in `bash -c` after sourcing scripts/env.sh, the tools and the
workspace, with a HOME of the test's own (the planner stores its plan in ~/.ros) and the
test's ROS domain. Processes that run until stopped get SIGINT reset to its default (a
non-interactive parent starts them with SIGINT ignored; see the bundle's README) and a
process group of their own, so that a terminal's Ctrl-C can be sent to the group.
"""
from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from terminal import sigint_default

REPO = Path(__file__).resolve().parent.parent
README = (REPO / "README.md").read_text()
CLI_SETUP = REPO / ".ros2cli_ws" / "install" / "setup.bash"
SKIP = shutil.ignore_patterns(".git", ".venv*", ".ros_ws*", ".ros2cli_ws", "build", "install",
                              "log",
                              "__pycache__", "*.egg-info", "demo_out", "out", ".pytest_cache")

pytestmark = [pytest.mark.ros, pytest.mark.timeout(1500)]  # the session's colcon build counts here


def readme(cmd: str) -> str:
    """`cmd`, after checking that the README's ROS 2 commands section has it as a line."""
    section = README.split("### ROS 2 commands", 1)[1].split("\n## ", 1)[0]
    lines = [line.split("  #")[0].strip() for line in section.splitlines()]
    assert cmd in lines, f"README, ROS 2 commands: no line {cmd!r}"
    return cmd


@pytest.fixture(scope="session")
def colcon_ws(tmp_path_factory, ros_available) -> Path:
    if not CLI_SETUP.is_file():
        pytest.fail(f"the real ros2 CLI is missing ({CLI_SETUP}): scripts/setup.sh builds it with "
                    "../shared/ros2-cli/build.sh when the bundle is next to the repo "
                    "(or UAVJAM_ROS2CLI_BUNDLE=DIR); these tests need it", pytrace=False)
    ws = tmp_path_factory.mktemp("uavjam_ws")
    shutil.copytree(REPO, ws / "src" / "uavjam_ros", symlinks=True, ignore=SKIP)
    cmd = readme("colcon build --base-paths src/uavjam_ros/msg_defs src/uavjam_ros")
    env = {**os.environ, "COLCON_HOME": str(ws / "colcon_home")}  # no user colcon defaults
    t0 = time.monotonic()
    r = subprocess.run(["bash", "-c", f"source {REPO}/scripts/env.sh && source {CLI_SETUP} && "
                                      f"cd {ws} && {cmd}"],
                       capture_output=True, text=True, env=env, timeout=1500)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    print(f"colcon build of the workspace: {time.monotonic() - t0:.0f} s")
    site = next((ws / "install" / "uavjam_ros" / "lib").glob("python3.*/site-packages"))
    # a real install: the package and its default files are copies, not links into the repo
    assert not (site / "uavjam_ros").is_symlink()
    assert not (site / "uavjam_ros" / "config").is_symlink()
    assert (site / "uavjam_ros" / "config" / "scenarios" / "table1.yaml").is_file()
    return ws


class Shell:
    """README commands in the sourced environment; stops what it started."""

    def __init__(self, ws: Path, domain_id: int, home: Path) -> None:
        home.mkdir(parents=True, exist_ok=True)
        self.home = home
        self.prelude = (f"source {REPO}/scripts/env.sh && source {CLI_SETUP} && "
                        f"source {ws}/install/setup.bash && export ROS_DOMAIN_ID={domain_id} "
                        f"HOME={shlex.quote(str(home))} && ")
        self.procs: list[tuple[subprocess.Popen, list[str]]] = []

    def run(self, cmd: str, timeout: float = 120) -> subprocess.CompletedProcess:
        return subprocess.run(["bash", "-c", self.prelude + cmd], capture_output=True, text=True,
                              timeout=timeout, stdin=subprocess.DEVNULL)

    def start(self, cmd: str) -> tuple[subprocess.Popen, list[str]]:
        p = subprocess.Popen(["bash", "-c", self.prelude + "exec " + cmd], stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True, stdin=subprocess.DEVNULL,
                             start_new_session=True,
                             preexec_fn=sigint_default)
        lines: list[str] = []
        threading.Thread(target=lambda: lines.extend(p.stdout), daemon=True).start()
        self.procs.append((p, lines))
        return p, lines

    def close(self) -> None:
        for p, _ in self.procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGINT)
        for p, _ in self.procs:
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(10)
        self.run(readme("ros2 daemon stop"), timeout=60)


@pytest.fixture
def shell(colcon_ws, ros_domain_id, tmp_path):
    sh = Shell(colcon_ws, ros_domain_id, tmp_path / "home")
    yield sh
    sh.close()


def _wait_for(lines: list[str], pattern: str, timeout_s: float,
              proc: subprocess.Popen) -> re.Match:
    deadline = time.monotonic() + timeout_s
    rx = re.compile(pattern)
    while time.monotonic() < deadline:
        for line in list(lines):
            m = rx.search(line)
            if m:
                return m
        assert proc.poll() is None, f"exited with {proc.returncode}:\n" + "".join(lines[-40:])
        time.sleep(0.2)
    raise AssertionError(f"no {pattern!r} within {timeout_s:g} s:\n" + "".join(lines[-40:]))


def test_ros2_interface_show_plan(shell):
    r = shell.run(readme("ros2 interface show uavjam_msgs/msg/Plan"))
    assert r.returncode == 0, r.stderr
    fields = [line.split("#")[0].strip() for line in
              (REPO / "msg_defs" / "uavjam_msgs" / "msg" / "Plan.msg").read_text().splitlines()]
    shown = [line.strip() for line in r.stdout.splitlines()]
    for f in filter(None, fields):
        assert f in shown, f


def test_ros2_interface_show_fly_plan(shell):
    r = shell.run(readme("ros2 interface show uavjam_msgs/action/FlyPlan"))
    assert r.returncode == 0, r.stderr
    text = (REPO / "msg_defs" / "uavjam_msgs" / "action" / "FlyPlan.action").read_text()
    fields = [line.split("#")[0].strip() for line in text.splitlines()]
    shown = [line.strip() for line in r.stdout.splitlines()]
    for f in filter(None, fields):
        assert f in shown, f
    assert "uint8 LINK_LOST=2" in shown and shown.count("---") == 2


def _echo_once(shell, topic: str):
    """`ros2 topic echo --once TOPIC` as the README gives it, again while the CLI's fresh node
    has not yet discovered the publisher (it says so and exits 1; a solve of ~1 s leaves the
    planner's latched topics only just created when the test gets there)."""
    for _ in range(30):
        r = shell.run(readme(f"ros2 topic echo --once {topic}"), timeout=600)
        if "does not appear to be published yet" not in r.stdout:
            return r
        time.sleep(2)
    return r


def test_ros2_run_planner_topics_params_and_replan(shell):
    planner, log = shell.start(readme("ros2 run uavjam_ros planner"))
    _wait_for(log, r"\[planner\]: solving expected", 300, planner)  # up: "in a second shell" now
    # the default scenario comes from the installed package (a source-tree path would fail here)
    r = _echo_once(shell, "/uavjam/plan")
    assert r.returncode == 0, r.stderr + "".join(log[-30:])
    echoed = dict(re.findall(r"^(objective|plan_id|slot_s): (.*)$", r.stdout, re.M))
    stored = json.loads((shell.home / ".ros" / "uavjam" / "plan.json").read_text())
    assert echoed["objective"] == "expected" and echoed["slot_s"] == "0.5"
    assert echoed["plan_id"] == stored["plan_id"], "the published plan is the one written to disk"
    first = stored["slots"]
    # the path is latched too, and starts at q0 then follows the plan's waypoints
    r = _echo_once(shell, "/uavjam/path")
    assert r.returncode == 0, r.stderr + "".join(log[-30:])
    xs = [float(v) for v in re.findall(r"position:\n\s+x: (\S+)\n", r.stdout)]
    assert xs[0] == pytest.approx(-100.0) and xs[1] == pytest.approx(first["x_m"][0])

    r = shell.run(readme("ros2 param describe /planner flight_time_s"))
    assert r.returncode == 0, r.stderr
    assert "Type: double" in r.stdout and "Min value: 1.0" in r.stdout
    assert "Flight time T [s]" in r.stdout
    r = shell.run(readme("ros2 param set /planner flight_time_s 100.0"))
    assert r.stderr.strip() == (
        "Setting parameter failed: flight_time_s: too short to fly |uav_end_m - uav_start_m| "
        "= 600 m at max_speed_mps = 3 (needs >= 200 s), got 100 s"), \
        r.stdout + r.stderr
    r = shell.run("ros2 param get /planner flight_time_s")
    assert "Double value is: 300.0" in r.stdout, "a refused value is not applied"

    r = shell.run(readme("ros2 action send_goal --feedback /planner/replan "
                         "uavjam_msgs/action/Replan '{}'"), timeout=900)
    assert r.returncode == 0, r.stderr
    assert "Goal accepted" in r.stdout and "Goal finished with status: SUCCEEDED" in r.stdout, \
        r.stdout
    its = [int(i) for i in re.findall(r"^Feedback:\n\s+iteration: (\d+)", r.stdout, re.M)]
    assert its and min(its) >= 1, r.stdout[-3000:]
    m = re.search(r"success: true\n\s*plan_id: (\w+)\n\s*message: '?plan (\w+): expected, "
                  r"600 slots", r.stdout)
    assert m and m.group(1) == m.group(2), r.stdout[-3000:]
    stored = json.loads((shell.home / ".ros" / "uavjam" / "plan.json").read_text())
    assert stored["plan_id"] == m.group(1) != echoed["plan_id"]

    os.killpg(planner.pid, signal.SIGINT)  # Ctrl-C in the terminal
    assert planner.wait(30) == 0
    out = "".join(log)
    assert "Traceback" not in out and "KeyboardInterrupt" not in out, out[-3000:]


def test_ros2_launch_flies_the_mission_and_stops_cleanly_on_ctrl_c(shell):
    launch, log = shell.start(readme(
        "ros2 launch uavjam_ros uavjam.launch.py objective:=straight time_scale:=100.0"))
    m = _wait_for(log, r"\[monitor\]: flight done \((\d+) slots\): average secrecy mean ([\d.]+), "
                       r"worst ([\d.]+) bps/Hz", 600, launch)
    pids = [int(p) for p in re.findall(r"process started with pid \[(\d+)\]", "".join(log))]
    assert len(pids) == 3
    # the monitor's flight averages against `uavjam evaluate` of the plan the planner stored
    plan_file = shell.home / ".ros" / "uavjam" / "plan.json"
    r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "evaluate", str(plan_file),
                        "--json",
                        "--no-exact"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    ev = json.loads(r.stdout)
    assert json.loads(plan_file.read_text())["objective"] == "straight"
    assert int(m.group(1)) == 600
    assert float(m.group(2)) == pytest.approx(ev["expected_bps_hz"], abs=1e-6)
    assert float(m.group(3)) == pytest.approx(ev["worst_bps_hz"], abs=1e-6)

    os.killpg(launch.pid, signal.SIGINT)  # a terminal's Ctrl-C reaches launch and every node
    assert launch.wait(60) == 0
    time.sleep(0.5)
    out = "".join(log)
    assert out.count("process has finished cleanly") == 3, out[-3000:]
    assert "Traceback" not in out and "KeyboardInterrupt" not in out, out[-3000:]
    alive = [p for p in pids if Path(f"/proc/{p}").exists()]
    for p in alive:
        os.kill(p, signal.SIGKILL)
    assert not alive, f"node processes left running: {alive}"


def test_ros2_launch_fleet_bridges_fly_two_sitls_on_one_slot_clock(shell):
    """`ros2 launch uavjam_ros fleet.launch.py uavs:=2 autopilot:=sitl` on two SITLs of this
    test (system ids 1, 2): one goal to each bridge by `ros2 action send_goal`, sent at once;
    both flights finish, and the two autopilots' slot 0, seen by an observer on each SITL's
    second port (test_demo_fleet_sitl.Observer), are within one slot of autopilot time."""
    from test_demo_fleet_sitl import Observer
    from uavjam_ros.mavlink.sitl import Sitl

    base = int(os.environ.get("UAVJAM_SITL_INSTANCE_BASE", "0")) + 6
    sitls = [Sitl(instance=base + k, speedup=10.0, sysid=k + 1) for k in range(2)]
    observers = [Observer(base + k, k + 1) for k in range(2)]
    try:
        for s, o in zip(sitls, observers):
            s.start()
            o.start()
        launch, log = shell.start(
            f"ros2 launch uavjam_ros fleet.launch.py uavs:=2 autopilot:=sitl "
            f"sitl_instance_base:={base} objective:=straight "
            f"plan_store_path:={shell.home}/fleet_plan.json")
        for vid in ("uav0", "uav1"):
            _wait_for(log, rf"\[{vid}\.mavlink_bridge\]: exported .*ready to fly", 300, launch)
        goals: dict[str, subprocess.CompletedProcess] = {}

        def goal(vid: str) -> None:
            goals[vid] = shell.run(f"ros2 action send_goal /{vid}/mavlink_bridge/fly_plan "
                                   "uavjam_msgs/action/FlyPlan \"{plan_id: ''}\"", timeout=400)
        threads = [threading.Thread(target=goal, args=(v,)) for v in ("uav0", "uav1")]
        for t in threads:
            t.start()
        for t in threads:
            t.join(420)
    finally:
        for s, o in zip(sitls, observers):
            o.stop.set()
            o.join(5.0)
            s.stop()
    out = "".join(log)
    for vid, r in goals.items():
        assert "SUCCEEDED" in r.stdout, (vid, r.stdout[-2000:], r.stderr[-2000:], out[-3000:])
    t0 = {m.group(1): int(m.group(2)) for m in re.finditer(
        r"\[(uav\d)\.mavlink_bridge\]: fly: slot clock started at time_boot_ms (\d+)", out)}
    assert sorted(t0) == ["uav0", "uav1"], out[-3000:]
    (w0, k0), (w1, k1) = (o.wall_at(t0[v]) for o, v in zip(observers, ("uav0", "uav1")))
    print(f"fleet launch: slot 0 of the two autopilots {abs(w0 - w1) * 1000:.1f} ms of wall "
          f"time apart (speed-ups {k0:.2f}, {k1:.2f})")
    assert abs(w0 - w1) * max(k0, k1) <= 0.5, (w0, w1, k0, k1)  # one slot of autopilot time
