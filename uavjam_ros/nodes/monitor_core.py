"""The monitor's parameters; its figures (per-slot and flight-average secrecy of a stream
of UAV states, ``MonitorCore``) are library code in ``uavjam_ros.flown``, re-exported here;
``monitor_node`` is their adapter."""
from __future__ import annotations

from typing import Any

import numpy as np

from .. import models, prior, risk
from ..errors import MessageError
from ..flown import PHYSICS_KEYS, FlightPlan, MonitorCore, StateSample, StatusRecord, physics_key
from ..metrics import RunningSecrecy, SecrecyEvaluator, SlotFigures
from ..scenario import UAV_KEYS, Scenario
from .params import ParamSpec, settings_type

__all__ = ["NODE_NAME", "PHYSICS_KEYS", "FleetEvaluator", "FleetMonitorCore", "MonitorCore",
           "MonitorSettings", "StatusRecord", "physics_key", "monitor_specs"]

NODE_NAME = "monitor"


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
        ParamSpec("vehicle_ids", "", "A fleet: the vehicles' ids (= namespaces), comma "
                  "separated, e.g. uav0,uav1; the monitor sums their jamming (MODEL.md section "
                  "8) from /<id>/uavjam/plan and /<id>/uav/state. Empty = one UAV on this "
                  "stack's own topics. Read at start-up only.", read_only=True),
    ]


#: The monitor's frozen settings, one field per row of monitor_specs().
MonitorSettings = settings_type("MonitorSettings", monitor_specs())


# ---- fleet (issue 18 item 5, MODEL.md section 8) ------------------------------------------
def fleet_scenario(vehicles: list[tuple[str, Scenario]]) -> Scenario:
    """The fleet's scenario from its vehicles' one-UAV scenarios (Scenario.vehicle's
    inverse): the first one's shared keys, each vehicle's per-UAV keys."""
    uavs = [{"id": vid, **{k: sc.to_dict()[k] for k in UAV_KEYS}} for vid, sc in vehicles]
    return vehicles[0][1].replace(uavs=uavs)


class FleetEvaluator(SecrecyEvaluator):
    """`slot` of a fleet state: q_xy (K, 2), p_u (K,); the jamming of every vehicle adds up at
    Bob and at each Eve point (SecrecyEvaluator.fleet_jam_*), so RunningSecrecy averages a
    fleet's flight unchanged."""

    def slot(self, q_xy: np.ndarray, p_a_w: float, p_u_w: Any) -> tuple[SlotFigures, np.ndarray]:
        q = np.asarray(q_xy, float).reshape(-1, 1, 2)
        pu = np.asarray(p_u_w, float).reshape(-1, 1)
        pa = np.array([p_a_w], float)
        rb = float(self.bob_rate(q, pa, pu)[0])

        def eve(pts: np.ndarray, c_aw: np.ndarray) -> np.ndarray:
            jam = self.fleet_jam_points(q, pu, pts)[0]
            return models.rate_bits(models.eve_sinr(pa[0], jam, 1.0, c_aw, 1.0))
        re = eve(self.points_xy_m, self.c_aw)
        s = models.secrecy_bits(rb, re)
        s_c = models.secrecy_bits(rb, eve(self.candidates_xy_m, self.c_ac))
        rates = (rb, float(re.max()), risk.weighted_mean(self.weights, re))
        return self.figures(rates, s, s_c), s


class FleetMonitorCore:
    """The live secrecy of a fleet: K vehicles' plans and state streams; a slot is scored
    once every vehicle has reported it (the earlier slots of a vehicle that fell behind are
    dropped: a vehicle's state stream is in slot order)."""

    def __init__(self, ids: list[str], points_xy_m: np.ndarray | None = None) -> None:
        self.ids = list(ids)
        self.points_override = points_xy_m
        self.plans: dict[str, FlightPlan] = {}
        self.scenario: Scenario | None = None
        self.evaluator: FleetEvaluator | None = None
        self.running: RunningSecrecy | None = None
        self.slots: dict[int, dict[str, StateSample]] = {}
        self.pending: list[tuple[str, StateSample]] = []
        self.last_slot = -1
        self.last_record: StatusRecord | None = None
        self.last_samples: dict[str, StateSample] = {}
        self.updates = 0

    def fleet_plan_id(self) -> str:
        """The fleet plan's id (the vehicle plans are "<fleet id>.<vehicle id>")."""
        return self.plans[self.ids[0]].plan_id.rsplit(".", 1)[0] if self.ids[0] in self.plans \
            else ""

    def on_plan(self, vid: str, fp: FlightPlan) -> list[StatusRecord]:
        """Take a vehicle's plan; the records of states that came before it."""
        if fp.scenario is None:
            raise MessageError("scenario_json", f"plan {fp.plan_id} has none")
        self.plans[vid] = fp
        if all(i in self.plans for i in self.ids) and len(
                {p.plan_id.rsplit(".", 1)[0] for p in self.plans.values()}) == 1:
            sc = fleet_scenario([(i, self.plans[i].scenario) for i in self.ids])
            self.scenario = sc
            self.evaluator = FleetEvaluator(sc, self.points_override)
            self.running = RunningSecrecy(self.evaluator)
            self.slots.clear()
            self.last_slot = -1
        pending, self.pending = self.pending, []
        return [r for v, st in pending for r in self.on_state(v, st)]

    def on_state(self, vid: str, s: StateSample) -> list[StatusRecord]:
        """The fleet's record once all K vehicles reported slot s.slot of the current plans
        (a state of a plan not yet received waits for it)."""
        if s.holding or not s.plan_id or vid not in self.ids:
            return []
        if self.running is None or self.plans[vid].plan_id != s.plan_id:
            if len(self.pending) >= MonitorCore.MAX_PENDING:
                raise MessageError("plan_id", f"{s.plan_id!r} is no known plan, and "
                                   f"{MonitorCore.MAX_PENDING} states already wait for theirs")
            self.pending.append((vid, s))
            return []
        if s.slot <= self.last_slot:
            return []
        self.last_samples[vid] = s
        have = self.slots.setdefault(s.slot, {})
        have[vid] = s
        if len(have) < len(self.ids):
            return []
        for k in [k for k in self.slots if k <= s.slot]:
            del self.slots[k]
        self.last_slot = s.slot
        return [self._record([have[i] for i in self.ids])]

    def _record(self, states: list[StateSample]) -> StatusRecord:
        assert self.running is not None and self.evaluator is not None
        q = np.array([st.xy_m for st in states])
        pu = np.array([st.jam_power_w for st in states])
        fig, avg = self.running.add(q, states[0].source_power_w, pu)
        self.updates += 1
        sc, first = self.evaluator.sc, states[0]
        cand = [[float(c[0]), float(c[1]), 0.0] for c in self.evaluator.candidates_xy_m]
        rec = StatusRecord(
            slot=first.slot, t_s=first.t_s, uav_position=[float(x) for x in first.xyz_m],
            source_power_w=float(first.source_power_w), jam_power_w=float(pu.sum()),
            now=fig, avg=avg, eve_candidates=cand, plan_id=self.fleet_plan_id(),
            alpha=sc.alpha, s_min=sc.s_min, prior=prior.spec(sc),
            finished=all(st.finished for st in states), slots_averaged=self.running.n)
        self.last_record = rec
        return rec
# ---- end fleet ------------------------------------------------------------------------
