"""The flight's closed loop (issue 16 item 2): when the vehicle strays from the schedule it
flies (error or lateness past a threshold), ask for a replan from the current state and the
current time with the energy left, on a worker thread, and splice the new remainder into the
schedule at a switch slot far enough ahead for the solve. The vehicle keeps flying the old
schedule until the switch; a result that comes after it is dropped.

The replan is `planning.remainder_scenario` + `planning.make_plan`, the code the planner
node's replan from current uses. The new remainder starts where the vehicle is expected at
the switch: on the schedule's track, as late as it is now.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, replace
from typing import Any, Callable

import numpy as np

from .. import planning
from ..errors import UavjamError
from ..planfile import Plan
from .track import along_track_s, plan_track, plan_xy_at, slot_at

#: Lateness is searched this far (slot-clock seconds) around the clock's time.
WINDOW_S = 30.0
#: After a replan's switch, the vehicle settles onto the new schedule this long (slot-clock
#: s) before the loop may trigger again.
COOLDOWN_S = 10.0


@dataclass(frozen=True)
class LoopSettings:
    """Thresholds (0: that trigger is off), the solve's wall-clock limit, at most max_replans
    replans per flight, and the trigger must hold for hold_s autopilot seconds."""

    replan_error_m: float = 0.0
    replan_late_s: float = 0.0
    replan_solve_s: float = 60.0
    max_replans: int = 2
    hold_s: float = 1.0

    @property
    def on(self) -> bool:
        return self.replan_error_m > 0 or self.replan_late_s > 0


def splice(plan: Plan, k_switch: int, start_xy_m: np.ndarray, rest: Plan) -> Plan:
    """The schedule flown after a replan: plan's slots up to k_switch - 1, slot k_switch
    ending at start_xy_m (where the remainder starts), then rest's slots."""
    q = np.vstack([plan.q_xy_m[:k_switch], np.asarray(start_xy_m, float)[None, :], rest.q_xy_m])
    pa = np.concatenate([plan.source_power_w[:k_switch + 1], rest.source_power_w])
    pu = np.concatenate([plan.jam_power_w[:k_switch + 1], rest.jam_power_w])
    return replace(plan, q_xy_m=q, source_power_w=pa, jam_power_w=pu, metrics={})


def tail(plan: Plan, scenario: Any, k_switch: int) -> Plan:
    """Slots k_switch + 1 .. of plan, as a plan of the remainder scenario."""
    return replace(plan, scenario=scenario, q_xy_m=plan.q_xy_m[k_switch + 1:],
                   source_power_w=plan.source_power_w[k_switch + 1:],
                   jam_power_w=plan.jam_power_w[k_switch + 1:], metrics={})


class ClosedLoop:
    """Watches the error and lateness of the vehicle against `schedule` (the plan in force)
    and runs replans. `tick(t_s, xy_m, ratio)` once per position; it returns the new schedule
    at its switch time, else None. `replans` is flight.json's list."""

    def __init__(self, plan: Plan, settings: LoopSettings,
                 progress: Callable[[str], None] = lambda s: None):
        self.schedule, self.s, self.progress = plan, settings, progress
        self.objective = str(plan.objective)
        eve = plan.extra.get("eve_m")
        self.eve = None if eve is None else np.asarray(eve, float)[:2]
        self.replans: list[dict[str, Any]] = []
        self._since: float | None = None
        self._job: dict[str, Any] | None = None
        self._thread: threading.Thread | None = None
        self._cancel = threading.Event()
        #: No new trigger before this (slot clock s): the last switch + COOLDOWN_S.
        self._quiet_until = -math.inf
        self._track = plan_track(plan)
        #: The vehicle's speed limit (the flight sets it): a replan too far behind to reach
        #: qf at the design speed may use up to it (planning.remainder_scenario).
        self.speed_limit_mps: float | None = None

    def figures(self, t_s: float, xy_m: np.ndarray) -> tuple[float, float]:
        """(error m, lateness s) of a vehicle at xy_m at t_s against the schedule."""
        err = float(np.hypot(*(np.asarray(xy_m) - plan_xy_at(self.schedule, np.array([t_s]))[0])))
        late = t_s - along_track_s(*self._track, np.asarray(xy_m, float), t_s, WINDOW_S)
        return err, late

    def tick(self, t_s: float, xy_m: np.ndarray, ratio: float | None) -> Plan | None:
        if not self.s.on:
            return None
        if self._job is not None:
            return self._poll(t_s)
        if len(self.replans) >= self.s.max_replans or t_s < self._quiet_until:
            return None
        err, late = self.figures(t_s, xy_m)
        why = ""
        if self.s.replan_error_m > 0 and err > self.s.replan_error_m:
            why = f"error {err:.1f} m > {self.s.replan_error_m:g} m"
        elif self.s.replan_late_s > 0 and late > self.s.replan_late_s:
            why = f"late {late:.1f} s > {self.s.replan_late_s:g} s"
        if not why:
            self._since = None
            return None
        if self._since is None:
            self._since = t_s
        if t_s - self._since >= self.s.hold_s:
            self._since = None
            self._start(t_s, late, why, ratio or 1.0)
        return None

    def _start(self, t_s: float, late_s: float, why: str, ratio: float) -> None:
        """Fix the switch slot and the start, then solve on a worker thread."""
        sch = self.schedule
        # the switch waits for the solve's limit, half again for the two figures, a slot
        lead_slots = math.ceil(1.5 * self.s.replan_solve_s * ratio / sch.slot_s) + 1
        k = slot_at(sch, t_s) + lead_slots
        left = sch.n_slots - 1 - k
        rec: dict[str, Any] = {"t_s": round(t_s, 3), "reason": why,
                               "switch_t_s": round((k + 1) * sch.slot_s, 3), "slots_left": left}
        self.replans.append(rec)
        if left < 2:
            rec["status"] = "not replanned: too close to the end of the flight"
            self.progress(f"fly: {why} at t={t_s:.1f} s; {rec['status']}")
            return
        start = plan_xy_at(sch, np.array([(k + 1) * sch.slot_s - max(late_s, 0.0)]))[0]
        used = (float(np.sum(sch.jam_power_w[:k + 1])) * sch.slot_s,
                float(np.sum(sch.source_power_w[:k + 1])) * sch.slot_s)
        rec["start_m"] = [round(float(start[0]), 3), round(float(start[1]), 3)]
        self.progress(f"fly: {why} at t={t_s:.1f} s: replanning {left} slots from "
                      f"({start[0]:.1f}, {start[1]:.1f}), switch at t={(k + 1) * sch.slot_s:g} s")
        self._quiet_until = (k + 1) * sch.slot_s + COOLDOWN_S
        self._job = {"rec": rec, "k": k, "start": start, "out": None, "err": None}
        self._thread = threading.Thread(target=self._solve, args=(self._job, used),
                                        name="fly-replan", daemon=True)
        self._thread.start()

    def _solve(self, job: dict[str, Any], used: tuple[float, float]) -> None:
        """The replan (job["out"], ready to splice) and then, for the record, the predicted
        figures of the old and the new remainder."""
        sch, k, rec = self.schedule, job["k"], job["rec"]
        t0 = time.monotonic()
        deadline = t0 + self.s.replan_solve_s
        try:
            sc = planning.remainder_scenario(sch.scenario, job["start"], sch.n_slots - 1 - k,
                                             used, speed_limit_mps=self.speed_limit_mps)
            if sc.max_speed_mps != sch.scenario.max_speed_mps:
                rec["max_speed_mps"] = round(sc.max_speed_mps, 3)
            out = planning.make_plan(sc, self.objective, eve_xy_m=self.eve, exact_metrics=False,
                                     should_stop=lambda: (self._cancel.is_set()
                                                          or time.monotonic() > deadline))
            if not out.feasible:
                raise UavjamError(out.message)
        except (UavjamError, ValueError, ArithmeticError) as e:
            rec["solve_s"] = round(time.monotonic() - t0, 3)
            job["err"] = f"{type(e).__name__}: {e}"
            return
        rec["solve_s"] = round(time.monotonic() - t0, 3)
        rec["objective_before"] = planning.predicted_bps_hz(tail(sch, sc, k), self.eve)
        rec["objective_after"] = planning.predicted_bps_hz(out.plan, self.eve)
        if rec["objective_after"] <= rec["objective_before"]:
            job["err"] = "kept the old schedule: the replan predicts no gain"
            return
        job["out"] = out.plan

    def _poll(self, t_s: float) -> Plan | None:
        job = self._job
        assert job is not None
        switch_t = (job["k"] + 1) * self.schedule.slot_s
        rec = job["rec"]
        if job["out"] is None and job["err"] is None:
            if t_s >= switch_t + 2 * self.schedule.slot_s:  # a little late is still a switch
                rec["status"] = "dropped: the solve outlasted the switch"
                self._cancel.set()
                self._job = None
                self.progress(f"fly: replan {rec['status']}")
            return None
        if job["err"] is not None:
            kept = job["err"].startswith("kept")
            rec["status"] = job["err"] if kept else f"failed: {job['err']}"
            self._job = None
            self.progress(f"fly: replan {rec['status']}")
            return None
        if t_s < switch_t:
            return None  # solved early: the old schedule runs to the switch
        self._job = None
        self.schedule = splice(self.schedule, job["k"], job["start"], job["out"])
        self._track = plan_track(self.schedule)
        rec["status"] = "flown"
        self.progress(f"fly: flying the replanned remainder from t={switch_t:g} s")
        return self.schedule

    def close(self, wait_s: float = 30.0) -> None:
        """Stop a solve still running (the flight ended); wait up to wait_s for the figures
        of a replan's record."""
        self._cancel.set()
        if self._job is not None and "status" not in self._job["rec"]:
            self._job["rec"]["status"] = "dropped: the flight ended"
        if self._thread is not None:
            self._thread.join(wait_s)
