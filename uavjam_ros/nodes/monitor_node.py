"""`monitor` node: live secrecy figures of the flight (``ros2 run uavjam_ros monitor``).

The figures come from ``monitor_core.MonitorCore``, the RViz outputs from ``viz``.

For every UAV state (/uav/state, one per slot) it computes the figures of MODEL.md section 3
on the evaluation grid of the plan's scenario with ``metrics.SecrecyEvaluator``, and the
flight averages with ``metrics.RunningSecrecy`` (after the last slot they equal
``uavjam evaluate`` of the flown plan), and publishes uavjam_msgs/SecrecyStatus on
/uavjam/secrecy. For RViz: /uavjam/markers (visualization_msgs/MarkerArray: ellipse, guard
discs, Alice, Bob, Eve candidates, path, UAV) and /uavjam/secrecy_map, a
nav_msgs/OccupancyGrid heat map of this slot's secrecy rate over Eve's region.

A fleet (parameter ``vehicle_ids``, e.g. uav0,uav1): the plans and states of every vehicle's
namespace (/<id>/uavjam/plan, /<id>/uav/state); each slot's figures have the jamming of all
vehicles summed (``monitor_core.FleetMonitorCore``, MODEL.md section 8) and go to
/uavjam/secrecy (plan_id: the fleet plan's, jam_power_w: the fleet's total, uav_position: the
first vehicle's); markers per vehicle on /<id>/uavjam/markers; no heat map.

Why an OccupancyGrid and not an image: RViz's Map display places it in the `map` frame by
its own origin and resolution (no camera or image projection), cells outside the region are
-1 ("unknown", drawn transparent), and any ROS tool reads it as data. The price is a 0..100
scale: 100 means the secrecy rate equals Bob's rate in this slot (Eve learns nothing), i.e.
a cell holds round(100 * S(w) / R_b), unless ``heatmap_max_bps_hz`` fixes the scale. Under a
prior that is not uniform, cells where the prior's density is negligible are -1 too (see
``viz``). Every SecrecyStatus names the prior, alpha and s_min it was computed with (the plan's).
"""
from __future__ import annotations

import dataclasses
import time
from typing import Any

from geometry_msgs.msg import Pose, Quaternion
from nav_msgs.msg import OccupancyGrid
from rclpy.node import Node
from uavjam_msgs.msg import Plan as PlanMsg
from uavjam_msgs.msg import SecrecyStatus, UavState
from visualization_msgs.msg import MarkerArray

from ..metrics import SlotFigures
from . import convert
from .base import OK, WARN, Diagnostics, Rejects, declare_settings, watch_parameters
from .convert import Diag
from .monitor_core import (NODE_NAME, FleetMonitorCore, MonitorCore, MonitorSettings,
                           StatusRecord, monitor_specs)
from .viz import HeatGrid, build_markers

__all__ = ["NODE_NAME", "MonitorCore", "monitor_specs", "main"]
_FIGURES = tuple(f.name for f in dataclasses.fields(SlotFigures))
#: SecrecyStatus's float64 fields, and its float64[] ones (StatusRecord.to_dict's keys).
STATUS_FLOATS = ("source_power_w", "jam_power_w", "alpha", "s_min") + tuple(
    p + k for p in ("", "avg_") for k in _FIGURES if k != "secrecy_at_candidates_bps_hz")
STATUS_ARRAYS = ("secrecy_at_candidates_bps_hz", "avg_secrecy_at_candidates_bps_hz")


class MonitorNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.settings = v = declare_settings(self, MonitorSettings)
        self.core = MonitorCore()
        self._heat: HeatGrid | None = None
        self._rate_timers: dict[str, Any] = {}
        self.rejects = Rejects(self.get_logger().warning)
        watch_parameters(self, lambda: self.settings, self._apply)
        self.status_pub = self.create_publisher(SecrecyStatus, convert.SECRECY_TOPIC,
                                                convert.state_qos())
        self.markers_pub = self.create_publisher(MarkerArray, convert.MARKERS_TOPIC,
                                                 convert.latched_qos())
        self.heat_pub = self.create_publisher(OccupancyGrid, convert.HEATMAP_TOPIC,
                                              convert.latched_qos())
        self.diag = Diagnostics(self, Diag.MONITOR_TASK, "uavjam_monitor", self.rejects)
        self.fleet = None
        ids = [i.strip() for i in v.vehicle_ids.split(",") if i.strip()]
        if ids:
            self._watch_fleet(ids)
        else:
            self.create_subscription(PlanMsg, convert.PLAN_TOPIC, self._on_plan,
                                     convert.latched_qos())
            # deep reader history: a burst of states is processed whole, not overwritten
            self.create_subscription(UavState, convert.STATE_TOPIC, self._on_state,
                                     convert.state_qos(convert.BURST_DEPTH))
        self._set_timer("markers", v.markers_rate_hz, self._publish_markers)
        self._set_timer("heatmap", v.heatmap_rate_hz, self._publish_heatmap)
        self._set_timer("diag", 1.0, self._publish_diagnostics)
        self._cpu_s = 0.0
        self.get_logger().info(f"waiting for a plan on {convert.PLAN_TOPIC}")

    # ---- fleet (issue 18 item 5) -----------------------------------------------------------
    def _watch_fleet(self, ids: list[str]) -> None:
        """A fleet: every vehicle's plan and states; markers per vehicle on
        /<id>/uavjam/markers; no heat map (it is of one UAV's state)."""
        self.fleet = FleetMonitorCore(ids)
        self._fleet_markers = {}
        for vid in ids:
            self.create_subscription(PlanMsg, convert.topic_in(vid, convert.PLAN_TOPIC),
                                     lambda m, vid=vid: self._on_fleet_plan(vid, m),
                                     convert.latched_qos())
            self.create_subscription(UavState, convert.topic_in(vid, convert.STATE_TOPIC),
                                     lambda m, vid=vid: self._on_fleet_state(vid, m),
                                     convert.state_qos(convert.BURST_DEPTH))
            self._fleet_markers[vid] = self.create_publisher(
                MarkerArray, convert.topic_in(vid, convert.MARKERS_TOPIC), convert.latched_qos())

    def _on_fleet_plan(self, vid: str, msg: Any) -> None:
        topic = convert.topic_in(vid, convert.PLAN_TOPIC)
        fp = self.rejects.take(topic, convert.flight_plan_from_msg, msg)
        if fp is not None:
            records = self.fleet.on_plan(vid, fp)
            self.get_logger().info(f"{vid}: plan {fp.plan_id} ({fp.n_slots} slots)")
            for r in records:
                self._publish_status(r)
            self._publish_markers()

    def _on_fleet_state(self, vid: str, msg: Any) -> None:
        records = self.rejects.take(convert.topic_in(vid, convert.STATE_TOPIC),
                                    lambda m: self.fleet.on_state(vid, convert.state_from_msg(m)),
                                    msg)
        self._publish_records(records, msg, "fleet flight")

    def _publish_fleet_markers(self) -> None:
        f = self.fleet
        for vid, pub in self._fleet_markers.items():
            fp, s = f.plans.get(vid), f.last_samples.get(vid)
            if fp is not None:
                pub.publish(build_markers(fp.scenario, fp, None if s is None else s.xyz_m,
                                          self.get_clock().now().to_msg(),
                                          None if s is None else s.jam_power_w))
    # ---- end fleet ------------------------------------------------------------------------

    def _set_timer(self, name: str, rate_hz: float, cb: Any) -> None:
        old = self._rate_timers.pop(name, None)
        if old is not None:
            old.cancel()
            self.destroy_timer(old)
        if rate_hz > 0:
            self._rate_timers[name] = self.create_timer(1.0 / rate_hz, cb)

    def _apply(self, v: Any, names: set[str]) -> None:
        """Post-set: the checked settings take effect."""
        self.settings = v
        if "markers_rate_hz" in names:
            self._set_timer("markers", v.markers_rate_hz, self._publish_markers)
        if "heatmap_rate_hz" in names:
            self._set_timer("heatmap", v.heatmap_rate_hz, self._publish_heatmap)
        if "heatmap_resolution_m" in names:
            self._heat = None

    def _on_plan(self, msg: Any) -> None:
        fp = self.rejects.take(convert.PLAN_TOPIC, convert.flight_plan_from_msg, msg)
        if fp is None:
            return
        records = self.core.on_plan(fp)
        for e in self.core.pending_rejected:
            self.rejects.drop(convert.STATE_TOPIC, e)
        self.core.pending_rejected.clear()
        self.get_logger().info(f"plan {fp.plan_id} ({fp.objective}, {fp.n_slots} slots); "
                               f"evaluation grid of {len(self.core.evaluator.points_xy_m)} points")
        for r in records:
            self._publish_status(r)
        self._publish_markers()

    def _on_state(self, msg: Any) -> None:
        t0 = time.process_time()
        records = self.rejects.take(convert.STATE_TOPIC, self._state_records, msg)
        self._cpu_s += time.process_time() - t0
        self._publish_records(records, msg, "flight")

    def _publish_records(self, records: list[StatusRecord] | None, msg: Any, what: str) -> None:
        """Each record of a state on /uavjam/secrecy; the flight's averages in the log."""
        for r in records or ():
            self._publish_status(r, msg.header.stamp)
            if r.finished:
                self.get_logger().info(
                    f"{what} done ({r.slots_averaged} slots): average secrecy mean "
                    f"{r.avg.secrecy_mean_bps_hz:.6f}, worst {r.avg.secrecy_worst_bps_hz:.6f} "
                    f"bps/Hz; CVaR_{r.alpha:g} {r.avg.cvar_bps_hz:.6f} bps/Hz, coverage "
                    f"{100 * r.avg.coverage:.1f} % at {r.s_min:g} (prior {r.prior})")

    def _state_records(self, msg: Any) -> list[StatusRecord]:
        return self.core.on_state(convert.state_from_msg(msg))

    def _publish_status(self, r: StatusRecord, stamp: Any = None) -> None:
        m = SecrecyStatus()
        m.header = convert.header(stamp if stamp is not None else self.get_clock().now().to_msg())
        m.slot, m.t_s = int(r.slot), float(r.t_s)
        m.uav_position = convert.point(*r.uav_position)
        d = r.to_dict()
        for k in STATUS_FLOATS:
            setattr(m, k, float(d[k]))
        for k in STATUS_ARRAYS:
            setattr(m, k, d[k])
        m.eve_candidates = [convert.point(*c) for c in r.eve_candidates]
        m.plan_id, m.prior = r.plan_id, r.prior
        self.status_pub.publish(m)

    def _publish_markers(self) -> None:
        if self.fleet is not None:
            return self._publish_fleet_markers()
        if self.core.scenario is None:
            return
        s = self.core.last_sample
        self.markers_pub.publish(build_markers(
            self.core.scenario, self.core.latest_plan, None if s is None else s.xyz_m,
            self.get_clock().now().to_msg(), None if s is None else s.jam_power_w))

    def _publish_heatmap(self) -> None:
        if self.fleet is not None:
            return
        s = self.core.last_sample
        if self.core.scenario is None or s is None:
            return
        res = self.settings.heatmap_resolution_m
        if self._heat is None or self._heat.key != HeatGrid.key_for(self.core.scenario, res):
            self._heat = HeatGrid.of(self.core.scenario, res)
        data, scale = self._heat.values(s, self.settings.heatmap_max_bps_hz)
        g = OccupancyGrid()
        g.header = convert.header(self.get_clock().now().to_msg())
        g.info.map_load_time = g.header.stamp
        g.info.resolution = float(self._heat.resolution_m)
        g.info.width, g.info.height = self._heat.width, self._heat.height
        g.info.origin = Pose(position=convert.point(*self._heat.origin_xy_m, 0.0),
                             orientation=Quaternion(w=1.0))
        g.data = data.tolist()
        self.heat_pub.publish(g)

    def _publish_diagnostics(self) -> None:
        if self.fleet is not None:
            r = self.fleet.last_record
            self.diag.publish(OK, "ok" if r else "no fleet state yet",
                              {Diag.UPDATES: self.fleet.updates, "vehicles": len(self.fleet.ids),
                               **({"plan_id": r.plan_id, "slot": r.slot,
                                   "avg_secrecy_mean_bps_hz": f"{r.avg.secrecy_mean_bps_hz:.6g}"}
                                  if r else {})})
            return
        c, r = self.core, self.core.last_record
        kv = {Diag.UPDATES: c.updates,
              "cpu_per_update_ms": f"{1000 * self._cpu_s / max(c.updates, 1):.3f}",
              "pending_states": len(c.pending), Diag.FILLED: c.filled}
        if c.evaluator is not None:
            kv["evaluation_points"] = len(c.evaluator.points_xy_m)
        if r is not None:
            kv.update(plan_id=r.plan_id, slot=r.slot,
                      avg_secrecy_mean_bps_hz=f"{r.avg.secrecy_mean_bps_hz:.6g}",
                      avg_secrecy_worst_bps_hz=f"{r.avg.secrecy_worst_bps_hz:.6g}",
                      avg_cvar_bps_hz=f"{r.avg.cvar_bps_hz:.6g}",
                      avg_coverage=f"{r.avg.coverage:.6g}", prior=r.prior)
        level = OK if c.filled == 0 else WARN
        msg = ("no plan yet" if c.scenario is None else
               "ok" if level == OK else f"{c.filled} slots missed and taken from the plan")
        self.diag.publish(level, msg, kv)



def main(args: list[str] | None = None) -> int:
    from .runner import run_node

    return run_node(MonitorNode, NODE_NAME, args, threads=1)


if __name__ == "__main__":
    raise SystemExit(main())
