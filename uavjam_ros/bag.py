"""Recorded flights: a run recorded to a rosbag2 (MCAP), and the flown secrecy from any bag.

Recording (`uavjam demo --bag DIR`) subscribes to every topic of the run as it appears, with
the QoS its publishers offer (as `ros2 bag record` adapts it), takes the serialized CDR bytes
as they arrive (no decoding) and writes them with the pure-Python ``rosbags`` library.

Reading (`uavjam evaluate --bag DIR`) takes any rosbag2, ours or one that `ros2 bag record`
or another tool wrote (a folder with metadata.yaml, or a bare .mcap / .db3 file), decodes it
with the message definitions stored in the bag, and replays the plan messages and the UAV
states through the monitor's own code (``MonitorCore``), so the result is what the monitor
would have computed. Without /uav/state, the UAV poses (/uav/pose) stand in for it: the
flown position of slot n is the pose nearest the plan's q[n], searched forward in time.

Messages are picked by type, not topic name (uavjam_msgs/msg/Plan, uavjam_msgs/msg/UavState,
geometry_msgs/msg/PoseStamped), so namespaced stacks read the same.
"""
from __future__ import annotations

import importlib
import os
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from .errors import BagError, PlanFileError
from .flown import MonitorCore, StateSample, flight_plan_from_msg, state_from_msg

PLAN_TYPE = "uavjam_msgs/msg/Plan"
STATE_TYPE = "uavjam_msgs/msg/UavState"
POSE_TYPE = "geometry_msgs/msg/PoseStamped"
#: rosbag2 storage format version written (9: Jazzy and later).
BAG_VERSION = 9


# ---- types -----------------------------------------------------------------------------------
def typestore(distro: str | None = None) -> Any:
    """rosbags typestore of the ROS distribution (UAVJAM_ROS_DISTRO, default kilted), plus
    uavjam_msgs from the .msg files this package ships (msg_defs/): no ROS environment
    needed."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    distro = (distro or os.environ.get("UAVJAM_ROS_DISTRO") or "kilted").lower()
    stores = {"jazzy": Stores.ROS2_JAZZY, "kilted": Stores.ROS2_KILTED}
    if distro not in stores:
        raise BagError(f"UAVJAM_ROS_DISTRO: expected one of {', '.join(stores)}, got {distro!r}")
    ts = get_typestore(stores[distro])
    types: dict[str, Any] = {}
    for f in sorted(_uavjam_msg_dir().glob("*.msg")):
        types.update(get_types_from_msg(f.read_text(), f"uavjam_msgs/msg/{f.stem}"))
    ts.register(types)
    return ts


#: The uavjam_msgs definitions shipped with the source (msg_defs/uavjam_msgs/msg).
MSG_DEFS_DIR = Path(__file__).resolve().parent.parent / "msg_defs" / "uavjam_msgs" / "msg"


def _uavjam_msg_dir() -> Path:
    """msg_defs/ of the source, else an installed uavjam_msgs' share folder."""
    if any(MSG_DEFS_DIR.glob("*.msg")):
        return MSG_DEFS_DIR
    try:
        from ament_index_python.packages import (PackageNotFoundError,
                                                 get_package_share_directory)
    except ImportError:  # neither the source's msg_defs/ nor a ROS environment
        raise BagError(f"no uavjam_msgs definitions: {MSG_DEFS_DIR} is missing") from None
    try:
        d = Path(get_package_share_directory("uavjam_msgs")) / "msg"
    except PackageNotFoundError:
        raise BagError(f"no uavjam_msgs definitions: neither {MSG_DEFS_DIR} nor "
                       "share/uavjam_msgs on AMENT_PREFIX_PATH") from None
    if not any(d.glob("*.msg")):
        raise BagError(f"no .msg files in {d}")
    return d


def _check_definitions(reader: Any, ours: Any, type_names: tuple[str, ...], p: Path) -> None:
    """BagError when a bag's stored definition of one of our types (or of a topic's type)
    is not ours: a foreign uavjam_msgs/msg/Plan would decode into something else. A field
    ours has and the bag lacks is allowed (bags recorded before it existed); one that has
    another type is not."""
    for c in reader.connections:
        if c.msgtype not in type_names:
            continue
        if c.msgtype not in ours.fielddefs:
            continue
        try:
            theirs = dict(reader.typestore.fielddefs[c.msgtype][1])
        except KeyError:
            raise BagError(f"--bag: {p}: topic {c.topic}: no definition of {c.msgtype}") from None
        mine = dict(ours.fielddefs[c.msgtype][1])
        for name, typ in theirs.items():
            if name not in mine:
                raise BagError(f"--bag: {p}: topic {c.topic}: {c.msgtype} is not this suite's "
                               f"definition (it has a field {name!r} that ours has not)")
            if repr(typ) != repr(mine[name]):
                raise BagError(f"--bag: {p}: topic {c.topic}: {c.msgtype} is not this suite's "
                               f"definition (field {name!r} has another type)")


def _msg_class(type_name: str) -> Any:
    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def _bag_qos(profile: Any) -> Any:
    """rclpy QoSProfile -> rosbags Qos (the enums share their values)."""
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability, QosTime)

    def dur(d: Any) -> Any:
        return QosTime(*divmod(int(d.nanoseconds), 1_000_000_000))

    return Qos(QosHistory(int(profile.history)), int(profile.depth),
               QosReliability(int(profile.reliability)), QosDurability(int(profile.durability)),
               dur(profile.deadline), dur(profile.lifespan),
               QosLiveliness(int(profile.liveliness)), dur(profile.liveliness_lease_duration),
               bool(profile.avoid_ros_namespace_conventions))


# ---- recording -------------------------------------------------------------------------------
def check_new_bag(path: str | Path) -> Path:
    """The bag folder to create; BagError if it exists (a bag is never overwritten)."""
    p = Path(path).expanduser().resolve()
    if p.exists():
        raise BagError(f"--bag: {p} exists already (rosbag2 never overwrites a bag)")
    if not p.parent.is_dir():
        raise BagError(f"--bag: folder {p.parent} does not exist")
    try:  # a folder that cannot be created in is refused now, not once the nodes run
        os.rmdir(tempfile.mkdtemp(prefix=".uavjam-probe.", dir=p.parent))
    except OSError as e:
        raise BagError(f"--bag: cannot write to {p.parent}: {e.strerror or e}") from None
    return p


class BagRecorder:
    """Records every topic seen by ``node`` to a new rosbag2 (MCAP) at ``path``.

    Topics are discovered every ``discover_period_s`` on the node's own executor (the demo
    passes its Probe's node); the subscriptions take raw bytes, so nothing is decoded.
    """

    def __init__(self, node: Any, path: str | Path, discover_period_s: float = 0.1,
                 depth: int = 10000) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        self.path = check_new_bag(path)
        self.node = node
        self.depth = depth
        self.types = typestore()
        self.lock = threading.Lock()
        self.writer = Writer(self.path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self.skipped: dict[str, str] = {}
        self.closed = False
        self._subs: list[Any] = []
        self.discover()
        self._timer = node.create_timer(discover_period_s, self.discover)

    def _qos(self, infos: list[Any]) -> Any:
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
        latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.depth,
                          reliability=(ReliabilityPolicy.RELIABLE if reliable
                                       else ReliabilityPolicy.BEST_EFFORT),
                          durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                      else DurabilityPolicy.VOLATILE))

    def discover(self) -> None:
        """Subscribe to every topic with a publisher that is not recorded yet."""
        with self.lock:
            if self.closed:
                return
            for topic, type_names in self.node.get_topic_names_and_types():
                if topic in self.connections or topic in self.skipped:
                    continue
                infos = self.node.get_publishers_info_by_topic(topic)
                if not infos:
                    continue  # only subscribers so far
                type_name = type_names[0]
                if type_name not in self.types.fielddefs:
                    self.skipped[topic] = f"type {type_name} unknown to the typestore"
                    continue
                try:
                    cls = _msg_class(type_name)
                except (ImportError, AttributeError, ValueError):
                    self.skipped[topic] = f"type {type_name} not importable"
                    continue
                self.connections[topic] = self.writer.add_connection(
                    topic, type_name, typestore=self.types,
                    offered_qos_profiles=[_bag_qos(i.qos_profile) for i in infos])
                self.counts[topic] = 0
                self._subs.append(self.node.create_subscription(
                    cls, topic, lambda data, t=topic: self._write(t, data), self._qos(infos),
                    raw=True))

    def subscription(self, topic: str) -> Any | None:
        """The recorder's subscription to `topic` (None before the topic is discovered)."""
        with self.lock:
            return next((s for s in self._subs if s.topic_name == topic), None)

    def _write(self, topic: str, data: bytes) -> None:
        with self.lock:
            if self.closed:
                return
            self.writer.write(self.connections[topic], time.time_ns(), data)
            self.counts[topic] += 1

    def close(self) -> dict[str, int]:
        """Stop recording and finish the bag (metadata.yaml); message count per topic."""
        with self.lock:
            if not self.closed:
                self.closed = True
                self._timer.cancel()
                self.writer.close()
        return dict(self.counts)


# ---- reading ---------------------------------------------------------------------------------
def _bag_path(path: str | Path) -> Path:
    p = Path(path).expanduser()
    if not p.exists():
        raise BagError(f"--bag: {p} not found")
    if p.is_dir() and not (p / "metadata.yaml").exists():
        files = sorted(p.glob("*.mcap")) + sorted(p.glob("*.db3"))
        if len(files) != 1:
            raise BagError(f"--bag: {p} has no metadata.yaml and not exactly one .mcap/.db3 file")
        p = files[0]
    return p


def read_messages(path: str | Path, type_names: tuple[str, ...]
                  ) -> list[tuple[str, int, str, Any]]:
    """(type, log time ns, topic, decoded message) of the given types, in log-time order."""
    from rosbags.highlevel import AnyReader, AnyReaderError

    p = _bag_path(path)
    ours = typestore()  # for bags without stored definitions, and to check stored ones
    try:
        with AnyReader([p], default_typestore=ours) as reader:
            _check_definitions(reader, ours, type_names, p)
            conns = [c for c in reader.connections if c.msgtype in type_names]
            out = [(c.msgtype, t, c.topic, reader.deserialize(raw, c.msgtype))
                   for c, t, raw in reader.messages(connections=conns)]
    except BagError:
        raise
    except (AnyReaderError, OSError, KeyError, ValueError, TypeError, IndexError,
            AttributeError) as e:  # a corrupt record or one that does not fit its definition
        raise BagError(f"--bag: cannot read {p}: {' '.join(str(e).split())[:300]}") from None
    out.sort(key=lambda m: m[1])
    return out


def evaluate_bag(path: str | Path) -> dict[str, Any]:
    """The flown secrecy of a recorded flight, as the monitor computes it (flight averages
    over Eve's region after the last state), from the plan messages and /uav/state, or the
    poses when the bag has no states."""
    msgs = read_messages(path, (PLAN_TYPE, STATE_TYPE, POSE_TYPE))
    plans = [m for m in msgs if m[0] == PLAN_TYPE]
    if not plans:
        raise BagError(f"--bag: {path}: no {PLAN_TYPE} message")
    states = [m for m in msgs if m[0] == STATE_TYPE]
    core = MonitorCore()
    try:
        if states:
            source = "state"
            for kind, _, _, msg in msgs:
                if kind == PLAN_TYPE:
                    core.on_plan(flight_plan_from_msg(msg))
                elif kind == STATE_TYPE:
                    core.on_state(state_from_msg(msg))
        else:
            source = "pose"
            poses = [(t, _xyz(m.pose.position)) for kind, t, _, m in msgs if kind == POSE_TYPE]
            fp = flight_plan_from_msg(plans[-1][3])
            if fp.first_flight_slot != 0:
                raise BagError(f"--bag: {path}: without {STATE_TYPE} only a plan flown from "
                               "slot 0 "
                               "can be evaluated from poses")
            core.on_plan(fp)
            # all poses: a recorder may get the latched plan after the flight began
            for s in states_from_poses(fp, [xyz for _, xyz in poses]):
                core.on_state(s)
    except (PlanFileError, ValueError, TypeError, AttributeError) as e:
        if isinstance(e, BagError):
            raise
        raise BagError(f"--bag: {path}: {' '.join(str(e).split())}") from None
    r = core.last_record
    if r is None:
        raise BagError(f"--bag: {path}: no UAV state of a recorded plan")
    fp = core.plans[r.plan_id]
    return {
        "bag": str(path), "source": source, "plan_id": r.plan_id, "objective": fp.objective,
        "plans": len(plans), "slots_flown": int(r.slots_averaged), "last_slot": int(r.slot),
        "finished": bool(r.finished), "filled_from_plan": int(r.filled_from_plan),
        "expected_bps_hz": float(r.avg.secrecy_mean_bps_hz),
        "worst_bps_hz": float(r.avg.secrecy_worst_bps_hz),
        "cvar_bps_hz": float(r.avg.cvar_bps_hz), "coverage": float(r.avg.coverage),
        "alpha": r.alpha, "s_min": r.s_min, "prior": r.prior,
        "bob_rate_mean_bps_hz": float(r.avg.bob_rate_bps_hz),
        "at_candidates": [{"eve_m": c[:2], "secrecy_bps_hz": float(s)} for c, s in
                          zip(r.eve_candidates, r.avg.secrecy_at_candidates_bps_hz)],
        "plan_expected_bps_hz": float(fp.expected_bps_hz),
        "plan_worst_bps_hz": float(fp.worst_bps_hz),
    }


def _xyz(p: Any) -> np.ndarray:
    return np.array([p.x, p.y, p.z], float)


def states_from_poses(fp: Any, poses_xyz: list[np.ndarray]) -> list[Any]:
    """UAV states of a plan's slots from a pose track: slot n's position is the pose nearest
    q[n] at or after slot n-1's (a forward search that stops once the track moves away),
    with the plan's powers. Slots the track does not reach are left out."""
    if not poses_xyz:
        return []
    track = np.asarray(poses_xyz, float)
    out = []
    i = 0
    for n in range(fp.n_slots):
        q = fp.waypoints_xyz_m[n]
        d = np.linalg.norm(track[i:, :2] - q[:2], axis=1)
        # first local minimum along the track from i (ties: the earliest pose)
        j = 0
        while j + 1 < len(d) and d[j + 1] <= d[j]:
            j += 1
        i += j
        out.append(StateSample(n, (n + 1) * fp.slot_s, track[i].copy(),
                               float(fp.source_power_w[n]),
                               float(fp.jam_power_w[n]), fp.plan_id, n == fp.n_slots - 1, False))
    return out
