"""The monitor's figures without ROS: per-slot and flight-average secrecy of a stream of UAV
states (``MonitorCore``); ``monitor_node`` is its adapter."""
from __future__ import annotations

import json
from collections import OrderedDict
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from .. import prior
from ..metrics import RunningSecrecy, SecrecyEvaluator, SlotFigures
from ..scenario import Scenario
from .convert import FlightPlan, MessageError, StateSample, check_state_in_plan
from .params import ParamSpec, settings_type

NODE_NAME = "monitor"
#: Scenario fields that change the secrecy figures of a UAV state (not the timing).
PHYSICS_KEYS = ("alice_m", "bob_m", "eve_candidates_m", "altitude_m", "beta0_db",
                "path_loss_exponent", "ellipse_a_m", "guard_bob_m", "guard_alice_m",
                "eval_grid_spacing_m")


def monitor_specs() -> list[ParamSpec]:
    return [
        ParamSpec("heatmap_resolution_m", 10.0, "Cell size of the secrecy heat map [m].",
                  0.5, 1000.0),
        ParamSpec("heatmap_rate_hz", 2.0, "Wall-clock rate of the heat map [Hz]; 0 = off.",
                  0.0, 100.0),
        ParamSpec("heatmap_max_bps_hz", 0.0, "Secrecy rate drawn as 100 in the heat map "
                  "[bit/s/Hz]; 0 = Bob's rate in the slot.", 0.0, 100.0),
        ParamSpec("markers_rate_hz", 2.0, "Wall-clock rate of the RViz markers [Hz]; 0 = "
                  "only when the plan changes.", 0.0, 100.0),
    ]


#: The monitor's frozen settings, one field per row of monitor_specs().
MonitorSettings = settings_type("MonitorSettings", monitor_specs())


@dataclass
class StatusRecord:
    """Every field of SecrecyStatus (and what the demo logs): this slot's figures and the
    flight averages, each a ``metrics.SlotFigures``; the risk levels and the prior they are
    taken at (the plan's scenario)."""

    slot: int
    t_s: float
    uav_position: list[float]
    source_power_w: float
    jam_power_w: float
    now: SlotFigures
    avg: SlotFigures
    eve_candidates: list[list[float]]
    plan_id: str
    alpha: float = 0.5
    s_min: float = 0.05
    prior: str = "uniform"
    finished: bool = False
    slots_averaged: int = 0
    filled_from_plan: int = 0

    def to_dict(self) -> dict[str, Any]:
        """Flat, with SecrecyStatus's field names: `now`'s as they are, `avg`'s as avg_*."""
        d = {k: v for k, v in asdict(self).items() if k not in ("now", "avg")}
        for prefix, fig in (("", self.now), ("avg_", self.avg)):
            for k, v in asdict(fig).items():
                d[prefix + k] = [float(x) for x in v] if isinstance(v, np.ndarray) else float(v)
        return d


def physics_key(sc: Scenario) -> str:
    d = sc.to_dict()
    return json.dumps({k: d[k] for k in PHYSICS_KEYS}, sort_keys=True)


class MonitorCore:
    """Per-slot and flight-average secrecy for a stream of UAV states."""

    MAX_PENDING = 100_000
    MAX_PLANS = 64

    def __init__(self, points_xy_m: np.ndarray | None = None) -> None:
        self.points_override = points_xy_m
        self.plans: OrderedDict[str, FlightPlan] = OrderedDict()
        self.pending_rejected: list[MessageError] = []
        self.latest_plan: FlightPlan | None = None
        self.scenario: Scenario | None = None
        self.evaluator: SecrecyEvaluator | None = None
        self.running: RunningSecrecy | None = None
        self._key = ""
        self.flight_ids: set[str] = set()
        self.last_slot = -1
        self.pending: list[StateSample] = []
        self.filled = 0
        self.last_record: StatusRecord | None = None
        self.last_sample: StateSample | None = None
        self.updates = 0

    # ---- plans ----------------------------------------------------------------------------
    def on_plan(self, fp: FlightPlan) -> list[StatusRecord]:
        if fp.scenario is None:
            raise MessageError("scenario_json", f"plan {fp.plan_id} has none")
        self.plans[fp.plan_id] = fp
        self.plans.move_to_end(fp.plan_id)
        while len(self.plans) > self.MAX_PLANS:
            self.plans.popitem(last=False)
        self.latest_plan = fp
        key = physics_key(fp.scenario)
        if key != self._key:
            self.scenario = fp.scenario
            self.evaluator = SecrecyEvaluator(fp.scenario, self.points_override)
            self.running = RunningSecrecy(self.evaluator)
            self._key = key
            self.flight_ids.clear()
            self.last_slot = -1
        else:  # same physics: the per-point sums stay; the prior and the levels may change
            self.scenario = fp.scenario
            assert self.evaluator is not None
            self.evaluator.adopt(fp.scenario)
        pending, self.pending = self.pending, []
        out: list[StatusRecord] = []
        for s in pending:
            try:
                out += self.on_state(s)
            except MessageError as e:  # the node reports these (one line each)
                self.pending_rejected.append(e)
        return out

    # ---- states ---------------------------------------------------------------------------
    def _new_flight(self, s: StateSample) -> bool:
        if self.last_slot < 0 or s.slot < self.last_slot:
            return True
        fp = self.plans[s.plan_id]
        return s.plan_id not in self.flight_ids and fp.parent_plan_id not in self.flight_ids

    def on_state(self, s: StateSample) -> list[StatusRecord]:
        """Records for a state (none for holding/duplicate states, or before its plan);
        MessageError for a state outside its plan's slots."""
        if s.holding or not s.plan_id:
            return []
        if s.plan_id not in self.plans or self.running is None:
            if len(self.pending) >= self.MAX_PENDING:
                raise MessageError("plan_id", f"{s.plan_id!r} is no known plan, and "
                                   f"{self.MAX_PENDING} states already wait for theirs")
            self.pending.append(s)
            return []
        check_state_in_plan(s, self.plans[s.plan_id])
        if s.slot == self.last_slot and s.plan_id in self.flight_ids:
            return []  # a repeat of a state already counted
        assert self.running is not None and self.evaluator is not None
        if self._new_flight(s):
            self.running.reset()
            self.flight_ids = set()
            self.last_slot = self.plans[s.plan_id].first_flight_slot - 1
            self.filled = 0
        self.flight_ids.add(s.plan_id)
        out = []
        # slots the monitor missed: take them from the plan being flown (counted in `filled`)
        fp = self.plans[s.plan_id]
        first = fp.first_flight_slot
        for k in range(max(self.last_slot + 1, first), s.slot):  # within the plan: bounded
            j = k - first
            self.running.add(fp.waypoints_xyz_m[j, :2], fp.source_power_w[j], fp.jam_power_w[j])
            self.filled += 1
        out.append(self._record(s))
        self.last_slot = s.slot
        return out

    def _record(self, s: StateSample) -> StatusRecord:
        assert self.running is not None and self.evaluator is not None
        fig, avg = self.running.add(s.xyz_m[:2], s.source_power_w, s.jam_power_w)
        self.updates += 1
        cand = [[float(c[0]), float(c[1]), 0.0] for c in self.evaluator.candidates_xy_m]
        sc = self.evaluator.sc
        rec = StatusRecord(
            slot=s.slot, t_s=s.t_s, uav_position=[float(x) for x in s.xyz_m],
            source_power_w=float(s.source_power_w), jam_power_w=float(s.jam_power_w),
            now=fig, avg=avg, eve_candidates=cand, plan_id=s.plan_id, alpha=sc.alpha,
            s_min=sc.s_min, prior=prior.spec(sc), finished=s.finished,
            slots_averaged=self.running.n, filled_from_plan=self.filled)
        self.last_record, self.last_sample = rec, s
        return rec
