"""The MAVLink 2 mission protocol, ground-station side: upload, download, clear, verify.

Timeouts follow the mission protocol specification (mavlink.io/en/services/mission.html,
"Timeouts and Retries"): 1500 ms default timeout for a response (MISSION_COUNT ->
first request, each request during an upload, the final MISSION_ACK, MISSION_REQUEST_LIST ->
MISSION_COUNT, MISSION_CLEAR_ALL -> MISSION_ACK), 250 ms for each item of a download, and at
most 5 retries, after which the transfer fails. On a timeout the side that waits resends
its last message, as the specification asks. Both MISSION_REQUEST (which ArduPilot sends) and
MISSION_REQUEST_INT are answered, always with MISSION_ITEM_INT (full lat/lon precision).

Signing (MAVLink 2 message signing): with a key every packet we send is signed, and every
packet we receive must carry a valid signature; unsigned ones are refused and counted.
"""
from __future__ import annotations

import hashlib
import math
import os
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink is first imported
from pymavlink import mavutil  # noqa: E402

from . import mission as mm  # noqa: E402
from .mission import MissionItem  # noqa: E402

mavlink = mavutil.mavlink

SCHEMES = ("udpout", "udpin", "tcp")
#: MAV_COMP_ID_MISSIONPLANNER: how ground stations introduce themselves.
GCS_COMPONENT_ID = 190
GCS_SYSTEM_ID = 255


class LinkError(ValueError):
    """The URL is malformed or reaches nobody (bad input: exit status 2); one line."""


class SigningError(ValueError):
    """A signing key or passphrase cannot be used (bad input); one line."""


class TransferError(RuntimeError):
    """A mission transfer failed: the peer stopped answering, refused (NACK), or the mission
    read back differs. `kind` is 'timeout', 'nack', 'mismatch', 'signing' or 'protocol'."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True)
class Timeouts:
    """Mission protocol timing (specification values by default, see the module docstring)."""

    response_s: float = 1.5
    download_item_s: float = 0.25
    retries: int = 5
    #: Wait for the peer's first HEARTBEAT (heartbeats come at 1 Hz; allow several periods).
    heartbeat_s: float = 5.0

    def __post_init__(self) -> None:
        for name in ("response_s", "download_item_s", "heartbeat_s"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise LinkError(f"{name}: must be a positive number of seconds, got {v!r}")
        if isinstance(self.retries, bool) or not isinstance(self.retries, int) or not 0 <= self.retries <= 20:
            raise LinkError(f"retries: must be a whole number in 0..20, got {self.retries!r}")

    def upload_limit_s(self, n_items: int) -> float:
        """Bound on a whole upload: every step may use all its retries once, plus one
        response time per item (a peer re-requesting items forever is cut off here)."""
        return (self.retries + 1) * self.response_s * 2 + n_items * self.response_s

    def download_limit_s(self, n_items: int) -> float:
        return (self.retries + 1) * (self.response_s + n_items * self.download_item_s)


@dataclass(frozen=True)
class Signing:
    """A MAVLink 2 signing secret (32 bytes) and our link id."""

    key: bytes
    link_id: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.key, bytes) or len(self.key) != 32:
            raise SigningError("signing key: must be exactly 32 bytes")

    @classmethod
    def from_passphrase(cls, passphrase: str) -> "Signing":
        """The ground-station convention (MAVProxy, QGroundControl): key = sha256(passphrase)."""
        if not passphrase:
            raise SigningError("signing passphrase: must not be empty")
        return cls(hashlib.sha256(passphrase.encode("utf-8")).digest())

    @classmethod
    def from_key_file(cls, path: str | Path) -> "Signing":
        """A file holding the 32-byte key: raw, or as 64 hex digits."""
        p = Path(path)
        try:
            data = p.read_bytes()
        except OSError as e:
            raise SigningError(f"signing key file {p}: cannot read: {e.strerror or e}") from None
        if len(data) == 32:
            return cls(data)
        text = data.strip()
        if len(text) == 64:
            try:
                return cls(bytes.fromhex(text.decode("ascii")))
            except (ValueError, UnicodeDecodeError):
                pass
        raise SigningError(f"signing key file {p}: must hold 32 raw bytes or 64 hex digits, "
                           f"got {len(data)} bytes")


def parse_url(url: str) -> tuple[str, str, int]:
    """`udpout:HOST:PORT`, `udpin:HOST:PORT` or `tcp:HOST:PORT` (`scheme://` also accepted)."""
    text = str(url).strip()
    scheme, sep, rest = text.partition(":")
    if not sep or scheme not in SCHEMES:
        raise LinkError(f"url: must be udpout:HOST:PORT, udpin:HOST:PORT or tcp:HOST:PORT, got {url!r}")
    rest = rest[2:] if rest.startswith("//") else rest
    host, sep, port_text = rest.rpartition(":")
    if not sep or not host:
        raise LinkError(f"url: missing HOST:PORT in {url!r}")
    try:
        port = int(port_text)
    except ValueError:
        raise LinkError(f"url: port must be a number in 1..65535, got {port_text!r}") from None
    if not 1 <= port <= 65535:
        raise LinkError(f"url: port must be a number in 1..65535, got {port}")
    try:
        socket.getaddrinfo(host, port)
    except (socket.gaierror, UnicodeError):
        raise LinkError(f"url: unknown host {host!r}") from None
    return scheme, host, port


class Link:
    """A MAVLink 2 connection to one autopilot component, as a ground station."""

    def __init__(self, url: str, *, signing: Signing | None = None, timeouts: Timeouts = Timeouts(),
                 source_system: int = GCS_SYSTEM_ID, source_component: int = GCS_COMPONENT_ID,
                 target_system: int | None = None, target_component: int | None = None):
        scheme, host, port = parse_url(url)
        self.url = f"{scheme}:{host}:{port}"
        self.timeouts = timeouts
        self.signing = signing
        self.rejected_unsigned = 0
        self.target_system = target_system
        self.target_component = target_component
        self._last_hb = 0.0
        #: Called with every received message the current operation does not consume (the
        #: bridge relays GLOBAL_POSITION_INT through it, also during an upload).
        self.on_message: Callable[[Any], None] | None = None
        old = socket.getdefaulttimeout()
        # pymavlink's TCP connect blocks without a limit; bound it by the response timeout.
        socket.setdefaulttimeout(timeouts.response_s * (timeouts.retries + 1))
        try:
            self.conn = mavutil.mavlink_connection(
                self.url, source_system=source_system, source_component=source_component,
                retries=0, autoreconnect=False)
        except OSError as e:
            raise LinkError(f"url: cannot open {self.url}: {e.strerror or e}") from None
        finally:
            socket.setdefaulttimeout(old)
        if scheme == "tcp":
            self.conn.port.settimeout(0)
            self.conn.recv = self._tcp_recv  # type: ignore[method-assign]
        if signing is not None:
            self.conn.setup_signing(signing.key, sign_outgoing=True, link_id=signing.link_id,
                                    allow_unsigned_callback=self._refuse_unsigned)

    def _tcp_recv(self, n: int | None = None) -> bytes:
        """pymavlink's TCP read prints "EOF on TCP socket" and returns b'' for ever once the
        peer has closed (hundreds of thousands of lines before a timeout); end it with one
        ConnectionError instead."""
        if n is None:
            n = self.conn.mav.bytes_needed()
        try:
            data = self.conn.port.recv(n)
        except (BlockingIOError, InterruptedError):
            return b""
        if not data:
            raise ConnectionError("the peer closed the connection")
        return data

    def _refuse_unsigned(self, _mav: Any, _msg_id: int) -> bool:
        self.rejected_unsigned += 1
        return False

    # ---- plumbing ------------------------------------------------------------------------
    def close(self) -> None:
        try:
            self.conn.close()
        except OSError:
            pass

    def __enter__(self) -> "Link":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def heartbeat(self, force: bool = False) -> None:
        """Our GCS heartbeat, at 1 Hz (the peer learns our UDP address from it)."""
        now = time.monotonic()
        if force or now - self._last_hb >= 1.0:
            self._last_hb = now
            self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                         mavlink.MAV_STATE_ACTIVE)

    def _for_us(self, m: Any) -> bool:
        if self.target_system is not None and m.get_srcSystem() != self.target_system:
            return False
        if self.target_component is not None and m.get_srcComponent() != self.target_component \
                and m.get_type() != "HEARTBEAT":
            return False
        ts = getattr(m, "target_system", None)
        if ts not in (None, 0, self.conn.mav.srcSystem):
            return False
        tc = getattr(m, "target_component", None)
        return tc in (None, 0, self.conn.mav.srcComponent)

    def recv(self, types: Iterable[str], timeout_s: float) -> Any | None:
        """The next message of one of `types` from the target, addressed to us, or None."""
        wanted = set(types)
        deadline = time.monotonic() + timeout_s
        while True:
            self.heartbeat()
            try:
                m = self.conn.recv_msg()
            except (ConnectionError, OSError) as e:
                raise TransferError("timeout", f"link to {self.url} lost: {e}") from None
            if m is not None:
                if m.get_type() in wanted and self._for_us(m):
                    return m
                if self.on_message is not None and m.get_type() != "BAD_DATA":
                    self.on_message(m)
                continue
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self.conn.select(min(left, 0.05))

    def drain(self) -> None:
        """Hand everything already received to on_message, so that a stale answer to an
        earlier transfer cannot be taken for an answer to the next one."""
        while True:
            try:
                m = self.conn.recv_msg()
            except (ConnectionError, OSError) as e:
                raise TransferError("timeout", f"link to {self.url} lost: {e}") from None
            if m is None:
                return
            if self.on_message is not None and m.get_type() != "BAD_DATA":
                self.on_message(m)

    def connect(self) -> None:
        """Wait for the autopilot's HEARTBEAT and take its system and component id."""
        deadline = time.monotonic() + self.timeouts.heartbeat_s
        self.heartbeat(force=True)
        while time.monotonic() < deadline:
            m = self.recv(["HEARTBEAT"], min(0.5, max(deadline - time.monotonic(), 0.0)))
            if m is None:
                self.heartbeat(force=True)  # UDP: the peer may only now be listening
                continue
            if self.target_system is None and (m.type == mavlink.MAV_TYPE_GCS
                                               or m.autopilot == mavlink.MAV_AUTOPILOT_INVALID):
                continue  # another ground station or a companion computer, not an autopilot
            if self.target_system is None:
                self.target_system = m.get_srcSystem()
            if self.target_component is None:
                self.target_component = m.get_srcComponent()
            return
        if self.rejected_unsigned:
            raise TransferError("signing", f"{self.url}: refused {self.rejected_unsigned} unsigned or "
                                "wrongly signed packets: signing is required and the peer does not sign "
                                "with our key")
        raise LinkError(f"url: no autopilot heartbeat from {self.url} within "
                        f"{self.timeouts.heartbeat_s:g} s (unreachable)")

    # ---- sends ---------------------------------------------------------------------------
    def _send_item(self, it: MissionItem) -> None:
        self.conn.mav.mission_item_int_send(
            self.target_system, self.target_component, it.seq, it.frame, it.command, it.current,
            it.autocontinue, it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z,
            it.mission_type)

    def _timeout(self, what: str, tries: int, wait_s: float) -> TransferError:
        extra = (f"; refused {self.rejected_unsigned} unsigned packets (signing is required)"
                 if self.rejected_unsigned else "")
        return TransferError("timeout" if not self.rejected_unsigned else "signing",
                             f"{self.url}: peer stopped answering: no {what} after {tries} tries "
                             f"of {wait_s:g} s{extra}")

    # ---- operations ----------------------------------------------------------------------
    def upload(self, items: list[MissionItem], mission_type: int = mm.MAV_MISSION_TYPE_MISSION,
               progress: Callable[[int, int], None] | None = None) -> None:
        """MISSION_COUNT, then answer each request with its item until MISSION_ACK."""
        n = len(items)
        if n == 0:
            raise TransferError("protocol", "upload: no items")
        for k, it in enumerate(items):
            if it.seq != k:
                raise TransferError("protocol", f"upload: item {k} has seq {it.seq}")
        t = self.timeouts
        self.drain()
        limit = time.monotonic() + t.upload_limit_s(n)

        def send_count() -> None:
            self.conn.mav.mission_count_send(self.target_system, self.target_component, n, mission_type)

        resend: Callable[[], None] = send_count
        send_count()
        waiting_for = "MISSION_REQUEST for item 0"
        tries, sent = 1, set()
        while True:
            if time.monotonic() > limit:
                raise TransferError("timeout", f"{self.url}: upload of {n} items did not finish within "
                                    f"{t.upload_limit_s(n):.3g} s")
            m = self.recv(["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], t.response_s)
            if m is None:
                if tries > t.retries:
                    raise self._timeout(waiting_for, tries, t.response_s)
                tries += 1
                resend()
                continue
            if getattr(m, "mission_type", 0) != mission_type:
                continue
            if m.get_type() == "MISSION_ACK":
                if m.type != mavlink.MAV_MISSION_ACCEPTED:
                    raise TransferError("nack", f"{self.url}: autopilot refused the mission: "
                                        f"{_result_name(m.type)} after {len(sent)} of {n} items")
                if len(sent) < n:
                    raise TransferError("protocol", f"{self.url}: autopilot accepted after only "
                                        f"{len(sent)} of {n} items")
                return
            seq = int(m.seq)
            if not 0 <= seq < n:
                continue  # a request for an item we never announced: ignore it (spec)
            item = items[seq]
            self._send_item(item)
            sent.add(seq)
            if progress:
                progress(len(sent), n)
            resend = (lambda it=item: self._send_item(it))
            waiting_for = ("MISSION_ACK after the last item" if len(sent) == n
                           else f"MISSION_REQUEST after item {seq}")
            tries = 1

    def download(self, mission_type: int = mm.MAV_MISSION_TYPE_MISSION) -> list[MissionItem]:
        """MISSION_REQUEST_LIST -> MISSION_COUNT, then MISSION_REQUEST_INT for each item."""
        t = self.timeouts
        self.drain()

        def request_list() -> None:
            self.conn.mav.mission_request_list_send(self.target_system, self.target_component,
                                                    mission_type)
        request_list()
        tries = 1
        while True:
            m = self.recv(["MISSION_COUNT", "MISSION_ACK"], t.response_s)
            if m is None:
                if tries > t.retries:
                    raise self._timeout("MISSION_COUNT", tries, t.response_s)
                tries += 1
                request_list()
                continue
            if getattr(m, "mission_type", 0) != mission_type:
                continue
            if m.get_type() == "MISSION_ACK":
                raise TransferError("nack", f"{self.url}: autopilot refused the download: {_result_name(m.type)}")
            count = int(m.count)
            break
        out: list[MissionItem] = []
        for seq in range(count):
            tries = 1
            self.conn.mav.mission_request_int_send(self.target_system, self.target_component, seq,
                                                   mission_type)
            while True:
                m = self.recv(["MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK"], t.download_item_s)
                if m is None:
                    if tries > t.retries:
                        raise self._timeout(f"MISSION_ITEM_INT {seq} of {count}", tries, t.download_item_s)
                    tries += 1
                    self.conn.mav.mission_request_int_send(self.target_system, self.target_component,
                                                           seq, mission_type)
                    continue
                if getattr(m, "mission_type", 0) != mission_type:
                    continue
                if m.get_type() == "MISSION_ACK":
                    raise TransferError("nack", f"{self.url}: autopilot aborted the download at item "
                                        f"{seq}: {_result_name(m.type)}")
                if int(m.seq) != seq:
                    continue  # a late answer to an earlier request
                out.append(MissionItem.from_msg(m))
                break
        self.conn.mav.mission_ack_send(self.target_system, self.target_component,
                                       mavlink.MAV_MISSION_ACCEPTED, mission_type)
        return out

    def clear(self, mission_type: int = mm.MAV_MISSION_TYPE_MISSION, retries: int | None = None) -> None:
        """MISSION_CLEAR_ALL until MISSION_ACK."""
        t = self.timeouts
        retries = t.retries if retries is None else retries
        self.drain()
        for tries in range(1, retries + 2):
            self.conn.mav.mission_clear_all_send(self.target_system, self.target_component, mission_type)
            m = self.recv(["MISSION_ACK"], t.response_s)
            while m is not None and getattr(m, "mission_type", 0) != mission_type:
                m = self.recv(["MISSION_ACK"], t.response_s)
            if m is None:
                continue
            if m.type != mavlink.MAV_MISSION_ACCEPTED:
                raise TransferError("nack", f"{self.url}: autopilot refused to clear: {_result_name(m.type)}")
            return
        raise self._timeout("MISSION_ACK to MISSION_CLEAR_ALL", retries + 1, t.response_s)


def _result_name(code: int) -> str:
    e = mavlink.enums.get("MAV_MISSION_RESULT", {}).get(int(code))
    return e.name if e is not None else f"MAV_MISSION_RESULT {code}"


def compare(sent: list[MissionItem], got: list[MissionItem], autopilot: str = "ardupilot") -> list[str]:
    """Differences between the uploaded and the read-back mission ('' if they match).

    Not compared: `current` (the autopilot sets it to its current item), the coordinates of
    ArduPilot's item 0 (ArduPilot answers with its own home there), and the frame of items
    without a position (DO commands, RTL: the frame carries no meaning for them). INT and
    float variants of a frame count as the same frame (the encoding of x/y is the message's).
    """
    out = []
    if len(sent) != len(got):
        out.append(f"read back {len(got)} items, sent {len(sent)}")
    for a, b in zip(sent, got):
        ignore = ["current", "frame"]
        if autopilot == "ardupilot" and a.seq == 0:
            ignore += ["x", "y", "z"]
        d = a.differences(b, tuple(ignore))
        if _positional(a) and _norm_frame(a.frame) != _norm_frame(b.frame):
            d.append(f"frame {a.frame} != {b.frame}")
        if d:
            out.append(f"item {a.seq}: " + ", ".join(d))
    return out


def _positional(it: MissionItem) -> bool:
    return it.command in mm.NAV_COMMANDS and it.command != mm.MAV_CMD_NAV_RETURN_TO_LAUNCH


def _norm_frame(f: int) -> int:
    return {mm.MAV_FRAME_GLOBAL_INT: mm.MAV_FRAME_GLOBAL,
            mm.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mm.MAV_FRAME_GLOBAL_RELATIVE_ALT}.get(f, f)


@dataclass
class UploadReport:
    """What an upload did; `success` only when the read-back matched item by item."""

    url: str
    success: bool
    message: str
    item_count: int
    duration_s: float
    upload_s: float = 0.0
    verify_s: float = 0.0
    cleared: bool | None = None
    differences: list[str] = field(default_factory=list)
    error_kind: str = ""

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def upload_and_verify(url: str, items: list[MissionItem], *, autopilot: str = "ardupilot",
                      signing: Signing | None = None, timeouts: Timeouts = Timeouts(),
                      clear_on_failure: bool = True, target_system: int | None = None,
                      target_component: int | None = None,
                      progress: Callable[[int, int], None] | None = None) -> UploadReport:
    """Connect, upload, download back, compare. LinkError (bad URL, nobody there) propagates;
    every failure after contact is a report with success False (and, by default, a cleared
    mission)."""
    t0 = time.monotonic()
    with Link(url, signing=signing, timeouts=timeouts, target_system=target_system,
              target_component=target_component) as link:
        link.connect()
        rep = transfer(link, items, autopilot=autopilot, clear_on_failure=clear_on_failure,
                       progress=progress)
    rep.duration_s = time.monotonic() - t0
    return rep


def transfer(link: Link, items: list[MissionItem], *, autopilot: str = "ardupilot",
             clear_on_failure: bool = True,
             progress: Callable[[int, int], None] | None = None) -> UploadReport:
    """Upload, download back and compare over a connected link."""
    t_up = time.monotonic()
    diffs: list[str] = []
    try:
        link.upload(items, progress=progress)
        t_ver = time.monotonic()
        got = link.download()
        diffs = compare(items, got, autopilot)
        if diffs:
            raise TransferError("mismatch", f"{link.url}: read-back differs: {diffs[0]}"
                                + (f" (and {len(diffs) - 1} more)" if len(diffs) > 1 else ""))
    except TransferError as e:
        cleared = None
        msg = str(e)
        if clear_on_failure:
            try:
                link.clear(retries=1)  # the peer may be gone: do not wait the full retries
                cleared = True
                msg += "; partial mission cleared"
            except TransferError as ce:
                cleared = False
                msg += f"; clearing the partial mission failed too ({ce})"
        return UploadReport(link.url, False, msg, len(items), time.monotonic() - t_up,
                            cleared=cleared, error_kind=e.kind, differences=diffs)
    t_end = time.monotonic()
    return UploadReport(link.url, True, f"uploaded and verified {len(items)} items", len(items),
                        t_end - t_up, upload_s=t_ver - t_up, verify_s=t_end - t_ver)
