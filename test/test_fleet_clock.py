"""A fleet flown by separate mavlink_bridge processes (issue 18 item 5): each bridge's own
mavlink.fleet.Fleet, joined through FLEET_TOPIC messages (here: their JSON text handed from
one to the other, as the topic carries it). The SITL flight is test_demo_fleet_sitl.py."""
from __future__ import annotations

import json
from types import SimpleNamespace

import pytest

from uavjam_ros.errors import MessageError
from uavjam_ros.mavlink.fleet import GO_DELAY_S, Fleet
from uavjam_ros.mavlink.flight import FlightOptions
from uavjam_ros.nodes import bridge_core
from uavjam_ros.nodes.bridge_core import (BridgeCore, bridge_specs, check_values, fleet_event,
                                          fleet_event_from_text)
from uavjam_ros.nodes.fleet_stack import fleet_nodes
from uavjam_ros.resources import default_file
from uavjam_ros.scenario import load_scenario

IDS = ["uav0", "uav1"]


def _joined(fleet_id: str = "f1") -> dict[str, Fleet]:
    """Two Fleets, one vehicle flown in each, every announcement delivered to the other as
    the topic's text."""
    fleets: dict[str, Fleet] = {}

    def announce_from(me: str):
        def announce(event, vid, data):
            text = json.dumps(fleet_event(fleet_id, event, vid, data))
            for other, f in fleets.items():
                if other != me:
                    bridge_core._apply_fleet_event(f, fleet_event_from_text(text))
        return announce
    for vid in IDS:
        fleets[vid] = Fleet(IDS, lambda s: None, announce_from(vid), GO_DELAY_S)
        fleets[vid].flights[vid] = SimpleNamespace(opts=FlightOptions(end_action="land"))
    return fleets


def test_one_slot_0_for_every_process_once_all_are_at_their_starts():
    f = _joined()
    f["uav0"].arrived("uav0", 1000.0)
    assert not f["uav0"].go.is_set() and not f["uav1"].go.is_set()
    f["uav0"].arrived("uav0", 1003.0)  # a repeat changes nothing
    f["uav1"].arrived("uav1", 1002.5)
    assert f["uav0"].go.is_set() and f["uav1"].go.is_set()
    # slot 0: the last arrival plus the delay, the same number in both processes
    assert f["uav0"].go_unix_s == f["uav1"].go_unix_s == 1002.5 + GO_DELAY_S
    assert not f["uav0"].stop.is_set()


def test_one_vehicle_failing_sends_the_other_process_vehicle_to_rtl():
    f = _joined()
    f["uav1"].fail("uav1", "link to tcp:127.0.0.1:5770 lost")
    a = f["uav0"]
    assert a.failed == ("uav1", "link to tcp:127.0.0.1:5770 lost")
    assert a.stop.is_set() and a.flights["uav0"].opts.end_action == "rtl"
    f["uav0"].fail("uav0", "later")  # the first failure stands; nothing echoes back
    assert f["uav1"].failed[0] == "uav1"


def test_a_vehicle_failing_before_its_flight_was_made_still_tells_the_others():
    """A bridge whose own vehicle failed before its FleetFlight existed (a link that never
    came up): `own=True` announces it all the same, and the other process's vehicle RTLs;
    without it nothing would be said and the other would hold at its start."""
    f = _joined()
    del f["uav1"].flights["uav1"]
    f["uav1"].fail("uav1", "no heartbeat", own=True)
    assert f["uav0"].failed == ("uav1", "no heartbeat") and f["uav0"].stop.is_set()
    g = _joined("f2")
    del g["uav1"].flights["uav1"]
    g["uav1"].fail("uav1", "no heartbeat")  # the default: not one of this process's flights
    assert g["uav0"].failed is None and not g["uav0"].stop.is_set()


def _core(**values) -> BridgeCore:
    v = {s.name: s.default for s in bridge_specs()}
    v.update(url="tcp:127.0.0.1:5760", fly_mode="offboard", **values)
    assert check_values(v) is None
    return BridgeCore(v, log=lambda s: None)


def test_a_bridge_replays_what_the_others_said_before_its_flight_began():
    core = _core(vehicle_id="uav0", fleet_vehicles="uav0,uav1")
    sent = []
    core.announce = sent.append
    core.on_fleet_event(fleet_event("f1", "at_start", "uav1", 1000.0))
    core.on_fleet_event(fleet_event("other", "failed", "uav1", "an older fleet's"))
    core.on_fleet_event(fleet_event("f1", "failed", "uav0", "an echo of its own"))
    fleet, stop = core.fleet_for("f1.uav0", None)
    assert fleet.failed is None and fleet is core.fleet and stop is fleet.stop
    fleet.flights["uav0"] = SimpleNamespace(opts=FlightOptions())
    fleet.arrived("uav0", 1001.0)
    assert fleet.go.is_set() and fleet.go_unix_s == 1001.0 + GO_DELAY_S
    assert sent == [fleet_event("f1", "at_start", "uav0", 1001.0)]
    core.on_fleet_event(fleet_event("f1", "failed", "uav1", "aborted by the vehicle"))
    assert fleet.failed == ("uav1", "aborted by the vehicle") and fleet.stop.is_set()
    alone, stop = _core().fleet_for("p1", None)
    assert alone is None and stop is None


def test_fleet_settings_and_events_are_checked():
    v = {s.name: s.default for s in bridge_specs()}
    v.update(url="tcp:127.0.0.1:5760", fly_mode="offboard")
    assert "vehicle_id" in check_values({**v, "vehicle_id": "uav2", "fleet_vehicles": "uav0,uav1"})
    assert "twice" in check_values({**v, "vehicle_id": "uav0", "fleet_vehicles": "uav0,uav0"})
    for text in ("{", "[]", json.dumps({"fleet": "f", "vehicle": "uav0", "event": "landed"}),
                 json.dumps({"fleet": "f", "vehicle": "uav0", "event": "at_start"})):
        with pytest.raises(MessageError):
            fleet_event_from_text(text)


def test_the_fleet_launch_bridges_know_their_fleet():
    sc = load_scenario(default_file("scenarios", "fleet_short.yaml"))
    bridges = [(ns, p) for exe, ns, p in fleet_nodes(sc, "sitl", 7) if exe == "mavlink_bridge"]
    assert [(ns, p["vehicle_id"], p["fleet_vehicles"], p["url"]) for ns, p in bridges] == [
        ("uav0", "uav0", "uav0,uav1", "tcp:127.0.0.1:5830"),
        ("uav1", "uav1", "uav0,uav1", "tcp:127.0.0.1:5840")]
