"""The MAVLink 2 mission exchange, ground-station side: upload, download, clear, verify.

`MissionProtocol` runs the exchange over a connected `transport.Link` (as MAVProxy's
mission_item_protocol does over its link; the items are `mission.MissionItem`, as pymavlink's
mavwp holds them). Timeouts follow the mission protocol specification
(mavlink.io/en/services/mission.html, "Timeouts and Retries"): 1500 ms default timeout for a
response (MISSION_COUNT -> first request, each request during an upload, the final
MISSION_ACK, MISSION_REQUEST_LIST -> MISSION_COUNT, MISSION_CLEAR_ALL -> MISSION_ACK), 250 ms
for each item of a download, and at most 5 retries, after which the transfer fails. On a
timeout the side that waits resends its last message, as the specification asks. Both
MISSION_REQUEST (which ArduPilot sends) and MISSION_REQUEST_INT are answered, always with
MISSION_ITEM_INT (full lat/lon precision).
"""
from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field
from typing import Any, Callable

from ..errors import TransferError
from . import mission as mm
from .mission import MissionItem
from .transport import Link, Signing, Timeouts, mavlink


class MissionProtocol:
    """The mission exchange with the autopilot at the other end of a connected link."""

    def __init__(self, link: Link):
        self.link = link

    @property
    def url(self) -> str:
        return self.link.url

    def _ids(self) -> tuple[int, int]:
        return self.link.target_system, self.link.target_component

    def _send_item(self, it: MissionItem) -> None:
        self.link.mav.mission_item_int_send(
            *self._ids(), it.seq, it.frame, it.command, it.current,
            it.autocontinue, it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z,
            it.mission_type)

    def _timeout(self, what: str, tries: int, wait_s: float) -> TransferError:
        extra = (f"; refused {self.link.rejected_unsigned} unsigned packets (signing is required)"
                 if self.link.rejected_unsigned else "")
        return TransferError("timeout" if not self.link.rejected_unsigned else "signing",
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
        t = self.link.timeouts
        self.link.drain()
        limit = time.monotonic() + t.upload_limit_s(n)

        def send_count() -> None:
            self.link.mav.mission_count_send(*self._ids(), n, mission_type)

        resend: Callable[[], None] = send_count
        send_count()
        waiting_for = "MISSION_REQUEST for item 0"
        tries, sent = 1, set()
        while True:
            if time.monotonic() > limit:
                raise TransferError("timeout",
                                    f"{self.url}: upload of {n} items did not finish within "
                                    f"{t.upload_limit_s(n):.3g} s")
            m = self.link.recv(["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"],
                               t.response_s)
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
            resend = functools.partial(self._send_item, item)
            waiting_for = ("MISSION_ACK after the last item" if len(sent) == n
                           else f"MISSION_REQUEST after item {seq}")
            tries = 1

    def download(self, mission_type: int = mm.MAV_MISSION_TYPE_MISSION) -> list[MissionItem]:
        """MISSION_REQUEST_LIST -> MISSION_COUNT, then MISSION_REQUEST_INT for each item."""
        self.link.drain()
        count = self._count(mission_type)
        out = [self._item(seq, count, mission_type) for seq in range(count)]
        self.link.mav.mission_ack_send(*self._ids(), mavlink.MAV_MISSION_ACCEPTED, mission_type)
        return out

    def _count(self, mission_type: int) -> int:
        """MISSION_REQUEST_LIST until MISSION_COUNT."""
        t = self.link.timeouts
        for tries in range(1, t.retries + 2):
            self.link.mav.mission_request_list_send(*self._ids(), mission_type)
            m = self.link.recv(["MISSION_COUNT", "MISSION_ACK"], t.response_s)
            while m is not None and getattr(m, "mission_type", 0) != mission_type:
                m = self.link.recv(["MISSION_COUNT", "MISSION_ACK"], t.response_s)
            if m is None:
                continue
            if m.get_type() == "MISSION_ACK":
                raise TransferError("nack", f"{self.url}: autopilot refused the download: "
                                    f"{_result_name(m.type)}")
            return int(m.count)
        raise self._timeout("MISSION_COUNT", t.retries + 1, t.response_s)

    def _item(self, seq: int, count: int, mission_type: int) -> MissionItem:
        """MISSION_REQUEST_INT for item seq until its MISSION_ITEM_INT."""
        t = self.link.timeouts
        for tries in range(1, t.retries + 2):
            self.link.mav.mission_request_int_send(*self._ids(), seq, mission_type)
            while True:
                m = self.link.recv(["MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK"],
                                   t.download_item_s)
                if m is None:
                    break
                if getattr(m, "mission_type", 0) != mission_type:
                    continue
                if m.get_type() == "MISSION_ACK":
                    raise TransferError("nack", f"{self.url}: autopilot aborted the download at "
                                        f"item {seq}: {_result_name(m.type)}")
                if int(m.seq) == seq:  # else a late answer to an earlier request
                    return MissionItem.from_msg(m)
        raise self._timeout(f"MISSION_ITEM_INT {seq} of {count}", t.retries + 1, t.download_item_s)

    def clear(self, mission_type: int = mm.MAV_MISSION_TYPE_MISSION,
              retries: int | None = None) -> None:
        """MISSION_CLEAR_ALL until MISSION_ACK."""
        t = self.link.timeouts
        retries = t.retries if retries is None else retries
        self.link.drain()
        for tries in range(1, retries + 2):
            self.link.mav.mission_clear_all_send(*self._ids(), mission_type)
            m = self.link.recv(["MISSION_ACK"], t.response_s)
            while m is not None and getattr(m, "mission_type", 0) != mission_type:
                m = self.link.recv(["MISSION_ACK"], t.response_s)
            if m is None:
                continue
            if m.type != mavlink.MAV_MISSION_ACCEPTED:
                raise TransferError("nack", f"{self.url}: autopilot refused to clear: "
                                            f"{_result_name(m.type)}")
            return
        raise self._timeout("MISSION_ACK to MISSION_CLEAR_ALL", retries + 1, t.response_s)


def _result_name(code: int) -> str:
    e = mavlink.enums.get("MAV_MISSION_RESULT", {}).get(int(code))
    return e.name if e is not None else f"MAV_MISSION_RESULT {code}"


def compare(sent: list[MissionItem], got: list[MissionItem],
            autopilot: str = "ardupilot") -> list[str]:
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
    """Connect, upload, download back, compare. LinkError (bad URL) and NoAutopilot (nobody
    there) propagate; every failure after contact is a report with success False (and, by
    default, a cleared mission)."""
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
        mp = MissionProtocol(link)
        mp.upload(items, progress=progress)
        t_ver = time.monotonic()
        got = mp.download()
        diffs = compare(items, got, autopilot)
        if diffs:
            raise TransferError("mismatch", f"{link.url}: read-back differs: {diffs[0]}"
                                + (f" (and {len(diffs) - 1} more)" if len(diffs) > 1 else ""))
    except TransferError as e:
        cleared = None
        msg = str(e)
        if clear_on_failure:
            try:
                mp.clear(retries=1)  # the peer may be gone: do not wait the full retries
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
