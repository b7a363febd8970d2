"""uavjam_msgs: the fields of every message, and a real round trip over DDS on loopback."""
from __future__ import annotations

import subprocess
import sys
import textwrap
import time

import pytest

pytestmark = pytest.mark.ros

POINT = "geometry_msgs/Point"
HEADER = "std_msgs/Header"

EXPECTED: dict[str, dict[str, str]] = {
    "Plan": {
        "header": HEADER,
        "objective": "string",
        "slot_s": "double",
        "waypoints": f"sequence<{POINT}>",
        "t_s": "sequence<double>",
        "source_power_w": "sequence<double>",
        "jam_power_w": "sequence<double>",
        "expected_bps_hz": "double",
        "worst_bps_hz": "double",
        "objective_bps_hz": "double",
        "cvar_bps_hz": "double",
        "coverage": "double",
        "alpha": "double",
        "s_min": "double",
        "prior": "string",
        "converged": "boolean",
        "iterations": "uint32",
        "solve_s": "double",
        "start": POINT,
        "plan_id": "string",
        "scenario_json": "string",
        "flight_offset_s": "double",
        "parent_plan_id": "string",
    },
    "SecrecyStatus": {
        "header": HEADER,
        "slot": "uint32",
        "t_s": "double",
        "uav_position": POINT,
        "source_power_w": "double",
        "jam_power_w": "double",
        "bob_rate_bps_hz": "double",
        "eve_rate_worst_bps_hz": "double",
        "eve_rate_mean_bps_hz": "double",
        "secrecy_worst_bps_hz": "double",
        "secrecy_mean_bps_hz": "double",
        "positive_share": "double",
        "cvar_bps_hz": "double",
        "coverage": "double",
        "avg_bob_rate_bps_hz": "double",
        "avg_eve_rate_worst_bps_hz": "double",
        "avg_eve_rate_mean_bps_hz": "double",
        "avg_secrecy_worst_bps_hz": "double",
        "avg_secrecy_mean_bps_hz": "double",
        "avg_positive_share": "double",
        "avg_cvar_bps_hz": "double",
        "avg_coverage": "double",
        "eve_candidates": f"sequence<{POINT}>",
        "secrecy_at_candidates_bps_hz": "sequence<double>",
        "avg_secrecy_at_candidates_bps_hz": "sequence<double>",
        "plan_id": "string",
        "alpha": "double",
        "s_min": "double",
        "prior": "string",
    },
    "UavState": {
        "header": HEADER,
        "slot": "uint32",
        "t_s": "double",
        "position": POINT,
        "source_power_w": "double",
        "jam_power_w": "double",
        "plan_id": "string",
        "finished": "boolean",
        "holding": "boolean",
    },
    "UploadStatus": {
        "header": HEADER,
        "plan_id": "string",
        "url": "string",
        "success": "boolean",
        "message": "string",
        "item_count": "uint32",
        "duration_s": "double",
        "exported_files": "sequence<string>",
    },
}


def _msg(name: str):
    import uavjam_msgs.msg

    return getattr(uavjam_msgs.msg, name)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_fields_and_types(name: str) -> None:
    assert _msg(name).get_fields_and_field_types() == EXPECTED[name]


def _sample_plan():
    from geometry_msgs.msg import Point

    Plan = _msg("Plan")
    n = 5
    msg = Plan(
        objective="worst",
        slot_s=0.5,
        waypoints=[Point(x=10.0 * k, y=-2.5 * k, z=100.0) for k in range(n)],
        t_s=[(k + 1) * 0.5 for k in range(n)],
        source_power_w=[0.1] * n,
        jam_power_w=[0.01 * k for k in range(n)],
        expected_bps_hz=1.25,
        worst_bps_hz=0.75,
        objective_bps_hz=0.75,
        converged=True,
        iterations=17,
        solve_s=3.5,
        start=Point(x=-100.0, y=50.0, z=100.0),
        plan_id="sha256:0123abcd",
        scenario_json='{"slot_s": 0.5}',
        flight_offset_s=2.5,
        parent_plan_id="sha256:feedbeef",
    )
    msg.header.frame_id = "map"
    msg.header.stamp.sec = 12
    return msg


def _samples():
    from geometry_msgs.msg import Point

    status = _msg("SecrecyStatus")(
        slot=3, t_s=2.0, uav_position=Point(x=1.0, y=2.0, z=3.0), source_power_w=0.1,
        jam_power_w=0.02, bob_rate_bps_hz=4.0, eve_rate_worst_bps_hz=2.0,
        eve_rate_mean_bps_hz=1.0, secrecy_worst_bps_hz=2.0, secrecy_mean_bps_hz=3.0,
        positive_share=0.9, avg_bob_rate_bps_hz=3.5, avg_eve_rate_worst_bps_hz=1.5,
        avg_eve_rate_mean_bps_hz=0.5, avg_secrecy_worst_bps_hz=1.75,
        avg_secrecy_mean_bps_hz=2.75, eve_candidates=[Point(x=5.0), Point(y=6.0)],
        secrecy_at_candidates_bps_hz=[1.0, 2.0], avg_secrecy_at_candidates_bps_hz=[0.5, 1.5],
        plan_id="p1",
    )
    state = _msg("UavState")(
        slot=4, t_s=2.5, position=Point(x=7.0, y=8.0, z=9.0), source_power_w=0.1,
        jam_power_w=0.0, plan_id="p1", finished=True, holding=False,
    )
    upload = _msg("UploadStatus")(
        plan_id="p1", url="udpout:127.0.0.1:14550", success=True, message="ok",
        item_count=42, duration_s=1.5, exported_files=["out/a.plan", "out/a.waypoints"],
    )
    return [_sample_plan(), status, state, upload]


def test_messages_construct_and_compare() -> None:
    for msg in _samples():
        assert msg == type(msg)(**{f: getattr(msg, f) for f in msg.get_fields_and_field_types()})


def test_roundtrip_over_dds_in_one_process(ros_domain_id: int) -> None:
    """Publish each message type and receive it again through Fast DDS on loopback."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    try:
        node = rclpy.create_node("uavjam_msgs_roundtrip", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        for sent in _samples():
            topic = f"/test/{type(sent).__name__.lower()}"
            received: list = []
            node.create_subscription(type(sent), topic, received.append, 10)
            pub = node.create_publisher(type(sent), topic, 10)
            deadline = time.monotonic() + 15.0
            while not received and time.monotonic() < deadline:
                if pub.get_subscription_count() > 0:
                    pub.publish(sent)
                executor.spin_once(timeout_sec=0.05)
            assert received, f"no {type(sent).__name__} came back within 15 s"
            assert received[0] == sent
        assert context.get_domain_id() == ros_domain_id
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_roundtrip_from_a_node_subprocess(ros_env: dict[str, str], ros_domain_id: int) -> None:
    """A child process started with `ros_env` reaches this process on its domain."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    UavState = _msg("UavState")
    child_code = textwrap.dedent(
        """
        import time, rclpy
        from uavjam_msgs.msg import UavState
        rclpy.init()
        try:
            node = rclpy.create_node("uavjam_test_child")
            pub = node.create_publisher(UavState, "/test/child_state", 10)
            end = time.monotonic() + 20.0
            while time.monotonic() < end:
                pub.publish(UavState(slot=7, plan_id="from-child", holding=True))
                rclpy.spin_once(node, timeout_sec=0.05)
        finally:
            rclpy.shutdown()
        """
    )
    assert ros_env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert ros_env["ROS_DOMAIN_ID"] == str(ros_domain_id)
    child = subprocess.Popen([sys.executable, "-c", child_code], env=ros_env,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    try:
        node = rclpy.create_node("uavjam_test_parent", context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        received: list = []
        node.create_subscription(UavState, "/test/child_state", received.append, 10)
        deadline = time.monotonic() + 20.0
        while not received and time.monotonic() < deadline and child.poll() is None:
            executor.spin_once(timeout_sec=0.05)
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
        child.terminate()
        out, _ = child.communicate(timeout=10)
    assert received, f"nothing from the child process; its output:\n{out}"
    assert received[0].slot == 7 and received[0].plan_id == "from-child" and received[0].holding


def test_rosenv_does_not_import_rclpy_and_stays_on_loopback() -> None:
    code = (
        "import sys; from uavjam_ros.rosenv import ros_environment as f; e = f(7); "
        "assert 'rclpy' not in sys.modules; "
        "assert e['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'; "
        "assert e['ROS_DOMAIN_ID'] == '7' and e['RMW_IMPLEMENTATION'] == 'rmw_fastrtps_cpp'"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
