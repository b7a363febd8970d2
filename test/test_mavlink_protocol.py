"""Upload and verify (issue 4, part 3) against an independent peer, mavsdk's MissionRawServer,
and against a scripted pymavlink peer for the failure cases (silence, NACK, signing).
Every link is on 127.0.0.1, on ports the OS hands out."""
from __future__ import annotations

import hashlib
import json
import math
import os
import queue
import socket
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import pytest

from uavjam_ros.errors import LinkError, SigningError, TransferError
from uavjam_ros.mavlink.mission_protocol import (MissionProtocol, compare, transfer,
                                                 upload_and_verify)
from uavjam_ros.mavlink.transport import Link, Signing, Timeouts, parse_url
from uavjam_ros.mavlink.fakepeer import FakeAutopilot, PeerBehaviour
from uavjam_ros.mavlink.mission import MissionItem, MissionOptions, build_mission
from uavjam_ros.planfile import write_plan

from test_mavlink_mission import table1_plan, wavy_plan

import mavsdk  # noqa: E402  (pinned in requirements.txt: a missing peer is a failure, not a skip)
from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.mission_raw_server import MissionRawServer  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
FIELDS = ("seq", "frame", "command", "current", "autocontinue", "param1", "param2", "param3",
          "param4", "x", "y", "z", "mission_type")

mavsdk.log_subscribe(lambda *a: True)  # keep mavsdk's console log out of the test output


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class MavsdkPeer:
    """mavsdk's autopilot-side mission server, listening on udpin://127.0.0.1:PORT."""

    def __init__(self) -> None:
        self.port = free_udp_port()
        self.mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.AUTOPILOT))
        self.mavsdk.add_any_connection(f"udpin://127.0.0.1:{self.port}")
        self.server = MissionRawServer(self.mavsdk.server_component())
        self.incoming: queue.Queue = queue.Queue()
        self.server.subscribe_incoming_mission(lambda r, plan, _u: self.incoming.put((r, plan)))
        self.url = f"udpout:127.0.0.1:{self.port}"

    def close(self) -> None:
        self.mavsdk.destroy()


@pytest.fixture
def mavsdk_peer():
    peer = MavsdkPeer()
    try:
        yield peer
    finally:
        peer.close()


def same(a: float, b: float) -> bool:
    return ((isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b))
            or a == b)


def assert_received_exactly(sent: list[MissionItem], got: list) -> None:
    assert len(got) == len(sent)
    for s, g in zip(sent, got):
        for f in FIELDS:
            assert same(getattr(s, f), getattr(g, f)), (s.seq, f, getattr(s, f), getattr(g, f))


def run_cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "uavjam_ros.cli", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout)


# ---- against mavsdk -------------------------------------------------------------------
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_table1_mission_uploads_to_mavsdk_exactly_and_reads_back(mavsdk_peer, autopilot):
    m = build_mission(table1_plan(), MissionOptions(autopilot=autopilot))
    rep = upload_and_verify(mavsdk_peer.url, m.items, autopilot=autopilot)
    assert rep.success, rep.message
    assert rep.item_count == len(m.items) and rep.differences == []
    result, plan = mavsdk_peer.incoming.get(timeout=5)
    assert result.name == "SUCCESS"
    assert_received_exactly(m.items, plan.mission_items)
    # independent read-back: download again and compare field by field ourselves
    with Link(mavsdk_peer.url) as link:
        link.connect()
        got = MissionProtocol(link).download()
    assert_received_exactly(m.items, got)


def test_long_mission_uploads_to_mavsdk(mavsdk_peer):
    m = build_mission(wavy_plan(), MissionOptions(tolerance_m=0.005))
    assert len(m.items) > 100
    rep = upload_and_verify(mavsdk_peer.url, m.items)
    assert rep.success, rep.message
    _, plan = mavsdk_peer.incoming.get(timeout=5)
    assert_received_exactly(m.items, plan.mission_items)


def test_cli_upload_to_mavsdk(mavsdk_peer, tmp_path):
    pf = tmp_path / "p.json"
    write_plan(pf, table1_plan())
    r = run_cli("upload", str(pf), "--url", mavsdk_peer.url, "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["success"] is True and rep["item_count"] == rep["mission"]["items"]
    _, plan = mavsdk_peer.incoming.get(timeout=5)
    assert len(plan.mission_items) == rep["item_count"]


def _free_tcp_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_tcp_and_udpin_links_to_mavsdk():
    """The other two URL kinds: we connect to mavsdk's TCP server; mavsdk sends to our udpin."""
    m = build_mission(table1_plan())
    port = _free_tcp_port()
    peer = Mavsdk(Configuration.create_with_component_type(ComponentType.AUTOPILOT))
    try:
        peer.add_any_connection(f"tcpin://127.0.0.1:{port}")
        server = MissionRawServer(peer.server_component())
        got: queue.Queue = queue.Queue()
        server.subscribe_incoming_mission(lambda r, plan, _u: got.put(plan))
        rep = upload_and_verify(f"tcp:127.0.0.1:{port}", m.items)
        assert rep.success, rep.message
        assert_received_exactly(m.items, got.get(timeout=5).mission_items)
    finally:
        peer.destroy()
    port = free_udp_port()
    with Link(f"udpin:127.0.0.1:{port}") as link:  # listen before the peer sends
        peer = Mavsdk(Configuration.create_with_component_type(ComponentType.AUTOPILOT))
        try:
            peer.add_any_connection(f"udpout://127.0.0.1:{port}")
            server = MissionRawServer(peer.server_component())
            got = queue.Queue()
            server.subscribe_incoming_mission(lambda r, plan, _u: got.put(plan))
            link.connect()
            rep = transfer(link, m.items)
            assert rep.success, rep.message
            assert_received_exactly(m.items, got.get(timeout=5).mission_items)
        finally:
            peer.destroy()


# ---- against the scripted peer --------------------------------------------------------
@pytest.mark.parametrize("request_int", [False, True])
def test_accepts_mission_request_and_request_int(request_int):
    m = build_mission(table1_plan())
    with FakeAutopilot(PeerBehaviour(request_int=request_int)) as peer:
        rep = upload_and_verify(peer.url, m.items)
        assert rep.success, rep.message
        assert peer.state.stored == m.items


@pytest.mark.slow
def test_silent_peer_mid_upload_fails_within_protocol_limits():
    m = build_mission(table1_plan())
    t = Timeouts()  # the specification's: 1.5 s, 5 retries
    with FakeAutopilot(PeerBehaviour(silent_after_items=5)) as peer:
        t0 = time.monotonic()
        rep = upload_and_verify(peer.url, m.items, timeouts=t)
        elapsed = time.monotonic() - t0
    assert not rep.success and rep.error_kind == "timeout"
    assert "stopped answering" in rep.message and "after item 4" in rep.message
    assert len(peer.state.received) == 5
    # (retries + 1) waits for the next request, then two tries to clear, then give up
    lower = (t.retries + 1) * t.response_s
    upper = lower + 2 * t.response_s + t.heartbeat_s
    assert lower - 0.1 <= elapsed <= upper + 3.0, elapsed
    assert rep.cleared is False and "clearing the partial mission failed" in rep.message


def test_cli_silent_peer_exit_1_one_line_no_success(tmp_path):
    pf = tmp_path / "p.json"
    write_plan(pf, table1_plan())
    with FakeAutopilot(PeerBehaviour(silent_after_items=3)) as peer:
        r = run_cli("upload", str(pf), "--url", peer.url, "--timeout-s", "0.3", "--retries", "2")
    assert r.returncode == 1
    assert r.stdout == ""  # no success line
    lines = r.stderr.strip().splitlines()
    assert (len(lines) == 1 and lines[0].startswith("uavjam upload: ")
            and "stopped answering" in lines[0])


def test_nack_is_an_error_and_the_partial_mission_is_cleared():
    m = build_mission(table1_plan())
    from pymavlink import mavutil

    with FakeAutopilot(PeerBehaviour(nack_on_count=mavutil.mavlink.MAV_MISSION_NO_SPACE)) as peer:
        rep = upload_and_verify(peer.url, m.items)
        assert not rep.success and rep.error_kind == "nack"
        assert "MAV_MISSION_NO_SPACE" in rep.message
        assert rep.cleared is True and peer.state.clears == 1
        # and --keep-partial leaves the vehicle alone
        rep = upload_and_verify(peer.url, m.items, clear_on_failure=False)
        assert not rep.success and rep.cleared is None and peer.state.clears == 1


def test_readback_difference_is_an_error():
    m = build_mission(table1_plan())
    with FakeAutopilot(PeerBehaviour(corrupt_readback=(4, "x", m.items[4].x + 1))) as peer:
        rep = upload_and_verify(peer.url, m.items)
        assert not rep.success and rep.error_kind == "mismatch"
        assert "item 4: x" in rep.message
        assert rep.cleared is True and peer.state.stored == []


def test_compare_ignores_what_autopilots_rewrite():
    m = build_mission(table1_plan())
    from dataclasses import replace

    back = list(m.items)
    back[0] = replace(back[0], x=back[0].x + 100, current=1)     # ArduPilot's own home
    back[2] = replace(back[2], frame=0)                          # DO item: frame is meaningless
    back[4] = replace(back[4], frame=3)                          # float frame for an INT one
    assert compare(m.items, back, "ardupilot") == []
    assert compare(m.items, back[:-1], "ardupilot")[0].startswith("read back")
    back[4] = replace(back[4], frame=0)                          # AMSL for relative: a real change
    assert compare(m.items, back, "ardupilot") == ["item 4: frame 6 != 0"]


# ---- signing --------------------------------------------------------------------------
KEY = hashlib.sha256(b"uavjam test passphrase").digest()


def test_signed_peer_is_accepted():
    m = build_mission(table1_plan())
    with FakeAutopilot(PeerBehaviour(signing_key=KEY)) as peer:
        rep = upload_and_verify(peer.url, m.items,
                                         signing=Signing.from_passphrase("uavjam test passphrase"))
        assert rep.success, rep.message
        assert peer.state.stored == m.items


def test_unsigned_peer_is_refused_while_signing_is_required():
    m = build_mission(table1_plan())
    with FakeAutopilot(PeerBehaviour()) as peer:
        with pytest.raises(TransferError, match="unsigned") as ei:
            upload_and_verify(peer.url, m.items, signing=Signing(KEY),
                                       timeouts=Timeouts(heartbeat_s=1.5))
        assert ei.value.kind == "signing"
        assert peer.state.counts == []  # nothing was uploaded


def test_wrong_key_is_refused():
    m = build_mission(table1_plan())
    with FakeAutopilot(PeerBehaviour(signing_key=KEY)) as peer:
        with pytest.raises(TransferError) as ei:
            upload_and_verify(peer.url, m.items, signing=Signing(bytes(32)),
                                       timeouts=Timeouts(heartbeat_s=1.5))
        assert ei.value.kind == "signing"


def test_cli_signing_key_file(tmp_path):
    pf = tmp_path / "p.json"
    write_plan(pf, table1_plan())
    raw = tmp_path / "key.bin"
    raw.write_bytes(KEY)
    hexf = tmp_path / "key.hex"
    hexf.write_text(KEY.hex() + "\n")
    with FakeAutopilot(PeerBehaviour(signing_key=KEY)) as peer:
        for f in (raw, hexf):
            r = run_cli("upload", str(pf), "--url", peer.url, "--signing-key-file", str(f))
            assert r.returncode == 0, r.stderr
    with FakeAutopilot(PeerBehaviour()) as peer:
        r = run_cli("upload", str(pf), "--url", peer.url, "--signing-key-file", str(raw),
                    "--heartbeat-timeout-s", "1.5")
        assert (r.returncode == 1 and "unsigned" in r.stderr
                and len(r.stderr.strip().splitlines()) == 1)
    bad = tmp_path / "short.key"
    bad.write_bytes(b"123")
    r = run_cli("upload", str(pf), "--url", "udpout:127.0.0.1:9", "--signing-key-file", str(bad))
    assert r.returncode == 2 and "32 raw bytes" in r.stderr


def test_signing_key_sources(tmp_path):
    assert Signing.from_passphrase("abc").key == hashlib.sha256(b"abc").digest()
    with pytest.raises(SigningError):
        Signing.from_passphrase("")
    with pytest.raises(SigningError):
        Signing.from_key_file(tmp_path / "missing")


# ---- bad input ------------------------------------------------------------------------
def _closed_tcp_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.mark.parametrize("url_kind", ["udp_nobody", "tcp_refused", "scheme", "port", "host"])
def test_cli_unreachable_or_bad_url_exit_2(tmp_path, url_kind):
    pf = tmp_path / "p.json"
    write_plan(pf, table1_plan())
    url = {"udp_nobody": f"udpout:127.0.0.1:{free_udp_port()}",
           "tcp_refused": f"tcp:127.0.0.1:{_closed_tcp_port()}",
           "scheme": "serial:/dev/ttyS0", "port": "udpout:127.0.0.1:99999",
           "host": "udpout:no-such-host.invalid:14550"}[url_kind]
    r = run_cli("upload", str(pf), "--url", url, "--heartbeat-timeout-s", "1")
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("uavjam upload: url: "), r.stderr
    assert r.stdout == ""


@pytest.mark.parametrize("case", ["corrupt", "schema", "nan", "home"])
def test_cli_upload_bad_plan_exit_2(tmp_path, case):
    from test_mavlink_mission import _bad_plans

    plans = _bad_plans(tmp_path)
    good = tmp_path / "good.json"
    write_plan(good, table1_plan())
    args = {"corrupt": [str(plans["corrupt"])], "schema": [str(plans["schema"])],
            "nan": [str(plans["nan"])], "home": [str(good), "--home", "0,-200,0"]}[case]
    r = run_cli("upload", *args, "--url", f"udpout:127.0.0.1:{free_udp_port()}")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("uavjam upload: "), r.stderr


def test_url_parsing():
    assert parse_url("udpout:127.0.0.1:14550") == ("udpout", "127.0.0.1", 14550)
    assert parse_url("tcp://127.0.0.1:5760") == ("tcp", "127.0.0.1", 5760)
    assert parse_url("udpin:0.0.0.0:14550") == ("udpin", "0.0.0.0", 14550)
    for bad in ("udp:1.2.3.4", "udpout:127.0.0.1", "udpout::14550", "udpout:127.0.0.1:0", "x"):
        with pytest.raises(LinkError):
            parse_url(bad)


def test_cli_tcp_peer_that_accepts_then_closes_is_one_line(tmp_path):
    """Issue 9 item 9: pymavlink printed "EOF on TCP socket" ~780,000 times before failing."""
    import threading

    pf = tmp_path / "p.json"
    write_plan(pf, table1_plan())
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)
    port = srv.getsockname()[1]
    accepted = []

    def serve() -> None:
        while True:
            try:
                c, _ = srv.accept()
            except OSError:
                return
            accepted.append(c)
            c.close()

    threading.Thread(target=serve, daemon=True).start()
    try:
        t0 = time.monotonic()
        r = run_cli("upload", str(pf), "--url", f"tcp:127.0.0.1:{port}", timeout=60)
        took = time.monotonic() - t0
    finally:
        srv.close()
    assert accepted, "the CLI never connected"
    assert r.returncode == 1, (r.returncode, r.stderr[-500:])
    assert r.stdout == "" and "EOF on TCP socket" not in r.stderr
    lines = r.stderr.strip().splitlines()
    # EOF ("closed the connection") or, after our first heartbeat, a reset: one line either way
    assert (len(lines) == 1 and lines[0].startswith("uavjam upload: ")
            and " lost: " in lines[0]), lines[:3]
    assert took < 30
