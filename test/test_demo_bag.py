"""`uavjam demo --bag DIR` records the run to a rosbag2 (MCAP); a second reader
(mcap-ros2-support) sees the same topics, counts and values; `uavjam evaluate --bag DIR`
equals the monitor's summary, from /uav/state and from the poses alone."""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.timeout(900)]  # the recorded demo counts here

#: topics of a run and their types (the demo's own listener adds no publisher)
TYPES = {
    "/uavjam/plan": "uavjam_msgs/msg/Plan", "/uavjam/path": "nav_msgs/msg/Path",
    "/uav/state": "uavjam_msgs/msg/UavState", "/uav/pose": "geometry_msgs/msg/PoseStamped",
    "/uavjam/secrecy": "uavjam_msgs/msg/SecrecyStatus",
    "/uavjam/markers": "visualization_msgs/msg/MarkerArray",
    "/uavjam/secrecy_map": "nav_msgs/msg/OccupancyGrid",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/rosout": "rcl_interfaces/msg/Log", "/parameter_events": "rcl_interfaces/msg/ParameterEvent",
}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, ros_available):
    import os

    from uavjam_ros import rosenv

    from conftest import _next_domain_id

    base = tmp_path_factory.mktemp("demo_bag")
    out, bag = base / "demo", base / "flight"
    env = rosenv.ros_environment(_next_domain_id())
    r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "demo", "--objective", "straight",
                        "--time-scale", "20", "--no-export", "--out", str(out), "--bag", str(bag)],
                       env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    m = re.search(r"recorded (\d+) messages on (\d+) topics to (\S+)", r.stdout)
    assert m and Path(m.group(3)) == bag, r.stdout[-2000:]
    assert os.path.isfile(bag / "metadata.yaml")
    return {"out": out, "bag": bag, "env": env, "messages": int(m.group(1)),
            "topics": int(m.group(2)),
            "summary": json.loads((out / "summary.json").read_text())}


def _mcap_messages(path: Path, topics=None):
    """(schema, channel, message, decoded) of an MCAP file, by mcap-ros2-support's decoder."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(path, "rb") as f:
        yield from make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
            topics=topics)


def _rosbags_counts(bag: Path) -> dict[str, tuple[str, int]]:
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        return {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}


def test_bag_has_every_topic_with_its_type_and_count(recorded):
    counts = _rosbags_counts(recorded["bag"])
    for topic, typ in TYPES.items():
        assert topic in counts and counts[topic][0] == typ, (topic, counts.get(topic))
    assert sum(n for _, n in counts.values()) == recorded["messages"]
    assert len(counts) == recorded["topics"]
    s = recorded["summary"]
    assert counts["/uavjam/plan"][1] == 1 and counts["/uavjam/path"][1] == 1
    assert counts["/uavjam/secrecy"][1] == s["slots_flown"] == 600
    assert counts["/uav/state"][1] >= 600  # one per slot, and holding states before the plan
    assert counts["/uav/pose"][1] > 600


def test_a_second_reader_sees_the_same_messages(recorded):
    files = sorted(recorded["bag"].glob("*.mcap"))
    assert len(files) == 1
    counts: dict[str, int] = {}
    flying = []
    plan = None
    first_log_ns: dict[str, int] = {}
    for schema, channel, message, msg in _mcap_messages(files[0]):
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        first_log_ns.setdefault(channel.topic, message.log_time)
        assert schema.name == TYPES.get(channel.topic, schema.name)
        if channel.topic == "/uavjam/plan":
            plan = msg
        elif channel.topic == "/uav/state" and not msg.holding:
            flying.append(msg)
    # (a topic discovered without messages, e.g. /parameter_events, has a channel but no message)
    assert counts == {t: n for t, (_, n) in _rosbags_counts(recorded["bag"]).items() if n}
    s = recorded["summary"]
    assert (plan.plan_id == s["plan_id"] and plan.objective == "straight"
            and len(plan.waypoints) == 600)
    assert [st.slot for st in flying] == list(range(600))
    # the volatile pose stream was recorded from before the plan existed: no flown pose is lost
    assert first_log_ns["/uav/pose"] < first_log_ns["/uavjam/plan"]
    assert flying[-1].finished and (flying[-1].position.x, flying[-1].position.y) == pytest.approx(
        tuple(s["end_xy_m"]))


@pytest.mark.parametrize("ros", ["ros_env", "no_ament"])
def test_evaluate_bag_equals_the_monitor_summary(recorded, ros):
    """Also without ROS's environment: the definitions come from msg_defs/ and the bag."""
    env = recorded["env"] if ros == "ros_env" else {
        k: v for k, v in recorded["env"].items()
        if k not in ("AMENT_PREFIX_PATH", "CMAKE_PREFIX_PATH", "COLCON_PREFIX_PATH")}
    r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "evaluate", "--bag",
                        str(recorded["bag"]), "--json"], env=env, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    got, s = json.loads(r.stdout), recorded["summary"]
    assert got["source"] == "state" and got["plan_id"] == s["plan_id"]
    assert got["slots_flown"] == 600 and got["finished"] and got["filled_from_plan"] == 0
    assert got["expected_bps_hz"] == pytest.approx(s["monitor_expected_bps_hz"], abs=1e-12)
    assert got["worst_bps_hz"] == pytest.approx(s["monitor_worst_bps_hz"], abs=1e-12)


def test_evaluate_bag_from_poses_only_equals_the_monitor_summary(recorded, tmp_path):
    """The plan and the poses of the run, re-written by mcap-ros2-support without /uav/state."""
    from mcap_ros2.writer import Writer

    from uavjam_ros.bag import evaluate_bag

    src = sorted(recorded["bag"].glob("*.mcap"))[0]
    f = tmp_path / "poses.mcap"
    with open(f, "wb") as fh:
        w = Writer(fh)
        schemas = {}
        for schema, channel, message, msg in _mcap_messages(src,
                                                            topics=["/uavjam/plan", "/uav/pose"]):
            if schema.name not in schemas:
                schemas[schema.name] = w.register_msgdef(schema.name, schema.data.decode())
            w.write_message(topic=channel.topic, schema=schemas[schema.name], message=msg,
                            log_time=message.log_time, publish_time=message.publish_time)
        w.finish()
    got, s = evaluate_bag(f), recorded["summary"]
    assert got["source"] == "pose" and got["slots_flown"] == 600
    assert got["expected_bps_hz"] == pytest.approx(s["monitor_expected_bps_hz"], abs=1e-9)
    assert got["worst_bps_hz"] == pytest.approx(s["monitor_worst_bps_hz"], abs=1e-9)


def test_demo_refuses_an_existing_bag_in_one_line(recorded):
    r = subprocess.run([sys.executable, "-m", "uavjam_ros.cli", "demo",
                        "--bag", str(recorded["bag"]), "--out", str(recorded["out"])],
                       env=recorded["env"], capture_output=True, text=True, timeout=120)
    assert (r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
            and "exists already" in r.stderr)
