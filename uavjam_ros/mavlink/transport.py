"""The MAVLink 2 transport, ground-station side: open a URL, heartbeats, send, receive, signing.

`Link` is one connection to one autopilot component (udpout, udpin or tcp): it introduces
itself with a GCS heartbeat at 1 Hz, waits for the autopilot's, filters what it receives to
what that autopilot sends to us, and hands everything else to `on_message`. The mission
exchange (`mission_protocol`) and the flight (`telemetry`, `action`, `offboard`) run over it.

Signing (MAVLink 2 message signing): with a key every packet we send is signed, and every
packet we receive must carry a valid signature; unsigned ones are refused and counted.
"""
from __future__ import annotations

import hashlib
import math
import os
import socket
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink is first imported
from pymavlink import mavutil  # noqa: E402

from ..errors import (Interrupted, LinkError, NoAutopilot, SigningError,  # noqa: E402
                      TransferError)

mavlink = mavutil.mavlink

SCHEMES = ("udpout", "udpin", "tcp")
#: MAV_COMP_ID_MISSIONPLANNER: how ground stations introduce themselves.
GCS_COMPONENT_ID = 190
GCS_SYSTEM_ID = 255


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
        r = self.retries
        if isinstance(r, bool) or not isinstance(r, int) or not 0 <= r <= 20:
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
        raise LinkError("url: must be udpout:HOST:PORT, udpin:HOST:PORT or tcp:HOST:PORT, got "
                        f"{url!r}")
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

    def __init__(self, url: str, *, signing: Signing | None = None,
                 timeouts: Timeouts = Timeouts(),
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
            raise NoAutopilot(f"url: cannot open {self.url}: {e.strerror or e}") from None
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
            self.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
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

    @property
    def mav(self) -> Any:
        """pymavlink's encoder: `link.mav.<message>_send(...)` sends (signed with a key)."""
        return self.conn.mav

    def read(self) -> Any | None:
        """One message already received (from anyone), or None; a lost connection is a
        TransferError."""
        try:
            return self.conn.recv_msg()
        except (ConnectionError, OSError) as e:
            raise TransferError("timeout", f"link to {self.url} lost: {e}") from None

    def select(self, timeout_s: float) -> None:
        """Wait up to timeout_s for bytes to arrive."""
        self.conn.select(timeout_s)

    def _pass_on(self, m: Any) -> None:
        if self.on_message is not None and m.get_type() != "BAD_DATA":
            self.on_message(m)

    def recv(self, types: Iterable[str], timeout_s: float) -> Any | None:
        """The next message of one of `types` from the target, addressed to us, or None."""
        wanted = set(types)
        deadline = time.monotonic() + timeout_s
        while True:
            self.heartbeat()
            m = self.read()
            if m is not None:
                if m.get_type() in wanted and self._for_us(m):
                    return m
                self._pass_on(m)
                continue
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            self.select(min(left, 0.05))

    def drain(self) -> None:
        """Hand everything already received to on_message, so that a stale answer to an
        earlier transfer cannot be taken for an answer to the next one."""
        while (m := self.read()) is not None:
            self._pass_on(m)

    def connect(self, stop: Any = None) -> None:
        """Wait for the autopilot's HEARTBEAT and take its system and component id; `stop`
        (an event) set ends the wait at once with errors.Interrupted (a node shutting down)."""
        deadline = time.monotonic() + self.timeouts.heartbeat_s
        self.heartbeat(force=True)
        while time.monotonic() < deadline:
            if stop is not None and stop.is_set():
                raise Interrupted(f"stopped while waiting for {self.url}")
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
            raise TransferError("signing",
                                f"{self.url}: refused {self.rejected_unsigned} unsigned or "
                                "wrongly signed packets: signing is required and the peer does "
                                "not sign with our key")
        raise NoAutopilot(f"url: no autopilot heartbeat from {self.url} within "
                        f"{self.timeouts.heartbeat_s:g} s (unreachable)")
