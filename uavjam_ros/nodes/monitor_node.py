"""`monitor` node: live secrecy figures of the flight (``ros2 run uavjam_ros monitor``).

For every UAV state (/uav/state, one per slot) it computes the figures of MODEL.md section 3
on the evaluation grid of the plan's scenario with ``metrics.SecrecyEvaluator``, and the
flight averages with ``metrics.RunningSecrecy`` (after the last slot they equal
``uavjam evaluate`` of the flown plan), and publishes uavjam_msgs/SecrecyStatus on
/uavjam/secrecy. For RViz: /uavjam/markers (visualization_msgs/MarkerArray: ellipse, guard
discs, Alice, Bob, Eve candidates, path, UAV) and /uavjam/secrecy_map, a
nav_msgs/OccupancyGrid heat map of this slot's secrecy rate over Eve's region.

Why an OccupancyGrid and not an image: RViz's Map display places it in the `map` frame by
its own origin and resolution (no camera or image projection), cells outside the region are
-1 ("unknown", drawn transparent), and any ROS tool reads it as data. The price is a 0..100
scale: 100 means the secrecy rate equals Bob's rate in this slot (Eve learns nothing), i.e.
a cell holds round(100 * S(w) / R_b), unless ``heatmap_max_bps_hz`` fixes the scale.
"""
from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ..metrics import RunningSecrecy, SecrecyEvaluator
from ..region import RegionGeometry
from ..scenario import Scenario
from . import convert
from .convert import FlightPlan
from .params import ParamSpec, by_name, check_value, declare_all, plain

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


@dataclass
class StateSample:
    """One /uav/state message, as plain numbers."""

    slot: int
    t_s: float
    xyz_m: np.ndarray
    source_power_w: float
    jam_power_w: float
    plan_id: str
    finished: bool = False
    holding: bool = False


@dataclass
class StatusRecord:
    """Every field of SecrecyStatus (and what the demo logs)."""

    slot: int
    t_s: float
    uav_position: list[float]
    source_power_w: float
    jam_power_w: float
    bob_rate_bps_hz: float
    eve_rate_worst_bps_hz: float
    eve_rate_mean_bps_hz: float
    secrecy_worst_bps_hz: float
    secrecy_mean_bps_hz: float
    positive_share: float
    avg_bob_rate_bps_hz: float
    avg_eve_rate_worst_bps_hz: float
    avg_eve_rate_mean_bps_hz: float
    avg_secrecy_worst_bps_hz: float
    avg_secrecy_mean_bps_hz: float
    eve_candidates: list[list[float]]
    secrecy_at_candidates_bps_hz: list[float]
    avg_secrecy_at_candidates_bps_hz: list[float]
    plan_id: str
    finished: bool = False
    slots_averaged: int = 0
    filled_from_plan: int = 0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def physics_key(sc: Scenario) -> str:
    d = sc.to_dict()
    return json.dumps({k: d[k] for k in PHYSICS_KEYS}, sort_keys=True)


class MonitorCore:
    """Per-slot and flight-average secrecy for a stream of UAV states."""

    MAX_PENDING = 100_000

    def __init__(self, points_xy_m: np.ndarray | None = None) -> None:
        self.points_override = points_xy_m
        self.plans: dict[str, FlightPlan] = {}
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
            raise ValueError(f"plan {fp.plan_id} has no scenario_json")
        self.plans[fp.plan_id] = fp
        self.latest_plan = fp
        key = physics_key(fp.scenario)
        if key != self._key:
            self.scenario = fp.scenario
            self.evaluator = SecrecyEvaluator(fp.scenario, self.points_override)
            self.running = RunningSecrecy(self.evaluator)
            self._key = key
            self.flight_ids.clear()
            self.last_slot = -1
        pending, self.pending = self.pending, []
        out: list[StatusRecord] = []
        for s in pending:
            out += self.on_state(s)
        return out

    # ---- states ---------------------------------------------------------------------------
    def _new_flight(self, s: StateSample) -> bool:
        if self.last_slot < 0 or s.slot < self.last_slot:
            return True
        fp = self.plans[s.plan_id]
        return s.plan_id not in self.flight_ids and fp.parent_plan_id not in self.flight_ids

    def on_state(self, s: StateSample) -> list[StatusRecord]:
        """Records for a state (none for holding/duplicate states, or before its plan)."""
        if s.holding or not s.plan_id:
            return []
        if s.plan_id not in self.plans or self.running is None:
            if len(self.pending) < self.MAX_PENDING:
                self.pending.append(s)
            return []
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
        for k in range(self.last_slot + 1, s.slot):
            j = k - fp.first_flight_slot
            if 0 <= j < fp.n_slots:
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
        rec = StatusRecord(
            slot=s.slot, t_s=s.t_s, uav_position=[float(x) for x in s.xyz_m],
            source_power_w=float(s.source_power_w), jam_power_w=float(s.jam_power_w),
            bob_rate_bps_hz=fig.bob_rate_bps_hz, eve_rate_worst_bps_hz=fig.eve_rate_worst_bps_hz,
            eve_rate_mean_bps_hz=fig.eve_rate_mean_bps_hz,
            secrecy_worst_bps_hz=fig.secrecy_worst_bps_hz,
            secrecy_mean_bps_hz=fig.secrecy_mean_bps_hz, positive_share=fig.positive_share,
            avg_bob_rate_bps_hz=avg.bob_rate_bps_hz,
            avg_eve_rate_worst_bps_hz=avg.eve_rate_worst_bps_hz,
            avg_eve_rate_mean_bps_hz=avg.eve_rate_mean_bps_hz,
            avg_secrecy_worst_bps_hz=avg.secrecy_worst_bps_hz,
            avg_secrecy_mean_bps_hz=avg.secrecy_mean_bps_hz,
            eve_candidates=cand,
            secrecy_at_candidates_bps_hz=[float(x) for x in fig.secrecy_at_candidates_bps_hz],
            avg_secrecy_at_candidates_bps_hz=[float(x) for x in avg.secrecy_at_candidates_bps_hz],
            plan_id=s.plan_id, finished=s.finished, slots_averaged=self.running.n,
            filled_from_plan=self.filled)
        self.last_record, self.last_sample = rec, s
        return rec

    # ---- heat map -------------------------------------------------------------------------
    def heat_grid(self, resolution_m: float) -> "HeatGrid | None":
        if self.scenario is None:
            return None
        return HeatGrid.of(self.scenario, resolution_m)


@dataclass
class HeatGrid:
    """An axis-aligned cell grid over Eve's region, and an evaluator for its cells."""

    origin_xy_m: np.ndarray
    resolution_m: float
    width: int
    height: int
    inside: np.ndarray               # (height*width,) bool, row-major from the origin
    evaluator: SecrecyEvaluator
    key: tuple = field(default=())

    @classmethod
    def of(cls, sc: Scenario, resolution_m: float) -> "HeatGrid":
        geo = RegionGeometry.of(sc)
        outline = geo.ellipse_outline(721)
        lo = np.floor(outline.min(axis=0) / resolution_m) * resolution_m
        hi = np.ceil(outline.max(axis=0) / resolution_m) * resolution_m
        w = max(1, int(round((hi[0] - lo[0]) / resolution_m)))
        h = max(1, int(round((hi[1] - lo[1]) / resolution_m)))
        xs = lo[0] + (np.arange(w) + 0.5) * resolution_m
        ys = lo[1] + (np.arange(h) + 0.5) * resolution_m
        gx, gy = np.meshgrid(xs, ys, indexing="xy")
        cells = np.column_stack([gx.ravel(), gy.ravel()])
        inside = geo.contains(cells)
        ev = SecrecyEvaluator(sc, cells[inside])
        return cls(lo, float(resolution_m), w, h, inside, ev, (physics_key(sc), resolution_m))

    def values(self, s: StateSample, max_bps_hz: float = 0.0) -> tuple[np.ndarray, float]:
        """int8 cells: round(100 * S / scale) inside the region, -1 outside; and the scale."""
        fig, sec = self.evaluator.slot(s.xyz_m[:2], s.source_power_w, s.jam_power_w)
        scale = max_bps_hz if max_bps_hz > 0 else fig.bob_rate_bps_hz
        data = np.full(self.width * self.height, -1, np.int8)
        if scale > 0:
            data[self.inside] = np.clip(np.rint(100.0 * sec / scale), 0, 100).astype(np.int8)
        else:
            data[self.inside] = 0
        return data, float(scale)


# ---- RViz markers ----------------------------------------------------------------------------
def build_markers(sc: Scenario, plan: FlightPlan | None, uav_xyz: np.ndarray | None,
                  stamp: Any = None, jam_power_w: float | None = None) -> Any:
    """MarkerArray: ellipse, guard discs, Alice, Bob, Eve candidates, path, UAV."""
    from geometry_msgs.msg import Pose, Quaternion, Vector3
    from std_msgs.msg import ColorRGBA
    from visualization_msgs.msg import Marker, MarkerArray

    def mk(ns: str, mid: int, mtype: int, rgba: tuple, scale: tuple, xyz=(0.0, 0.0, 0.0)) -> Marker:
        m = Marker()
        m.header = convert.header(stamp)
        m.ns, m.id, m.type, m.action = ns, mid, mtype, Marker.ADD
        m.pose = Pose(position=convert.point(*xyz), orientation=Quaternion(w=1.0))
        m.scale = Vector3(x=float(scale[0]), y=float(scale[1]), z=float(scale[2]))
        m.color = ColorRGBA(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))
        return m

    def text(ns: str, mid: int, label: str, xyz) -> Marker:
        t = mk(ns, mid, Marker.TEXT_VIEW_FACING, (1, 1, 1, 1), (0, 0, 12.0),
               (xyz[0], xyz[1], xyz[2] + 15.0))
        t.text = label
        return t

    geo = RegionGeometry.of(sc)
    out = MarkerArray()
    ell = mk("ellipse", 0, Marker.LINE_STRIP, (0.2, 0.6, 1.0, 1.0), (2.0, 0, 0))
    ell.points = [convert.point(x, y, 0.0) for x, y in geo.ellipse_outline(181)]
    out.markers.append(ell)
    for i, (c, r) in enumerate(((sc.alice_m, sc.guard_alice_m), (sc.bob_m, sc.guard_bob_m))):
        if r > 0:
            out.markers.append(mk("guard_discs", i, Marker.CYLINDER, (1.0, 0.5, 0.0, 0.25),
                                  (2 * r, 2 * r, 0.5), (c[0], c[1], 0.0)))
    for i, (name, c, col) in enumerate((("Alice", sc.alice_m, (0.1, 0.9, 0.1, 1.0)),
                                        ("Bob", sc.bob_m, (0.1, 0.4, 1.0, 1.0)))):
        out.markers.append(mk(name.lower(), 0, Marker.SPHERE, col, (12, 12, 12), c))
        out.markers.append(text(name.lower(), 1, name, c))
    eve = mk("eve_candidates", 0, Marker.SPHERE_LIST, (1.0, 0.1, 0.1, 1.0), (10, 10, 10))
    eve.points = [convert.point(e[0], e[1], 0.0) for e in sc.eve_candidates_m]
    out.markers.append(eve)
    for i, e in enumerate(sc.eve_candidates_m):
        out.markers.append(text("eve_candidates", i + 1, f"Eve {i + 1}", e))
    if plan is not None:
        path = mk("path", 0, Marker.LINE_STRIP, (1.0, 1.0, 0.0, 1.0), (1.5, 0, 0))
        path.points = [convert.point(*p) for p in np.vstack([plan.start_xyz_m[None], plan.waypoints_xyz_m])]
        out.markers.append(path)
    if uav_xyz is not None:
        out.markers.append(mk("uav", 0, Marker.SPHERE, (1.0, 0.0, 1.0, 1.0), (10, 10, 4), uav_xyz))
        label = "UAV" if jam_power_w is None else f"UAV {1000 * jam_power_w:.1f} mW"
        out.markers.append(text("uav", 1, label, uav_xyz))
    return out


# ======================================================================================
def _make_node_class() -> type:
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import Pose, Quaternion
    from nav_msgs.msg import OccupancyGrid
    from rcl_interfaces.msg import SetParametersResult
    from rclpy.node import Node
    from uavjam_msgs.msg import Plan as PlanMsg
    from uavjam_msgs.msg import SecrecyStatus, UavState
    from visualization_msgs.msg import MarkerArray

    class MonitorNode(Node):
        def __init__(self, **kwargs: Any) -> None:
            super().__init__(NODE_NAME, **kwargs)
            self.specs = monitor_specs()
            self.spec_by_name = by_name(self.specs)
            declare_all(self, self.specs)
            self.core = MonitorCore()
            self._heat: HeatGrid | None = None
            self._rate_timers: dict[str, Any] = {}
            self.add_on_set_parameters_callback(self._on_set_parameters)
            self.status_pub = self.create_publisher(SecrecyStatus, convert.SECRECY_TOPIC,
                                                    convert.state_qos())
            self.markers_pub = self.create_publisher(MarkerArray, convert.MARKERS_TOPIC,
                                                     convert.latched_qos())
            self.heat_pub = self.create_publisher(OccupancyGrid, convert.HEATMAP_TOPIC,
                                                  convert.latched_qos())
            self.diag_pub = self.create_publisher(DiagnosticArray, convert.DIAGNOSTICS_TOPIC, 10)
            self.create_subscription(PlanMsg, convert.PLAN_TOPIC, self._on_plan, convert.latched_qos())
            self.create_subscription(UavState, convert.STATE_TOPIC, self._on_state, convert.state_qos())
            self._set_timer("markers", float(self.get_parameter("markers_rate_hz").value),
                            self._publish_markers)
            self._set_timer("heatmap", float(self.get_parameter("heatmap_rate_hz").value),
                            self._publish_heatmap)
            self._set_timer("diag", 1.0, self._publish_diagnostics)
            self._cpu_s = 0.0
            self.get_logger().info(f"waiting for a plan on {convert.PLAN_TOPIC}")

        def _set_timer(self, name: str, rate_hz: float, cb: Any) -> None:
            old = self._rate_timers.pop(name, None)
            if old is not None:
                old.cancel()
                self.destroy_timer(old)
            if rate_hz > 0:
                self._rate_timers[name] = self.create_timer(1.0 / rate_hz, cb)

        def _on_set_parameters(self, params: list[Any]) -> Any:
            for p in params:
                spec = self.spec_by_name.get(p.name)
                why = check_value(spec, plain(p.value)) if spec is not None else None
                if why:
                    return SetParametersResult(successful=False, reason=why)
            for p in params:
                if p.name == "markers_rate_hz":
                    self._set_timer("markers", float(p.value), self._publish_markers)
                elif p.name == "heatmap_rate_hz":
                    self._set_timer("heatmap", float(p.value), self._publish_heatmap)
                elif p.name == "heatmap_resolution_m":
                    self._heat = None
            return SetParametersResult(successful=True, reason="")

        def _on_plan(self, msg: Any) -> None:
            try:
                fp = convert.flight_plan_from_msg(msg)
                records = self.core.on_plan(fp)
            except ValueError as e:
                self.get_logger().error(f"plan ignored: {e}")
                return
            self.get_logger().info(f"plan {fp.plan_id} ({fp.objective}, {fp.n_slots} slots); "
                                   f"evaluation grid of {len(self.core.evaluator.points_xy_m)} points")
            for r in records:
                self._publish_status(r)
            self._publish_markers()

        def _on_state(self, msg: Any) -> None:
            s = StateSample(int(msg.slot), float(msg.t_s),
                            np.array([msg.position.x, msg.position.y, msg.position.z]),
                            float(msg.source_power_w), float(msg.jam_power_w), msg.plan_id,
                            bool(msg.finished), bool(msg.holding))
            t0 = time.process_time()
            records = self.core.on_state(s)
            self._cpu_s += time.process_time() - t0
            for r in records:
                self._publish_status(r, msg.header.stamp)
                if r.finished:
                    self.get_logger().info(
                        f"flight done ({r.slots_averaged} slots): average secrecy mean "
                        f"{r.avg_secrecy_mean_bps_hz:.6f}, worst {r.avg_secrecy_worst_bps_hz:.6f} bps/Hz")

        def _publish_status(self, r: StatusRecord, stamp: Any = None) -> None:
            m = SecrecyStatus()
            m.header = convert.header(stamp if stamp is not None else self.get_clock().now().to_msg())
            m.slot, m.t_s = int(r.slot), float(r.t_s)
            m.uav_position = convert.point(*r.uav_position)
            for k in ("source_power_w", "jam_power_w", "bob_rate_bps_hz", "eve_rate_worst_bps_hz",
                      "eve_rate_mean_bps_hz", "secrecy_worst_bps_hz", "secrecy_mean_bps_hz",
                      "positive_share", "avg_bob_rate_bps_hz", "avg_eve_rate_worst_bps_hz",
                      "avg_eve_rate_mean_bps_hz", "avg_secrecy_worst_bps_hz",
                      "avg_secrecy_mean_bps_hz"):
                setattr(m, k, float(getattr(r, k)))
            m.eve_candidates = [convert.point(*c) for c in r.eve_candidates]
            m.secrecy_at_candidates_bps_hz = r.secrecy_at_candidates_bps_hz
            m.avg_secrecy_at_candidates_bps_hz = r.avg_secrecy_at_candidates_bps_hz
            m.plan_id = r.plan_id
            self.status_pub.publish(m)

        def _publish_markers(self) -> None:
            if self.core.scenario is None:
                return
            s = self.core.last_sample
            self.markers_pub.publish(build_markers(
                self.core.scenario, self.core.latest_plan, None if s is None else s.xyz_m,
                self.get_clock().now().to_msg(), None if s is None else s.jam_power_w))

        def _publish_heatmap(self) -> None:
            s = self.core.last_sample
            if self.core.scenario is None or s is None:
                return
            res = float(self.get_parameter("heatmap_resolution_m").value)
            if self._heat is None or self._heat.key != (physics_key(self.core.scenario), res):
                self._heat = HeatGrid.of(self.core.scenario, res)
            data, scale = self._heat.values(s, float(self.get_parameter("heatmap_max_bps_hz").value))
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
            r = self.core.last_record
            kv = {"updates": str(self.core.updates),
                  "cpu_per_update_ms": f"{1000 * self._cpu_s / max(self.core.updates, 1):.3f}",
                  "pending_states": str(len(self.core.pending)),
                  "slots_filled_from_plan": str(self.core.filled)}
            if self.core.evaluator is not None:
                kv["evaluation_points"] = str(len(self.core.evaluator.points_xy_m))
            if r is not None:
                kv.update(plan_id=r.plan_id, slot=str(r.slot),
                          avg_secrecy_mean_bps_hz=f"{r.avg_secrecy_mean_bps_hz:.6g}",
                          avg_secrecy_worst_bps_hz=f"{r.avg_secrecy_worst_bps_hz:.6g}")
            level = 0 if self.core.filled == 0 else 1
            msg = ("no plan yet" if self.core.scenario is None else
                   "ok" if level == 0 else f"{self.core.filled} slots missed and taken from the plan")
            st = DiagnosticStatus(level=bytes([level]), name=f"uavjam: {self.get_name()}",
                                  message=msg, hardware_id="uavjam_monitor",
                                  values=[KeyValue(key=k, value=v) for k, v in kv.items()])
            arr = DiagnosticArray()
            arr.header.stamp = self.get_clock().now().to_msg()
            arr.status = [st]
            self.diag_pub.publish(arr)

    return MonitorNode


def main(args: list[str] | None = None) -> int:
    from .runner import run_node

    return run_node(_make_node_class, NODE_NAME, args, threads=1)


if __name__ == "__main__":
    raise SystemExit(main())
