"""The mavlink_bridge node (issue 4, part 4): its logic without ROS, then the node over DDS
(loopback only, a domain of the test's own) with a scripted autopilot on 127.0.0.1."""
from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import pymap3d
import pytest

from uavjam_ros.mavlink.fakepeer import FakeAutopilot, PeerBehaviour
from uavjam_ros.nodes import convert
from uavjam_ros.nodes.mavlink_bridge_node import (BridgeCore, bridge_specs, check_values)
from uavjam_ros.nodes.params import check_value

from test_mavlink_mission import table1_plan

REPO = Path(__file__).resolve().parent.parent
CMAC = (-35.363261, 149.165230, 584.0)


def values(**kw) -> dict:
    v = {s.name: s.default for s in bridge_specs()}
    v.update(kw)
    return v


def plan_with_id(pid: str = "p1"):
    p = table1_plan()
    p.extra[convert.PLAN_ID_KEY] = pid
    return p


class FakeMsg:
    def __init__(self, type_: str, **kw):
        self._t = type_
        self.__dict__.update(kw)

    def get_type(self) -> str:
        return self._t


# ---- core, no ROS ---------------------------------------------------------------------
def test_specs_defaults_are_valid_and_match_the_yaml():
    import yaml

    v = values()
    assert all(check_value(s, s.default) is None for s in bridge_specs())
    assert check_values(v) is None
    conf = yaml.safe_load((REPO / "config" / "mavlink.yaml").read_text())
    conf = conf["mavlink_bridge"]["ros__parameters"]
    names = {s.name for s in bridge_specs()}
    assert set(conf) <= names, set(conf) - names
    for k, x in conf.items():
        assert check_value(next(s for s in bridge_specs() if s.name == k), x) is None, k


@pytest.mark.parametrize("kw, word", [(dict(url="serial:/dev/x"), "url"),
                                      (dict(pwm_min_us=2000, pwm_max_us=1000), "pwm"),
                                      (dict(relay_position=True), "relay_position"),
                                      (dict(signing_key_file="/nonexistent/key"), "signing")])
def test_cross_field_checks_give_reasons(kw, word):
    why = check_values(values(**kw))
    assert why and word in why


def test_sim_wind_is_checked_and_reaches_the_flight_options():
    """`sim_wind` (demo --wind): parsed as `uavjam fly --wind`, a bad one refused up front."""
    from uavjam_ros.mavlink.sitl import SimWind

    fly = dict(fly_mode="offboard", url="tcp:127.0.0.1:5760")
    why = check_values(values(sim_wind="8,north", **fly))
    assert why and why.startswith("sim_wind: expected SPEED,FROM_DEG[,TURB]"), why
    assert check_values(values(sim_wind="8,405,2", **fly)) is None
    core = BridgeCore(values(sim_wind="8,405,2", **fly), log=lambda s: None)
    assert core.flight_options().wind == SimWind(8.0, 45.0, 2.0)
    assert BridgeCore(values(**fly), log=lambda s: None).flight_options().wind is None


def test_core_exports_without_url(tmp_path):
    core = BridgeCore(values(export_dir=str(tmp_path)), log=lambda s: None)
    res = core.handle_plan(plan_with_id("abc"))
    assert res.success and "upload skipped" in res.message
    assert sorted(Path(f).name for f in res.exported_files) == \
        ["uavjam_abc.plan", "uavjam_abc.power.json", "uavjam_abc.waypoints"]
    assert res.report["worst_deviation_m"] < 1e-6
    level, msg, kv = core.diagnostic(time.monotonic())
    assert level == 0 and kv["plan_id"] == "abc"


def test_core_uploads_and_reports_failures(tmp_path):
    with FakeAutopilot() as peer:
        core = BridgeCore(values(export_dir=str(tmp_path), url=peer.url), log=lambda s: None)
        res = core.handle_plan(plan_with_id("up"), core.open_link)
        assert res.success, res.message
        assert res.item_count == len(peer.state.stored) > 0
    with FakeAutopilot(PeerBehaviour(silent_after_items=2)) as peer:
        core = BridgeCore(values(export_dir=str(tmp_path), url=peer.url, response_timeout_s=0.2,
                                 retries=1), log=lambda s: None)
        res = core.handle_plan(plan_with_id("silent"), core.open_link)
        assert not res.success and "stopped answering" in res.message
        assert len(res.exported_files) == 3  # the files are written all the same
        assert core.diagnostic(time.monotonic())[0] == 2


def test_core_relays_global_position_int_to_local_metres():
    core = BridgeCore(values(url="udpout:127.0.0.1:9", relay_position=True), log=lambda s: None)
    x, y, z = 123.4, -56.7, 80.0
    lat, lon, _ = pymap3d.enu2geodetic(x, y, z, *CMAC)
    m = FakeMsg("GLOBAL_POSITION_INT", lat=int(round(lat * 1e7)), lon=int(round(lon * 1e7)),
                alt=int((CMAC[2] + z) * 1000), relative_alt=int(z * 1000), hdg=9000)
    xyz, yaw = core.on_mavlink(m, 0.0)
    assert xyz == pytest.approx([x, y, z], abs=0.02)  # degE7: ~1 cm
    assert yaw == pytest.approx(0.0, abs=1e-9)        # heading 90 deg (east) = ENU yaw 0


def test_core_flight_clock_starts_at_q0(tmp_path):
    core = BridgeCore(values(export_dir=str(tmp_path), url="udpout:127.0.0.1:9",
                             relay_position=True), log=lambda s: None)
    plan = plan_with_id("clock")
    core.handle_plan(plan)  # export only
    core.last_position_xyz_m = np.array([-100.0, 100.0, 100.0])
    assert core.due_states(10.0)[0].holding
    start_seq = core.active_mission.waypoint_slots[0][0]
    core.on_mavlink(FakeMsg("MISSION_ITEM_REACHED", seq=start_seq), 100.0)
    states = core.due_states(100.0 + 2.6)  # five slots of 0.5 s have ended
    assert [s.slot for s in states] == [0, 1, 2, 3, 4]
    assert states[0].jam_power_w == plan.jam_power_w[0] and not states[0].holding
    assert core.due_states(100.0 + 2.7) == []


# ---- the node over DDS ----------------------------------------------------------------
def _wait(pred, timeout_s: float, step_s: float = 0.05) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step_s)
    return pred()


def _assert_relayed(peer, poses, spin_until, log_path):
    """The autopilot streams GLOBAL_POSITION_INT; /uav/pose follows, in local metres."""
    targets = [(-100.0, 100.0, 100.0), (250.5, 99.0, 100.0), (499.0, 101.5, 95.0)]
    for x, y, z in targets:
        lat, lon, h = pymap3d.enu2geodetic(x, y, z, *CMAC)
        lat_e7, lon_e7 = int(round(lat * 1e7)), int(round(lon * 1e7))
        poses.clear()

        def seen():
            return any(abs(p.pose.position.x - x) < 0.05 and abs(p.pose.position.y - y) < 0.05
                       for p in poses)
        end = time.monotonic() + 20.0
        while time.monotonic() < end and not seen():
            peer.send_position(lat_e7, lon_e7, int(round(h * 1000)), int(round(z * 1000)))
            spin_until(seen, 0.2)
        assert seen(), (x, y, log_path.read_text()[-2000:])
        p = next(p for p in poses if abs(p.pose.position.x - x) < 0.05)
        # independent: back through pymap3d from the degE7 the autopilot sent, at the
        # height it reports above home
        e, n, _ = pymap3d.geodetic2enu(lat_e7 / 1e7, lon_e7 / 1e7,
                                       CMAC[2] + round(z * 1000) / 1000, *CMAC)
        assert p.pose.position.x == pytest.approx(e, abs=1e-6)
        assert p.pose.position.y == pytest.approx(n, abs=1e-6)
        assert p.pose.position.z == pytest.approx(z, abs=1e-3)
        assert p.header.frame_id == "map"


@pytest.mark.ros
def test_node_uploads_each_plan_and_relays_position(ros_env, ros_domain_id, tmp_path):
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.executors import SingleThreadedExecutor
    from uavjam_msgs.msg import Plan as PlanMsg
    from uavjam_msgs.msg import UploadStatus

    from uavjam_ros.nodes.procs import ros_args

    assert ros_env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    peer = FakeAutopilot().start()
    log = open(tmp_path / "bridge.log", "w")
    proc = subprocess.Popen(
        [sys.executable, "-u", "-m", "uavjam_ros.nodes.mavlink_bridge_node",
         *ros_args({"export_dir": str(tmp_path / "missions"), "url": peer.url,
                    "relay_position": True})],
        env=ros_env, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
        start_new_session=True)
    rclpy.init(domain_id=ros_domain_id)
    node = None
    try:
        node = rclpy.create_node("test_bridge")
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        statuses, poses = [], []
        node.create_subscription(UploadStatus, "/uavjam/upload_status", statuses.append,
                                 convert.latched_qos())
        node.create_subscription(PoseStamped, convert.POSE_TOPIC, poses.append, 100)
        pub = node.create_publisher(PlanMsg, convert.PLAN_TOPIC, convert.latched_qos())
        plan = plan_with_id("dds1")
        pub.publish(convert.plan_to_msg(plan))

        def spin_until(pred, timeout_s):
            end = time.monotonic() + timeout_s
            while time.monotonic() < end and not pred():
                ex.spin_once(timeout_sec=0.05)
            return pred()

        assert spin_until(lambda: statuses, 60.0), (tmp_path / "bridge.log").read_text()
        st = statuses[-1]
        assert st.success, st.message
        assert st.plan_id == "dds1" and st.url == peer.url
        assert st.item_count == len(peer.state.stored) > 0
        assert sorted(Path(f).name for f in st.exported_files) == \
            ["uavjam_dds1.plan", "uavjam_dds1.power.json", "uavjam_dds1.waypoints"]
        assert all(Path(f).exists() for f in st.exported_files)

        _assert_relayed(peer, poses, spin_until, tmp_path / "bridge.log")
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        try:
            os.killpg(proc.pid, 2)
            proc.wait(15)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            with contextlib.suppress(ProcessLookupError):  # already gone: nothing to kill
                os.killpg(proc.pid, 9)
            proc.wait(5)
        log.close()
        peer.stop()


@pytest.mark.ros
def test_node_refuses_bad_parameters(ros_env):
    r = subprocess.run([sys.executable, "-m", "uavjam_ros.nodes.mavlink_bridge_node", "--ros-args",
                        "-p", "url:=serial:/dev/ttyS0"], env=ros_env, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2
    assert "url: must be" in r.stderr
