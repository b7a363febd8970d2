"""The flight report: flight.csv (written by a thread), the scoring of what was flown against
the plan, flight.json and flight.png, and the running figures each telemetry sample carries.

flight.csv rows: t_s, x_m, y_m, z_m (plan frame: ENU metres about Alice = home), jam_power_w
(decoded from the PWM the autopilot output), source_power_w (Alice's schedule). The scoring
is pure (the tests recompute it independently).
"""
from __future__ import annotations

import csv
import json
import math
import os
import queue
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..metrics import SecrecyEvaluator, evaluate_plan
from ..objectives import NEEDS_EVE
from ..planfile import Plan, atomic_write_text
from ..risk import weighted_mean
from .mission import Mission
from .track import along_track_s, plan_track, plan_xy_at, slot_at

CSV_COLUMNS = ("t_s", "x_m", "y_m", "z_m", "jam_power_w", "source_power_w")
#: The lateness of a sample is searched this far (slot-clock seconds) around its time.
LATENESS_WINDOW_S = 30.0


def flown_at(plan: Plan, rows: np.ndarray, slots: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
    """Per slot n (all, or `slots`), from flight.csv rows: the flown position (x, y, z) at the
    slot's end, (n + 1) slot_s (linear between rows), and the jamming power in force at
    mid-slot (the last row at or before it). Rows after the slot's end do not change it, so
    a stream can score each slot as soon as a row reaches its end (bridge_core.FlownStates)."""
    t = rows[:, 0]
    te = plan.t_s if slots is None else plan.t_s[np.asarray(slots, int)]
    q = np.column_stack([np.interp(te, t, rows[:, j]) for j in (1, 2, 3)])
    mid = te - 0.5 * plan.slot_s
    k = np.clip(np.searchsorted(t, mid, side="right") - 1, 0, len(t) - 1)
    return q, np.nan_to_num(rows[k, 4], nan=0.0)  # no SERVO_OUTPUT_RAW yet: counted as off


def secrecy_figures(plan: Plan) -> dict[str, Any]:
    """Expected and worst secrecy over E (evaluation grid) and at each candidate."""
    r = evaluate_plan(plan, exact=False).to_dict()  # the report's JSON form of the figures
    return {k: r[k] for k in ("expected_bps_hz", "worst_bps_hz", "at_candidates",
                              "evaluation_set")}


def slots_flown(plan: Plan, rows: np.ndarray) -> int:
    """How many slots the flight flew: those that ended (t_end <= the last row's t)."""
    return int(np.searchsorted(plan.t_s, rows[-1, 0], side="right")) if len(rows) else 0


def first_slots(plan: Plan, n: int) -> Plan:
    """The plan cut to its first n slots (its figures are those of the slots 0..n-1)."""
    return replace(plan, q_xy_m=plan.q_xy_m[:n], source_power_w=plan.source_power_w[:n],
                   jam_power_w=plan.jam_power_w[:n], metrics={})


def flight_report(plan: Plan, rows: np.ndarray, mission: Mission,
                  reached_s: dict[int, float] | None = None,
                  finished: bool = False, schedule: Plan | None = None) -> dict[str, Any]:
    """Planned vs flown secrecy (metrics.evaluate_plan on both), horizontal error and lateness.
    (issue 16, fault 7) Both are scored over the slots flown, `slots_flown` of
    `slots_planned`: all of them for a finished flight, else those that ended before the
    last row; the plan's figures over all its slots are `planned_whole`. `schedule`: the
    plan in force at the end (a closed-loop replan), whose Alice powers the flown use."""
    n = plan.n_slots if finished else slots_flown(plan, rows)
    pl_whole = secrecy_figures(plan)
    pl, fl = pl_whole, None
    if n:
        q, pu = flown_at(plan, rows, np.arange(n))
        if n < plan.n_slots:
            pl = secrecy_figures(first_slots(plan, n))
        flown_sched = first_slots(plan if schedule is None else schedule, n)
        fl = secrecy_figures(replace(flown_sched, q_xy_m=q[:, :2], jam_power_w=pu))
    return {
        "planned": pl,
        "flown": fl,
        "planned_whole": pl_whole,
        **slots_scored(plan, n),
        **secrecy_ratios(pl, fl),
        **tracking_report(plan, rows, mission, reached_s),
        "evaluation_set": pl["evaluation_set"],
    }


def slots_scored(plan: Plan, n: int) -> dict[str, Any]:
    """Which slots the flown figures cover: the first n (fault 7)."""
    return {"slots_flown": n, "slots_planned": plan.n_slots,
            "scored_over": f"slots 0..{n - 1} (t <= {n * plan.slot_s:g} s): the slots flown"
                           if n else "no slot flown"}


def secrecy_ratios(pl: dict[str, Any], fl: dict[str, Any] | None) -> dict[str, Any]:
    """Flown over planned: the expected secrecy and the secrecy at each candidate."""
    return {"ratio_expected": _ratio(fl["expected_bps_hz"], pl["expected_bps_hz"]) if fl else None,
            "ratio_at_candidates": [_ratio(f["secrecy_bps_hz"], p["secrecy_bps_hz"])
                                    for f, p in zip(fl["at_candidates"], pl["at_candidates"])]
                                   if fl else []}


def tracking_report(plan: Plan, rows: np.ndarray, mission: Mission,
                    reached_s: dict[int, float] | None = None) -> dict[str, Any]:
    """Horizontal error against the plan at the same slot time, and lateness."""
    T = plan.n_slots * plan.slot_s
    inside = (rows[:, 0] >= 0) & (rows[:, 0] <= T)
    err = np.hypot(*(rows[inside, 1:3] - plan_xy_at(plan, rows[inside, 0])).T)
    row_late = row_lateness_s(plan, rows[inside])
    worst = int(np.argmax(err)) if len(err) else -1
    late = waypoint_lateness(plan, rows, mission, reached_s)
    lat = [x["lateness_s"] for x in late if x["lateness_s"] is not None]
    return {
        "max_horizontal_error_m": float(err[worst]) if worst >= 0 else None,
        "max_horizontal_error_at_s": float(rows[inside, 0][worst]) if worst >= 0 else None,
        "lateness": late,
        "max_lateness_s": max(lat, key=abs) if lat else None,
        "tracking": {"error_m": stats(err), "lateness_s": stats(row_late)},
        "rows": int(len(rows)),
        "flown_s": float(rows[-1, 0]) if len(rows) else 0.0,
    }


def row_lateness_s(plan: Plan, rows: np.ndarray) -> np.ndarray:
    """Per flight.csv row: t - tau, tau the slot-clock time at which the planned track
    passes closest to the row's position (track.along_track_s; positive: behind the plan)."""
    kt, kxy = plan_track(plan)
    return np.array([r[0] - along_track_s(kt, kxy, r[1:3], r[0], LATENESS_WINDOW_S)
                     for r in rows], float)


def stats(x: np.ndarray) -> dict[str, float | None]:
    """Mean, 95th percentile and maximum (None for no samples)."""
    x = np.asarray(x, float)
    if not len(x):
        return {"mean": None, "p95": None, "max": None}
    return {"mean": float(np.mean(x)), "p95": float(np.percentile(x, 95)),
            "max": float(np.max(x))}


def wind_summary(samples: list[tuple[float, float, float]]) -> dict[str, Any] | None:
    """The autopilot's WIND estimates (t_s, from_deg, speed_mps) while the slot clock ran:
    their count, mean speed, the direction of the mean wind vector (where it comes from) and
    the largest speed; None without samples."""
    if not samples:
        return None
    a = np.array(samples, float)
    rad = np.radians(a[:, 1])
    e, n = np.mean(a[:, 2] * np.sin(rad)), np.mean(a[:, 2] * np.cos(rad))
    return {"samples": int(len(a)), "mean_speed_mps": float(np.mean(a[:, 2])),
            "mean_from_deg": float(np.degrees(np.arctan2(e, n)) % 360.0),
            "max_speed_mps": float(np.max(a[:, 2]))}


def waypoint_lateness(plan: Plan, rows: np.ndarray, mission: Mission,
                      reached_s: dict[int, float] | None = None) -> list[dict[str, Any]]:
    """Per plan waypoint of the mission: when it was planned and reached (the autopilot's
    MISSION_ITEM_REACHED when given, else the closest approach on the first pass). A
    waypoint the flight never passed and whose planned time came after its end was never
    reached: its reached_s and lateness_s are None (issue 16, fault 7)."""
    late = []
    end_s = float(rows[-1, 0]) if len(rows) else -math.inf
    for (seq, slot), t_plan in zip(mission.waypoint_slots, mission.waypoint_arrival_s):
        target = plan.scenario.q0_m if slot < 0 else plan.q_xy_m[slot]
        if reached_s and seq in reached_s:
            t_got, how = reached_s[seq], "MISSION_ITEM_REACHED"
        else:
            t_got, how = _arrival_s(rows, np.asarray(target, float), t_plan,
                                    _speed_into(plan, slot), end_s=end_s), \
                "closest approach on the first pass"
            if t_got is None:
                how = "never reached"
        late.append({"seq": seq, "slot": slot, "planned_s": t_plan, "reached_s": t_got,
                     "lateness_s": None if t_got is None else t_got - t_plan, "by": how})
    return late


def _speed_into(plan: Plan, slot: int) -> float:
    """The planned speed of the slot that ends at q[slot]."""
    if slot < 0:
        return 0.0
    prev = plan.scenario.q0_m if slot == 0 else plan.q_xy_m[slot - 1]
    return float(np.hypot(*(plan.q_xy_m[slot] - prev))) / plan.slot_s


def _ratio(a: float, b: float) -> float | None:
    return a / b if b > 0 else None


def _arrival_s(rows: np.ndarray, xy: np.ndarray, t_plan: float, speed_mps: float,
               window_s: float = 30.0, near_m: float = 2.0,
               end_s: float = math.inf) -> float | None:
    """When the flight reached xy, near t_plan (+- window_s): the closest approach during
    the first pass through the near_m disc (the time a pass at speed_mps takes to cross it),
    so that a hover there counts from its start; without a pass, the closest approach, or
    None when the flight ended (end_s) before t_plan."""
    sel = np.abs(rows[:, 0] - t_plan) <= window_s
    if not np.any(sel):
        return None
    t = rows[sel, 0]
    d = np.hypot(rows[sel, 1] - xy[0], rows[sel, 2] - xy[1])
    near = np.flatnonzero(d <= near_m)
    if not len(near):
        return float(t[int(np.argmin(d))]) if t_plan <= end_s else None
    t_in = t[near[0]]
    w = (t >= t_in) & (t <= t_in + 2 * near_m / max(speed_mps, 0.1))
    return float(t[w][int(np.argmin(d[w]))])


# ---- flight.csv --------------------------------------------------------------------------
def row_text(t_s: float, xyz_m: tuple[float, float, float], jam_power_w: float,
             source_power_w: float) -> list[str]:
    """A flight.csv row as text (the numbers the file holds, to the digit)."""
    return [f"{t_s:.3f}", f"{xyz_m[0]:.3f}", f"{xyz_m[1]:.3f}", f"{xyz_m[2]:.3f}",
            f"{jam_power_w:.6e}", f"{source_power_w:.6e}"]


def read_csv(path: str | Path) -> np.ndarray:
    data = np.genfromtxt(path, delimiter=",", skip_header=1, ndmin=2)
    return data.reshape(-1, len(CSV_COLUMNS))


class CsvWriter:
    """flight.csv written and flushed by a thread every 0.5 s, so that a disk stalled by
    others' writes never holds up the setpoint stream; close() writes everything queued.
    (issue 16, failsafe) The rows go to a hidden `.flight.csv.part` renamed at close(): the
    file is whole or absent. A write that fails (a full disk) sets `error` and drops the
    part; the flight checks `error` and ends."""

    def __init__(self, path: Path):
        self.path, self.part = path, path.with_name(f".{path.name}.part")
        self.error: OSError | None = None
        self._q: "queue.Queue[list[str] | None]" = queue.Queue()
        self._f = open(self.part, "w", newline="")
        self._w = csv.writer(self._f)
        self._t = threading.Thread(target=self._run, name="flight.csv", daemon=True)
        self._t.start()
        self.put(list(CSV_COLUMNS))

    def put(self, row: list[str]) -> None:
        self._q.put(row)

    def _write(self, row: list[str]) -> None:
        self._w.writerow(row)

    def _run(self) -> None:
        last = time.monotonic()
        while True:
            try:
                row = self._q.get(timeout=0.5)
            except queue.Empty:
                row = []
            if row is None:
                break
            if self.error is not None:
                continue  # drain: the file is lost, the flight is ending
            try:
                if row:
                    self._write(row)
                if time.monotonic() - last >= 0.5:
                    self._f.flush()
                    last = time.monotonic()
            except OSError as e:
                self.error = e
        try:
            self._f.close()
            if self.error is None:
                os.replace(self.part, self.path)
        except OSError as e:
            self.error = self.error or e
        if self.error is not None:
            self.part.unlink(missing_ok=True)

    def close(self) -> None:
        self._q.put(None)
        self._t.join()


# ---- flight.json and flight.png ----------------------------------------------------------
def write_json(path: Path, report: dict[str, Any]) -> None:
    atomic_write_text(path, json.dumps(report, indent=1, allow_nan=False,
                                       default=_json_default) + "\n")


def _json_default(v: Any) -> Any:
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    raise TypeError(type(v).__name__)


def write_files(out: Path, plan: Plan, rows: np.ndarray, report: dict[str, Any],
                say: Callable[[str], None]) -> None:
    """flight.json, then flight.png (a plot that fails is reported, never loses the log);
    each whole or not at all (a full disk leaves neither a partial file)."""
    write_report_files(out, report,
                       lambda path: plot(plan, rows, path, report.get("slots_flown")), say)


def write_report_files(out: Path, report: dict[str, Any], plot_to: Callable[[Path], None],
                       say: Callable[[str], None]) -> None:
    """write_files with any plot: `plot_to(path)` draws flight.png at path."""
    try:
        write_json(out / "flight.json", report)
    except OSError as e:
        say(f"fly: flight.json not written: {e.strerror or e}")
    part = out / ".flight.part.png"  # matplotlib reads the format off the name
    try:
        plot_to(part)
        os.replace(part, out / "flight.png")
    except Exception as e:  # noqa: BLE001 - a plot must not lose the log
        part.unlink(missing_ok=True)
        say(f"fly: flight.png not written: {e}")


def secrecy_curves(plan: Plan, rows: np.ndarray, n_flown: int) -> dict[str, Any]:
    """The data of flight.png's secrecy panel: for the planned and the flown states, the
    slot-clock times and the running mean of the per-slot secrecy. That is the secrecy at
    Eve for a plan made for a known Eve (a NEEDS_EVE objective, plan.extra["eve_m"]), else
    the expected secrecy over E under the prior; the flown curve covers the n_flown slots
    flown only (issue 16, fault 7 and item 4)."""
    ev = SecrecyEvaluator(plan.scenario)
    eve = plan.extra.get("eve_m") if plan.objective in NEEDS_EVE else None
    if eve is not None:
        pts = np.array([eve[:2]], float)
        caw, w = ev.channel.c_aw(pts), np.ones(1)
        label = f"secrecy at Eve ({eve[0]:g}, {eve[1]:g}) [bit/s/Hz]"
    else:
        pts, caw, w = ev.points_xy_m, ev.c_aw, ev.weights
        label = "expected secrecy over E [bit/s/Hz]"
    q, pu = (flown_at(plan, rows, np.arange(n_flown)) if n_flown
             else (np.zeros((0, 3)), np.zeros(0)))
    out: dict[str, Any] = {"ylabel": label, "eve_m": eve}
    for lab, qq, pp, n in (("planned", plan.q_xy_m, plan.jam_power_w, plan.n_slots),
                           ("flown", q[:, :2], pu, n_flown)):
        pa = plan.source_power_w[:n]
        rb = ev.bob_rate(qq, pa, pp)
        s = np.maximum(rb[:, None] - ev.eve_rate(qq, pa, pp, pts, caw), 0) @ w  # per slot
        out[lab] = (plan.t_s[:n], np.cumsum(s) / np.arange(1, n + 1))
    return out


def plot(plan: Plan, rows: np.ndarray, path: str | Path, n_flown: int | None = None) -> None:
    """flight.png: planned vs flown track, secrecy over time (secrecy_curves; the flown
    curve over the n_flown slots flown, all by default), and the horizontal error and
    lateness against time."""
    # matplotlib is heavy (0.5 s to import): only a flight that ends pays for it.
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b, c) = plt.subplots(1, 3, figsize=(17, 4.5))
    _plot_track(a, plan, rows)
    cur = secrecy_curves(plan, rows, plan.n_slots if n_flown is None else n_flown)
    for lab, st in (("planned", "k--"), ("flown", "C1")):
        b.plot(*cur[lab], st, label=f"{lab}: running mean")
    b.set_xlabel("slot clock t [s]")
    b.set_ylabel(cur["ylabel"])
    b.legend(loc="best")
    b.set_title("secrecy over time")
    _plot_tracking(c, plan, rows)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _plot_track(a: Any, plan: Plan, rows: np.ndarray) -> None:
    _, xy = plan_track(plan)
    a.plot(xy[:, 0], xy[:, 1], "k--", label="planned")
    a.plot(rows[:, 1], rows[:, 2], "C1", label="flown")
    sc = plan.scenario
    a.plot(*sc.alice_m[:2], "bs", label="Alice")
    a.plot(*sc.bob_m[:2], "g^", label="Bob")
    for i, c in enumerate(sc.eve_candidates_m):
        a.plot(c[0], c[1], "rx", label="Eve candidates" if i == 0 else None)
        a.annotate(f"E{i}", (c[0], c[1]), textcoords="offset points", xytext=(4, 4),
                   color="r", fontsize=8)
    a.set_xlabel("x [m]")
    a.set_ylabel("y [m]")
    a.axis("equal")
    a.legend(loc="best")
    a.set_title("track")


def _plot_tracking(a: Any, plan: Plan, rows: np.ndarray) -> None:
    """Horizontal error (left axis) and lateness (right axis) of each row against t."""
    T = plan.n_slots * plan.slot_s
    r = rows[(rows[:, 0] >= 0) & (rows[:, 0] <= T)]
    a.plot(r[:, 0], np.hypot(*(r[:, 1:3] - plan_xy_at(plan, r[:, 0])).T), "C3",
           label="horizontal error")
    a.set_xlabel("slot clock t [s]")
    a.set_ylabel("horizontal error [m]", color="C3")
    b = a.twinx()
    b.plot(r[:, 0], row_lateness_s(plan, r), "C0", label="lateness")
    b.set_ylabel("lateness [s] (> 0: behind the plan)", color="C0")
    a.set_title("tracking")


# ---- the running figures of each sample --------------------------------------------------
class FlightProgress:
    """Per logged row: the slot, the horizontal error and lateness against the plan, and the
    running flown secrecy: the expected secrecy over E (metrics.SecrecyEvaluator's per-point
    secrecy, averaged over the slots that have ended, under the prior) of the slots flown so
    far, each scored as flown_at scores it, so the last value is flight.json's flown
    expected_bps_hz. Costs one evaluation-grid pass per slot (not the monitor's full figures)."""

    def __init__(self, plan: Plan):
        self.plan = plan
        self.knots_t_s, self.knots_xy_m = plan_track(plan)
        self.ev = SecrecyEvaluator(plan.scenario)
        self._sum_point = np.zeros(len(self.ev.points_xy_m))
        self.secrecy_bps_hz = float("nan")
        self.slots_flown = 0
        self._rows: list[tuple[float, ...]] = []  # from the row before the next slot's middle

    def add(self, row: tuple[float, ...]) -> dict[str, Any]:
        """Take one flight.csv row (numbers); the sample's progress figures."""
        plan, t = self.plan, row[0]
        self._rows.append(row)
        self._score(min(int(np.searchsorted(plan.t_s, t, side="right")), plan.n_slots))
        xy = np.array(row[1:3])
        kt, kxy = self.knots_t_s, self.knots_xy_m
        tau = along_track_s(kt, kxy, xy, t, LATENESS_WINDOW_S)
        err = math.hypot(xy[0] - np.interp(t, kt, kxy[:, 0]), xy[1] - np.interp(t, kt, kxy[:, 1]))
        return {"slot": slot_at(plan, t), "error_m": float(err), "lateness_s": t - tau,
                "flown_secrecy_bps_hz": self.secrecy_bps_hz, "slots_flown": self.slots_flown}

    def _score(self, n_due: int) -> None:
        """Score the slots that have ended (t_end <= the last row's t), in order."""
        if n_due <= self.slots_flown:
            return
        plan, rows = self.plan, np.array(self._rows, float)
        slots = np.arange(self.slots_flown, n_due)
        q, pu = flown_at(plan, rows, slots)
        s = self.ev.secrecy_per_point(q[:, :2], plan.source_power_w[slots], pu)
        self._sum_point += len(slots) * s
        self.slots_flown = n_due
        self.secrecy_bps_hz = weighted_mean(self.ev.weights, self._sum_point / n_due)
        mid = (n_due + 0.5) * plan.slot_s  # the next slot needs the row at or before it
        k = int(np.searchsorted(rows[:, 0], mid, side="right")) - 1
        self._rows = self._rows[max(k, 0):]
