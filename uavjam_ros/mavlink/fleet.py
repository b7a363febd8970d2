"""Fly a fleet plan (`uavjam.plan/2`, MODEL.md section 8): K vehicles at once, one autopilot
each, on one slot clock (issue 18 item 4).

A layer over `flight.Flight`: one `FleetFlight` per vehicle, each in its own thread on its own
link, doing today's sequence (configure, arm, take off, offboard or mission). At q0 every
vehicle holds (GUIDED setpoints at its start) until all K are there; then all slot clocks start
together (each counts its own autopilot's time_boot_ms from that instant, so the autopilots
must run at one speed-up). The first vehicle that fails (a fault, a mode it chose itself, a
lost link) sends every other one to RTL; so do Ctrl-C and SIGTERM (the caller's thread).

The vehicles may also fly in separate processes (one mavlink_bridge node each): each holds its
own `Fleet` of all the ids, `announce` sends its own vehicle's arrival and failure to the
others, and their messages come back in as `arrived` / `fail` calls. Slot 0 is then a common
wall time, `go_unix_s` (the last arrival's time plus `go_delay_s`, room for that news to
travel), the same in every process.

Files: `<out>/<id>/flight.csv` per vehicle (today's columns), and `<out>/flight.json` and
`<out>/flight.png` for the fleet: the secrecy scored from every vehicle's flown positions and
powers together (`fleet_figures`: metrics sums the jamming at every receiver), the
minimum flown separation, and each vehicle's tracking error and lateness.
"""
from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass, field, replace
from itertools import combinations
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .. import risk
from ..errors import (EXIT_FAILURE, EXIT_INPUT, EXIT_INTERRUPTED, FlightError, LinkError,
                      TransferError, UsageError)
from ..geometry import fleet_separation_m
from ..metrics import SecrecyEvaluator
from ..planfile import Plan, read_plan
from . import report
from .flight import Flight, FlightOptions, _fly_connected, prepare_out, remove_created
from .mission import Mission
from .report import flown_at, secrecy_ratios, slots_flown, slots_scored, tracking_report
from .track import plan_track
from .transport import Link, Timeouts

#: Vehicles wait at their starts for the rest of the fleet this long (wall clock) at most.
RENDEZVOUS_TIMEOUT_S = 600.0


@dataclass(frozen=True)
class Vehicle:
    """One vehicle of a fleet plan: its id, its own one-vehicle plan (its start, end and
    altitude in the scenario; the shared t_s and source_power_w), and its mission."""

    id: str
    plan: Plan
    mission: Mission | None = None


def read_fleet(path: str | Path) -> tuple[Plan, list[Vehicle]]:
    """The plan (`/1` or `/2`, planfile.read_plan) and each of its vehicles alone
    (`Plan.vehicle_plan`: its own scenario, the shared P_a); one-line PlanFileError."""
    plan = read_plan(path)
    return plan, [Vehicle(v.id, plan.vehicle_plan(k)) for k, v in enumerate(plan.vehicles)]


def parse_connects(values: list[str]) -> dict[str, str]:
    """`--connect` values: one plain URL (key ''), or `ID=URL` once per vehicle."""
    out: dict[str, str] = {}
    for v in values:
        vid, eq, url = v.partition("=")
        if not eq or ":" in vid:
            vid, url = "", v
        if vid in out:
            raise UsageError(f"connect: {vid or 'a plain URL'} given twice" if vid else
                             "connect: one plain URL, or ID=URL for each vehicle")
        out[vid] = url
    if "" in out and len(out) > 1:
        raise UsageError("connect: one plain URL, or ID=URL for each vehicle")
    return out


# ---- scoring: the jamming adds up (MODEL.md section 8) -------------------------------------
def fleet_figures(ev: SecrecyEvaluator, q_xy_m: np.ndarray, p_a_w: np.ndarray,
                  p_u_w: np.ndarray) -> dict[str, Any]:
    """Expected and worst secrecy over E (the evaluation grid, under the prior) and at each
    candidate, of the fleet's states q_xy_m (K, N, 2), p_u_w (K, N) together, at the
    scenario's altitudes (metrics.SecrecyEvaluator sums the jamming; report.secrecy_figures'
    keys)."""
    s = ev.secrecy_per_point(q_xy_m, p_a_w, p_u_w)
    s_c = ev.secrecy_per_point(q_xy_m, p_a_w, p_u_w, ev.candidates_xy_m, ev.c_ac)
    return {"expected_bps_hz": risk.weighted_mean(ev.weights, s), "worst_bps_hz": float(s.min()),
            "at_candidates": [{"eve_m": [float(c[0]), float(c[1]), 0.0],
                               "secrecy_bps_hz": float(v)}
                              for c, v in zip(ev.candidates_xy_m, s_c)]}


def min_separation(tracks: dict[str, np.ndarray]) -> dict[str, Any] | None:
    """The smallest 3-D distance between any two vehicles, from tracks (t_s, x, y, z rows):
    each pair on the union of their times where both flew (linear between rows)."""
    best: dict[str, Any] | None = None
    for (a, ra), (b, rb) in combinations(sorted(tracks.items()), 2):
        lo, hi = max(ra[0, 0], rb[0, 0]), min(ra[-1, 0], rb[-1, 0])
        t = np.union1d(ra[:, 0], rb[:, 0])
        t = t[(t >= lo) & (t <= hi)]
        if not len(t):
            continue
        d = np.sqrt(sum((np.interp(t, ra[:, 0], ra[:, j]) - np.interp(t, rb[:, 0], rb[:, j])) ** 2
                        for j in (1, 2, 3)))
        i = int(np.argmin(d))
        if best is None or d[i] < best["min_m"]:
            best = {"min_m": float(d[i]), "at_s": float(t[i]), "pair": [a, b]}
    return best


def fleet_report(plan: Plan, vehicles: list[Vehicle], rows: dict[str, np.ndarray],
                 reached_s: dict[str, dict[int, float] | None], finished: bool = False
                 ) -> dict[str, Any]:
    """Planned vs flown fleet secrecy (all vehicles together), over the slots every vehicle
    flew (all for a finished flight; report.flight_report's `slots_flown`), planned and flown
    minimum separation, per-vehicle error and lateness."""
    ev = SecrecyEvaluator(plan.scenario)
    z = np.array([u.altitude_m for u in plan.scenario.fleet], float)
    pa, q_plan, pu_plan = plan.source_power_w, plan.fleet_q_xy_m, plan.fleet_jam_power_w
    pl = pl_whole = fleet_figures(ev, q_plan, pa, pu_plan)
    n = 0 if not all(v.id in rows for v in vehicles) else plan.n_slots if finished else min(
        slots_flown(v.plan, rows[v.id]) for v in vehicles)
    fl = None
    if n:
        flown = [flown_at(v.plan, rows[v.id], np.arange(n)) for v in vehicles]
        if n < plan.n_slots:
            pl = fleet_figures(ev, q_plan[:, :n], pa[:n], pu_plan[:, :n])
        fl = fleet_figures(ev, np.stack([q[:, :2] for q, _ in flown]), pa[:n],
                           np.stack([pu for _, pu in flown]))
    per = {v.id: tracking_report(v.plan, rows[v.id], v.mission, reached_s.get(v.id))
           for v in vehicles if v.id in rows and v.mission is not None}
    err = [r["max_horizontal_error_m"] for r in per.values() if r["max_horizontal_error_m"]
           is not None]
    late = [r["max_lateness_s"] for r in per.values() if r["max_lateness_s"] is not None]
    sep = fleet_separation_m(plan.fleet_q_xy_m, z)
    return {
        "vehicles": [v.id for v in vehicles],
        "planned": pl,
        "flown": fl,
        "planned_whole": pl_whole,
        **slots_scored(plan, n),
        **secrecy_ratios(pl, fl),
        "separation": {"planned": {"min_m": float(sep.min()), "slot": int(sep.argmin())}
                       if plan.k > 1 else None,
                       "flown": min_separation({k: r[:, :4] for k, r in rows.items()})},
        "max_horizontal_error_m": max(err) if err else None,
        "max_lateness_s": max(late, key=abs) if late else None,
        "per_vehicle": per,
        "evaluation_set": {"points": int(len(ev.points_xy_m)), "spacing_m": ev.spacing_m},
    }


# ---- flying ---------------------------------------------------------------------------------
class FleetFlight(Flight):
    """One vehicle's Flight in a fleet: it waits at q0 for the others, and its failure ends
    the whole fleet's flight (every other vehicle: RTL)."""

    def __init__(self, fleet: "Fleet", vid: str, *args: Any, **kw: Any):
        super().__init__(*args, **kw)
        self.fleet, self.vid = fleet, vid
        fleet.flights[vid] = self  # fleet.all_rtl reaches it
        #: (time.time(), the autopilot's time in ms) pairs by TIMESYNC (`ask_time`)
        self.time_pairs: list[tuple[float, float]] = []
        self._asked: set[int] = set()
        self.rx.on("TIMESYNC", self._on_timesync)

    def at_start(self) -> None:
        """Hold at q0 (GUIDED setpoints at 5 Hz) until every vehicle is at its start."""
        o, sc = self.opts, self.plan.scenario
        q0, alt = np.asarray(sc.q0_m, float), float(sc.altitude_m)
        self.offboard.goto(q0, alt, o.arrive_m, o.arrive_speed_mps)  # mission mode: not yet
        self.fleet.arrived(self.vid)
        sent = [-1e9]

        def released() -> bool:
            if time.monotonic() - sent[0] > 0.2:
                self.offboard.setpoint(q0, np.zeros(2), alt)
                self.ask_time()
                sent[0] = time.monotonic()
            return self.fleet.go.is_set() and time.time() >= self.fleet.go_unix_s
        self.rx.wait(released, RENDEZVOUS_TIMEOUT_S, "waiting for every vehicle at its start")
        self.fleet.clock_wall_s[self.vid] = time.monotonic()

    def slot0(self) -> tuple[int, float, str] | None:
        """Offboard: slot 0 is the fleet's go_unix_s for every vehicle, on each autopilot's
        clock. A reader's last message can be seconds of autopilot time old (its process
        starved of CPU: the link's backlog), and a SITL starved of CPU runs slower than its
        speed-up, so the autopilot's clock is asked directly: TIMESYNC pairs (`ask_time`,
        from the hold at q0 and one after the go), a line through those within 3 s of the
        go, read at the go. The vehicle that reaches slot 0 late starts its clock in the past
        and catches up. Mission mode: its clock starts at q0 reached in AUTO (None)."""
        if self.opts.mode != "offboard" or not self.fleet.go.is_set():
            return None
        go = self.fleet.go_unix_s
        if self.time_pairs:  # the autopilot answers TIMESYNC: one answer after the go too
            self.ask_time()
            self.rx.wait_for(lambda: any(w >= go for w, _ in self.time_pairs), 3.0)
        near = np.array([p for p in self.time_pairs if abs(p[0] - go) <= 3.0], float)
        if len(near) >= 2 and np.ptp(near[:, 0]) > 0.05:
            slope, t0 = np.polyfit(near[:, 0] - go, near[:, 1], 1)
            how = f"{len(near)} TIMESYNC answers, {slope / 1000:.2f}x"
        else:
            # No TIMESYNC answers: a reader starved of CPU lags its link; read what is queued
            # (1 s at most), then take the last message as the present.
            end = time.monotonic() + 1.0
            while self.rx.recv(0.0) is not None and time.monotonic() < end:
                pass
            k = self.rx.speed_ratio or 1.0
            t0 = self.st.time_boot_ms - 1000.0 * (time.time() - go) * k
            how = f"the last message, {k:.2f}x"
        return int(round(t0)), go, (f" (the fleet's slot 0, {time.time() - go:.3f} s of wall "
                                    f"time ago; autopilot time by {how})")

    def ask_time(self) -> None:
        """A MAVLink TIMESYNC request: it goes straight in, and its answer (the autopilot's
        clock when it handled it) may wait behind the link's backlog without harm."""
        ts1 = time.time_ns()
        self._asked.add(ts1)
        self.link.mav.timesync_send(0, ts1)

    def _on_timesync(self, m: Any) -> None:
        if m.tc1 != 0 and m.ts1 in self._asked:
            self._asked.discard(m.ts1)
            self.time_pairs.append((m.ts1 / 1e9, m.tc1 / 1e6))

    def end_after_failure(self, e: FlightError) -> None:
        self.fleet.fail(self.vid, str(e))  # the others first: they are still flying
        super().end_after_failure(e)


@dataclass
class FleetResult:
    exit_code: int
    message: str
    report: dict[str, Any] | None
    out_dir: Path
    results: dict[str, tuple[int, str]] = field(default_factory=dict)


#: A fleet flown by separate processes: slot 0 is this long (wall) after the last arrival.
GO_DELAY_S = 0.5


class Fleet:
    """The fleet's shared state: the stop every flight reads, the rendezvous, the first
    failure. `announce(event, vid, data)` ("at_start" with the arrival's time.time(), or
    "failed" with the message) tells vehicles flown elsewhere what one flown here did."""

    def __init__(self, ids: list[str], say: Callable[[str], None],
                 announce: Callable[[str, str, Any], None] | None = None,
                 go_delay_s: float = 0.0):
        self.ids, self.say, self.announce, self.go_delay_s = ids, say, announce, go_delay_s
        self.stop = threading.Event()
        self.go = threading.Event()
        #: Slot 0 of every vehicle, time.time() (once `go` is set).
        self.go_unix_s = 0.0
        self.flights: dict[str, FleetFlight] = {}
        self.failed: tuple[str, str] | None = None
        self.clock_wall_s: dict[str, float] = {}
        #: The exit code of Ctrl-C, a signal or the caller's stop; None: not interrupted.
        self.interrupted: int | None = None
        self._at_start: dict[str, float] = {}
        self._lock = threading.Lock()

    def arrived(self, vid: str, at_unix_s: float | None = None) -> None:
        """vid is at its start (at_unix_s: when, time.time(); None: now)."""
        at = time.time() if at_unix_s is None else float(at_unix_s)
        with self._lock:
            if vid in self._at_start or vid not in self.ids:
                return
            self._at_start[vid] = at
            if vid in self.flights and self.announce is not None:
                self.announce("at_start", vid, at)
            if len(self._at_start) == len(self.ids):
                self.go_unix_s = max(self._at_start.values()) + self.go_delay_s
                self.say(f"fleet: all {len(self.ids)} vehicles at their starts; slot clock starts")
                self.go.set()

    def fail(self, vid: str, message: str, own: bool | None = None) -> None:
        """The first failure sends every other vehicle to RTL (through the shared stop).
        A failure of a vehicle flown here (`own`; by default: one with a flight here) is
        announced to the fleet's other processes."""
        with self._lock:
            if self.failed is not None or self.stop.is_set():
                return
            self.failed = (vid, message)
            if (vid in self.flights if own is None else own) and self.announce is not None:
                self.announce("failed", vid, message)
            self.say(f"fleet: {vid} failed ({message}): every vehicle to RTL")
            self.all_rtl()

    def all_rtl(self) -> None:
        for fl in self.flights.values():
            fl.opts = replace(fl.opts, end_action="rtl")
        self.stop.set()


def connect_all(urls: dict[str, str], opts: FlightOptions) -> dict[str, Link]:
    """A connected link per vehicle, their system ids checked distinct; LinkError/UsageError
    (one line, naming the vehicle) with every link closed."""
    links: dict[str, Link] = {}
    try:
        for vid, url in urls.items():
            try:
                links[vid] = Link(url, timeouts=Timeouts(heartbeat_s=opts.connect_timeout_s,
                                                          response_s=1.5))
                links[vid].connect()
            except (LinkError, TransferError) as e:
                raise FlightError(f"{vid}: {str(e).removeprefix('url: ')}") from None
        seen: dict[int, str] = {}
        for vid, link in links.items():
            ts = int(link.target_system)
            if ts in seen:
                raise UsageError(f"connect: {seen[ts]} and {vid} both answer as system {ts}: "
                                 "give each autopilot its own SYSID_THISMAV (SITL: --sysid N)")
            seen[ts] = vid
    except BaseException:
        for link in links.values():
            link.close()
        raise
    return links


def fly_fleet(plan: Plan, vehicles: list[Vehicle], urls: dict[str, str], out_dir: str | Path,
              opts: FlightOptions, progress: Callable[[str], None] | None = None,
              stop: threading.Event | None = None) -> FleetResult:
    """Fly the fleet plan's vehicles (`read_fleet`, each with its mission) on the autopilots
    at urls (vehicle id -> URL): connect every vehicle (distinct system ids), fly them
    together, end them together;
    write <out>/<id>/flight.csv, <out>/flight.json and flight.png (nothing when nothing was
    flown). Exit codes as flight.fly's; a failure's is the first failed vehicle's."""
    out, created = Path(out_dir), []
    say = progress or (lambda s: sys.stderr.write(s + "\n"))
    try:
        created = prepare_out(out, opts.out_min_free_bytes)  # removes what it made on error
        links = connect_all(urls, opts)
    except (UsageError, FlightError) as e:
        remove_created(created)
        return FleetResult(EXIT_INPUT if isinstance(e, UsageError) else EXIT_FAILURE, str(e),
                           None, out)
    fleet = Fleet([v.id for v in vehicles], say)
    for v in vehicles:
        FleetFlight(
            fleet, v.id, v.plan, v.mission, links[v.id], out / v.id, opts,
            lambda s, vid=v.id: say(s.replace("fly:", f"fly {vid}:", 1)), None, fleet.stop)
    say("fleet: " + ", ".join(f"{v.id} system {links[v.id].target_system} at {urls[v.id]}"
                              for v in vehicles))
    results = _run_threads(fleet, links, stop)
    code, msg = _outcome(fleet, results)
    rows = {vid: np.array(fl.rows, float) for vid, fl in fleet.flights.items() if fl.rows}
    rep = None
    if rows:
        reached = {vid: fl.reached_s if opts.mode == "mission" else None
                   for vid, fl in fleet.flights.items()}
        rep = fleet_report(plan, vehicles, rows, reached, finished=code == 0)
        rep.update(mode=opts.mode, finished=code == 0, message=msg,
                   status="finished" if code == 0 else "interrupted" if code > 128 else "failed",
                   clock_start_spread_s=_spread(fleet.clock_wall_s),
                   results={vid: {"exit_code": c, "message": m, "url": urls[vid],
                                  "system_id": int(links[vid].target_system),
                                  "setpoint_gaps": fleet.flights[vid].setpoint_gaps}
                            for vid, (c, m) in results.items()})
        write_fleet_files(out, vehicles, rows, rep, say)
    else:
        remove_created(created)
    return FleetResult(code, msg, rep, out, results)


def _run_threads(fleet: Fleet, links: dict[str, Link], stop: threading.Event | None
                 ) -> dict[str, tuple[int, str]]:
    """Every vehicle's flight in its own thread; a failure, the caller's stop, Ctrl-C or
    SIGTERM (errors.Terminated) sends all to RTL. (vehicle id -> (exit code, message))."""
    results: dict[str, tuple[int, str]] = {}

    def one(vid: str) -> None:
        fl = fleet.flights[vid]
        try:
            results[vid] = r = _fly_connected(fl, links[vid], fl.progress)
        except Exception as e:  # noqa: BLE001 - a bug in one thread must still stop the rest
            results[vid] = r = (EXIT_FAILURE, f"internal error: {type(e).__name__}: {e}")
        if r[0] != 0:
            fleet.fail(vid, r[1])  # also a failure before arming: nobody waits for it
    threads = [threading.Thread(target=one, args=(vid,), name=f"fly-{vid}", daemon=True)
               for vid in fleet.ids]
    for t in threads:
        t.start()
    interrupted: int | None = None
    while any(t.is_alive() for t in threads):
        try:
            for t in threads:
                t.join(0.1)
            if stop is not None and stop.is_set() and interrupted is None:
                interrupted = EXIT_INTERRUPTED
                fleet.all_rtl()
        except KeyboardInterrupt as e:  # Ctrl-C, or SIGTERM/SIGHUP as errors.Terminated
            if interrupted is None:
                interrupted = int(getattr(e, "exit_code", EXIT_INTERRUPTED))
                fleet.say("fleet: interrupted: every vehicle to RTL")
                fleet.all_rtl()
    fleet.interrupted = interrupted
    return results


def _outcome(fleet: Fleet, results: dict[str, tuple[int, str]]) -> tuple[int, str]:
    """The fleet's exit code and message: an interrupt's, the first failure's, or 0."""
    code = fleet.interrupted
    if code is not None:
        sig = "" if code == EXIT_INTERRUPTED else f" by signal {code - 128}"
        return code, f"interrupted{sig}; every vehicle sent to RTL"
    if fleet.failed is not None:
        vid, msg = fleet.failed
        return results.get(vid, (EXIT_FAILURE, msg))[0] or EXIT_FAILURE, \
            f"{vid}: {msg}; every other vehicle sent to RTL"
    return 0, "fleet flight finished"


def _spread(wall_s: dict[str, float]) -> float | None:
    """Wall seconds between the first and the last vehicle's slot-clock start."""
    return float(max(wall_s.values()) - min(wall_s.values())) if wall_s else None


def write_fleet_files(out: Path, vehicles: list[Vehicle], rows: dict[str, np.ndarray],
                      rep: dict[str, Any], say: Callable[[str], None]) -> None:
    """flight.json, then flight.png (report.write_report_files)."""
    report.write_report_files(out, rep, lambda path: plot_fleet(vehicles, rows, path), say)


def plot_fleet(vehicles: list[Vehicle], rows: dict[str, np.ndarray], path: str | Path) -> None:
    """flight.png: every vehicle's planned and flown track, and the separation over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5))
    for i, v in enumerate(vehicles):
        _, xy = plan_track(v.plan)
        a.plot(xy[:, 0], xy[:, 1], "--", color=f"C{i}", label=f"{v.id} planned")
        if v.id in rows:
            a.plot(rows[v.id][:, 1], rows[v.id][:, 2], color=f"C{i}", label=f"{v.id} flown")
    sc = vehicles[0].plan.scenario
    a.plot(*sc.alice_m[:2], "bs", label="Alice")
    a.plot(*sc.bob_m[:2], "g^", label="Bob")
    for i, c in enumerate(sc.eve_candidates_m):
        a.plot(c[0], c[1], "rx", label="Eve candidates" if i == 0 else None)
    a.set_xlabel("x [m]")
    a.set_ylabel("y [m]")
    a.axis("equal")
    a.legend(loc="best", fontsize=8)
    a.set_title("tracks")
    for (ia, ra), (ib, rb) in combinations(sorted(rows.items()), 2):
        t = ra[:, 0]
        d = np.sqrt(sum((ra[:, j] - np.interp(t, rb[:, 0], rb[:, j])) ** 2 for j in (1, 2, 3)))
        b.plot(t, d, label=f"{ia}-{ib}")
    b.set_xlabel("slot clock t [s]")
    b.set_ylabel("flown separation [m]")
    b.set_title("separation")
    if len(rows) > 1:
        b.legend(loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


__all__ = ["Vehicle", "read_fleet", "parse_connects", "fleet_figures", "min_separation",
           "fleet_report", "FleetFlight", "Fleet", "GO_DELAY_S", "FleetResult", "connect_all",
           "fly_fleet"]
