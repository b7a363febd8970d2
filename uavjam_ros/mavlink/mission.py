"""Mission items from a plan: takeoff, speed, jammer power (servo PWM), waypoints, end action.

Layout (ArduPilot; PX4 drops the home item and starts at seq 0 with the takeoff)::

    0  NAV_WAYPOINT  home (frame GLOBAL, AMSL)      ArduPilot keeps home at index 0
    1  NAV_TAKEOFF   to the plan altitude, at home
    2  DO_SET_SERVO  jammer off for the transit
    3  DO_CHANGE_SPEED  transit speed (the scenario's V)
    4  NAV_WAYPOINT  q0, the plan's position at t = 0
       then per merged segment: [DO_SET_SERVO] [DO_CHANGE_SPEED] NAV_WAYPOINT q[j]
       DO_SET_SERVO  jammer off
       end action: NAV_LAND at qf | NAV_RETURN_TO_LAUNCH | NAV_LOITER_UNLIM at qf

DO commands run when the preceding NAV item completes, so the servo and speed items placed
after the waypoint that ends slot n-1 apply to the flight towards q[n], which is slot n.
Consecutive slots on one straight constant-speed segment at one power level merge into one
waypoint when every merged q[k] lies within `tolerance_m` of where the vehicle is at t_k;
the worst deviation over all slots is measured by flying the mission in an ideal kinematic
model (instant speed changes, no overshoot) and reported.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from ..errors import MissionBuildError
from . import geo
from .geo import Home
from ..planfile import Plan, plan_id_of

# MAVLink enum values (common.xml). Spelled out so that this module does not need pymavlink.
MAV_FRAME_GLOBAL = 0
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_UNLIM = 17
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_CMD_DO_SET_SERVO = 183
MAV_MISSION_TYPE_MISSION = 0
#: Speed type for DO_CHANGE_SPEED param1 (ArduPilot and PX4 agree: 1 = ground speed).
SPEED_TYPE_GROUND = 1.0

AUTOPILOTS = ("ardupilot", "px4")
END_ACTIONS = ("land", "rtl", "loiter")
NAV_COMMANDS = {MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_UNLIM, MAV_CMD_NAV_RETURN_TO_LAUNCH,
                MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF}


def f32(v: float) -> float:
    """The value a float takes once sent as a MAVLink float (IEEE single)."""
    return float(np.float32(v))


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT, field for field. Floats hold float32-representable values."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int            # latitude, degE7 (global frames)
    y: int            # longitude, degE7
    z: float          # altitude, m (relative to home in GLOBAL_RELATIVE_ALT_INT)
    mission_type: int = MAV_MISSION_TYPE_MISSION

    @classmethod
    def make(cls, seq: int, frame: int, command: int, params: tuple[float, float, float, float]
             = (0.0, 0.0, 0.0, 0.0), x: int = 0, y: int = 0, z: float = 0.0, current: int = 0,
             autocontinue: int = 1) -> "MissionItem":
        p = [f32(v) for v in params]
        return cls(int(seq), int(frame), int(command), int(current), int(autocontinue),
                   p[0], p[1], p[2], p[3], int(x), int(y), f32(z))

    @classmethod
    def from_msg(cls, m: Any) -> "MissionItem":
        """From a pymavlink MISSION_ITEM_INT (or MISSION_ITEM, whose lat/lon are float degrees)."""
        x, y = m.x, m.y
        if m.get_type() == "MISSION_ITEM":
            x, y = int(round(x * 1e7)), int(round(y * 1e7))
        return cls(int(m.seq), int(m.frame), int(m.command), int(m.current), int(m.autocontinue),
                   f32(m.param1), f32(m.param2), f32(m.param3), f32(m.param4), int(x), int(y),
                   f32(m.z), int(getattr(m, "mission_type", 0)))

    @property
    def lat_deg(self) -> float:
        return self.x / 1e7

    @property
    def lon_deg(self) -> float:
        return self.y / 1e7

    def with_seq(self, seq: int) -> "MissionItem":
        return replace(self, seq=int(seq))

    def differences(self, other: "MissionItem", ignore: tuple[str, ...] = ()) -> list[str]:
        """Fields that differ (NaN equals NaN: PX4 uses NaN for 'unchanged')."""
        out = []
        for f in fields(self):
            if f.name in ignore:
                continue
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
                continue
            if a != b:
                out.append(f"{f.name} {a!r} != {b!r}")
        return out

    def to_dict(self) -> dict[str, Any]:
        def plain(v: Any) -> Any:
            return None if isinstance(v, float) and math.isnan(v) else v
        return {f.name: plain(getattr(self, f.name)) for f in fields(self)}


POWER_ENCODINGS = ("dbm", "linear")
#: The commanded power must stay this close to the plan over the slots where it jams (issue 10).
MAX_POWER_ERROR_DB = 0.5


@dataclass(frozen=True)
class MissionOptions:
    """How a plan becomes a mission. Jammer power -> PWM (docs/MAVLINK.md):

    - `dbm` (default): 0 W, and any power below the floor (`power_floor_db` below full scale),
      is "off" = pwm_min_us; from the floor to `power_full_scale_w` (default: the scenario's
      peak UAV power) the PWM runs linearly in dBm from pwm_floor_us to pwm_max_us. A new
      DO_SET_SERVO is emitted when the power moves more than `power_step_db` from the level
      in force, or switches between off and on.
    - `linear`: 0 W -> pwm_min_us, full scale -> pwm_max_us, step `power_step_w`.
    """

    autopilot: str = "ardupilot"
    home: Home = geo.CMAC
    tolerance_m: float = 1.0
    end_action: str = "rtl"
    servo_channel: int = 9
    pwm_min_us: int = 1000
    pwm_max_us: int = 2000
    power_full_scale_w: float | None = None
    #: A new DO_SET_SERVO is emitted when P_u differs from the level in force by more than this.
    #: None: 5 % of full scale.
    power_step_w: float | None = None
    #: A new DO_CHANGE_SPEED is emitted when the segment speed differs by more than this.
    speed_step_mps: float = 0.01
    #: Segments slower than this are flown as a hold at the end point.
    min_speed_mps: float = 0.1
    #: Missions longer than this are refused (ArduPilot boards with 15 KiB of mission storage
    #: hold ~700 items); raise the tolerance to merge more.
    max_items: int = 700
    power_encoding: str = "dbm"
    #: dbm: PWM of the floor power; None: pwm_min_us + a tenth of the PWM span.
    pwm_floor_us: int | None = None
    #: dbm: the floor lies this many dB below full scale (60 dB: 0.067 dB per microsecond).
    power_floor_db: float = 60.0
    power_step_db: float = 0.25

    def __post_init__(self) -> None:
        if self.autopilot not in AUTOPILOTS:
            raise MissionBuildError(f"autopilot: must be one of {', '.join(AUTOPILOTS)}, got "
                                    f"{self.autopilot!r}")
        if self.end_action not in END_ACTIONS:
            raise MissionBuildError(f"end_action: must be one of {', '.join(END_ACTIONS)}, got "
                                    f"{self.end_action!r}")
        if not isinstance(self.home, Home):
            raise MissionBuildError(f"home: must be a Home, got {self.home!r}")
        _positive("tolerance_m", self.tolerance_m)
        _positive("speed_step_mps", self.speed_step_mps, allow_zero=True)
        _positive("min_speed_mps", self.min_speed_mps)
        if self.power_full_scale_w is not None:
            _positive("power_full_scale_w", self.power_full_scale_w)
        if self.power_step_w is not None:
            _positive("power_step_w", self.power_step_w, allow_zero=True)
        for name in ("servo_channel", "pwm_min_us", "pwm_max_us", "max_items"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int):
                raise MissionBuildError(f"{name}: must be a whole number, got {v!r}")
        if not 1 <= self.servo_channel <= 32:
            raise MissionBuildError(f"servo_channel: must lie in 1..32, got {self.servo_channel}")
        if not 500 <= self.pwm_min_us < self.pwm_max_us <= 2500:
            raise MissionBuildError("pwm_min_us, pwm_max_us: need 500 <= pwm_min_us < pwm_max_us "
                                    f"<= 2500 us, got {self.pwm_min_us}, {self.pwm_max_us}")
        if self.max_items < 8:
            raise MissionBuildError(f"max_items: must be >= 8, got {self.max_items}")
        if self.power_encoding not in POWER_ENCODINGS:
            raise MissionBuildError("power_encoding: must be one of "
                                    f"{', '.join(POWER_ENCODINGS)}, got {self.power_encoding!r}")
        _positive("power_floor_db", self.power_floor_db)
        _positive("power_step_db", self.power_step_db, allow_zero=True)
        if self.pwm_floor_us is not None:
            v = self.pwm_floor_us
            if isinstance(v, bool) or not isinstance(v, int) \
                    or not self.pwm_min_us < v < self.pwm_max_us:
                raise MissionBuildError("pwm_floor_us: must be a whole number strictly between "
                                        f"pwm_min_us and pwm_max_us, got {v!r}")

    @property
    def floor_pwm_us(self) -> int:
        if self.pwm_floor_us is not None:
            return self.pwm_floor_us
        return self.pwm_min_us + max(1, (self.pwm_max_us - self.pwm_min_us) // 10)

    def replace(self, **changes: Any) -> "MissionOptions":
        return replace(self, **changes)


def _positive(name: str, v: Any, allow_zero: bool = False) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
            or v < 0 or (v == 0 and not allow_zero):
        kind = "non-negative" if allow_zero else "positive"
        raise MissionBuildError(f"{name}: must be a {kind} finite number, got {v!r}")


@dataclass
class Mission:
    """The items to upload plus what the merge did to the plan."""

    items: list[MissionItem]
    options: MissionOptions
    plan_id: str
    n_slots: int
    slot_s: float
    #: (item seq, plan slot) for every plan waypoint; slot -1 is q0 (t = 0).
    waypoint_slots: list[tuple[int, int]]
    #: Every power change: slot it starts, item seq, level in W, PWM in us.
    servo_events: list[dict[str, Any]]
    worst_deviation_m: float
    worst_deviation_slot: int
    #: |power the PWM stands for - P_u[n]|, worst over slots.
    max_power_error_w: float
    power_full_scale_w: float
    #: Per slot: the PWM in force and the power it stands for.
    pwm_per_slot_us: list[int] = field(default_factory=list)
    power_per_slot_w: list[float] = field(default_factory=list)
    power_code: "PowerCode | None" = None
    #: dbm: worst |commanded - planned| in dB over the slots where the plan jams.
    max_power_error_db: float = math.nan
    #: Slot-clock time each waypoint of waypoint_slots is reached in the ideal flight
    #: (before any hold there).
    waypoint_arrival_s: list[float] = field(default_factory=list)
    #: The ideal kinematic flight of the mission: piecewise linear through these (time, xy).
    knots_t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    knots_xy_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    def flown_xy_m(self, t_s: np.ndarray) -> np.ndarray:
        """Where the ideal mission flight is at t_s (slot clock: t = 0 at q0)."""
        return np.column_stack([np.interp(t_s, self.knots_t_s, self.knots_xy_m[:, 0]),
                                np.interp(t_s, self.knots_t_s, self.knots_xy_m[:, 1])])

    @property
    def home(self) -> Home:
        return self.options.home

    def as_flown(self, plan: Plan) -> Plan:
        """The plan as the mission would fly it: the merged path at the slot times and the
        quantized powers (Alice's schedule is the plan's: she is on the ground)."""
        return replace(plan, q_xy_m=self.flown_xy_m(plan.t_s),
                       jam_power_w=np.asarray(self.power_per_slot_w, float), metrics={})

    def items_with_home(self) -> list[MissionItem]:
        """Items as QGC WPL files want them: home at index 0 for every autopilot."""
        if self.options.autopilot == "ardupilot":
            return list(self.items)
        return [home_item(self.home)] + [it.with_seq(it.seq + 1) for it in self.items]

    def report(self) -> dict[str, Any]:
        """What the merge did, in units: the tolerance and the worst deviation it caused."""
        return {
            "autopilot": self.options.autopilot,
            "home": self.home.as_list(),
            "items": len(self.items),
            "waypoints": len(self.waypoint_slots),
            "slots": self.n_slots,
            "servo_events": len(self.servo_events),
            "tolerance_m": self.options.tolerance_m,
            "worst_deviation_m": self.worst_deviation_m,
            "worst_deviation_slot": self.worst_deviation_slot,
            "max_power_error_w": self.max_power_error_w,
            "power_encoding": self.options.power_encoding,
            "max_power_error_db": (None if math.isnan(self.max_power_error_db)
                                   else self.max_power_error_db),
            "end_action": self.options.end_action,
        }


def home_item(home: Home) -> MissionItem:
    e7 = geo.deg_to_e7([home.lat_deg, home.lon_deg])
    return MissionItem.make(0, MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, x=int(e7[0]), y=int(e7[1]),
                            z=home.alt_m, current=0)


@dataclass(frozen=True)
class PowerCode:
    """Jammer power <-> servo PWM, as the mission and `uavjam fly` command and decode it."""

    encoding: str
    pwm_off_us: int
    pwm_floor_us: int
    pwm_max_us: int
    full_scale_w: float
    floor_w: float

    @classmethod
    def of(cls, opts: MissionOptions, full_scale_w: float) -> "PowerCode":
        dbm = opts.power_encoding == "dbm"
        floor = full_scale_w * 10.0 ** (-opts.power_floor_db / 10.0) if dbm else 0.0
        lo = opts.floor_pwm_us if opts.power_encoding == "dbm" else opts.pwm_min_us
        return cls(opts.power_encoding, opts.pwm_min_us, lo, opts.pwm_max_us, float(full_scale_w),
                   floor)

    def to_pwm(self, power_w: np.ndarray | float) -> np.ndarray:
        """Whole microseconds; powers above full scale clip to pwm_max_us."""
        p = np.asarray(power_w, float)
        span = self.pwm_max_us - self.pwm_floor_us
        if self.encoding == "linear":
            frac = np.clip(p / self.full_scale_w, 0.0, 1.0)
            return np.rint(self.pwm_off_us + frac * span).astype(int)
        on = p >= self.floor_w
        frac = (np.log10(np.maximum(p, self.floor_w) / self.floor_w)
                / np.log10(self.full_scale_w / self.floor_w))
        pwm = np.rint(self.pwm_floor_us + np.clip(frac, 0.0, 1.0) * span).astype(int)
        return np.where(on, pwm, self.pwm_off_us)

    def to_power_w(self, pwm_us: np.ndarray | float) -> np.ndarray:
        """The power a PWM stands for (dbm: below the floor PWM, 0 W)."""
        u = np.asarray(pwm_us, float)
        span = self.pwm_max_us - self.pwm_floor_us
        if self.encoding == "linear":
            return np.clip((u - self.pwm_off_us) / span, 0.0, None) * self.full_scale_w
        frac = np.clip((u - self.pwm_floor_us) / span, 0.0, 1.0)
        p = self.floor_w * (self.full_scale_w / self.floor_w) ** frac
        return np.where(u >= self.pwm_floor_us - 0.5, p, 0.0)


def power_to_pwm(power_w: np.ndarray | float, opts: MissionOptions,
                 full_scale_w: float) -> np.ndarray:
    return PowerCode.of(opts, full_scale_w).to_pwm(power_w)


def pwm_to_power(pwm_us: np.ndarray | int, opts: MissionOptions,
                 full_scale_w: float) -> np.ndarray:
    return PowerCode.of(opts, full_scale_w).to_power_w(pwm_us)


def power_levels(jam_power_w: np.ndarray, step_w: float) -> tuple[np.ndarray, list[int]]:
    """Hold the power until P_u moves more than `step_w` away: level per slot, change slots."""
    p = np.asarray(jam_power_w, float)
    level = np.empty_like(p)
    changes = [0]
    cur = p[0]
    for n, v in enumerate(p.tolist()):
        if n > 0 and abs(v - cur) > step_w:
            cur = v
            changes.append(n)
        level[n] = cur
    return level, changes


def power_levels_db(jam_power_w: np.ndarray, floor_w: float, step_db: float) -> tuple[np.ndarray,
                                                                                      list[int]]:
    """Hold the power until P_u moves more than `step_db` away in dB, or crosses the floor
    (below it the jammer is off): level per slot (0 when off), change slots."""
    p = np.asarray(jam_power_w, float)
    on = p >= floor_w
    db = 10.0 * np.log10(np.maximum(p, floor_w))
    level = np.empty_like(p)
    changes = [0]
    cur_on, cur_db, cur_w = bool(on[0]), float(db[0]), float(p[0]) if on[0] else 0.0
    for n, (o, d, w) in enumerate(zip(on.tolist(), db.tolist(), p.tolist())):
        if n > 0 and (o != cur_on or (o and abs(d - cur_db) > step_db)):
            cur_on, cur_db, cur_w = o, d, (w if o else 0.0)
            changes.append(n)
        level[n] = cur_w
    return level, changes


def power_error_db(commanded_w: np.ndarray, planned_w: np.ndarray, floor_w: float) -> float:
    """Worst |10 log10(commanded / planned)| over the slots where the plan jams (P_u >= floor);
    inf when such a slot is commanded off."""
    c, p = np.asarray(commanded_w, float), np.asarray(planned_w, float)
    jam = p >= max(floor_w, np.finfo(float).tiny)
    if not np.any(jam):
        return 0.0
    if np.any(c[jam] <= 0):
        return math.inf
    return float(np.max(np.abs(10.0 * np.log10(c[jam] / p[jam]))))


def _track(start_xy: np.ndarray, end_xy: np.ndarray, t_start_s: float, v_mps: float,
           t_s: np.ndarray) -> np.ndarray:
    """Where a vehicle leaving start_xy at t_start_s at v_mps towards end_xy is at t_s (it
    stops at end_xy)."""
    length = float(np.linalg.norm(end_xy - start_xy))
    if length == 0.0:
        return np.repeat(start_xy[None, :], len(t_s), axis=0)
    frac = np.clip(v_mps * (t_s - t_start_s) / length, 0.0, 1.0)
    return start_xy + frac[:, None] * (end_xy - start_xy)


def _merge_ok(q: np.ndarray, start_xy: np.ndarray, t_start_s: float, slot_s: float, i: int,
              cand: int, tol_m: float) -> bool:
    """Does flying start -> q[cand] at the constant speed that arrives at t_cand pass within
    tol_m of every q[k], k in i..cand, at its t_k?"""
    t = slot_s * np.arange(i + 1, cand + 2)
    frac = (t - t_start_s) / max(t[-1] - t_start_s, 1e-9)
    ideal = start_xy + np.clip(frac, 0.0, 1.0)[:, None] * (q[cand] - start_xy)
    return bool(np.max(np.linalg.norm(q[i:cand + 1] - ideal, axis=1)) <= tol_m)


def _merge_end(q: np.ndarray, start_xy: np.ndarray, t_start_s: float, slot_s: float, i: int,
               last: int, tol_m: float) -> int:
    """A j in [i, last] such that flying start -> q[j] stays within tol_m of every q[k]
    (see _merge_ok): galloping then bisection, O(L log L) for a merged run of L slots (a
    slot-by-slot scan is O(L^2): minutes for a straight 1e6-slot plan)."""
    good, step, bad = i, 1, -1
    while bad < 0:
        cand = min(good + step, last)
        if cand == good:
            return good
        if _merge_ok(q, start_xy, t_start_s, slot_s, i, cand, tol_m):
            good, step = cand, step * 2
        else:
            bad = cand
    while bad - good > 1:
        mid = (good + bad) // 2
        if _merge_ok(q, start_xy, t_start_s, slot_s, i, mid, tol_m):
            good = mid
        else:
            bad = mid
    return good


def build_mission(plan: Plan, opts: MissionOptions = MissionOptions()) -> Mission:
    """Turn a plan into mission items (see the module docstring for the layout)."""
    return MissionBuilder(plan, opts).build()


class MissionBuilder:
    """Builds the Mission of one plan: the power levels first (checked against the plan),
    then the items in order, flying the segments on a simulated clock."""

    def __init__(self, plan: Plan, opts: MissionOptions = MissionOptions()):
        sc = plan.scenario
        self.plan, self.opts = plan, opts
        self.q = np.asarray(plan.q_xy_m, float)
        self.pu = np.asarray(plan.jam_power_w, float)
        q, pu = self.q, self.pu
        if q.ndim != 2 or q.shape[1] != 2 or len(q) != len(pu) or len(q) < 1:
            raise MissionBuildError("plan: q_xy_m must be (N, 2) and jam_power_w (N,), N >= 1")
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(pu))):
            raise MissionBuildError("plan: positions and powers must be finite numbers")
        self.n_slots, self.slot_s, self.alt_m = len(q), float(plan.slot_s), float(sc.altitude_m)
        self.full_w = float(opts.power_full_scale_w or sc.uav_power_peak_w)
        self.step_w = 0.05 * self.full_w if opts.power_step_w is None else float(opts.power_step_w)
        self.code = PowerCode.of(opts, self.full_w)
        self.px4 = opts.autopilot == "px4"
        # PX4: NaN keeps the current yaw mode; ArduPilot: 0 = default
        self.yaw = math.nan if self.px4 else 0.0
        self.home = opts.home
        self.q0 = np.asarray(sc.q0_m, float)
        self._power_levels()
        self.items: list[MissionItem] = []

    def _power_levels(self) -> None:
        """The power level of each slot, its PWM and the power that stands for; refused when
        the commanded power strays too far from the plan."""
        opts, pu, code, full_w = self.opts, self.pu, self.code, self.full_w
        if opts.power_encoding == "dbm" and float(np.max(pu)) > full_w * (1 + 1e-9):
            raise MissionBuildError(
                f"mission cannot express the plan: it jams at {float(np.max(pu)):.4g} W, above "
                f"the power_full_scale_w of {full_w:.4g} W (pwm_max_us)")
        if opts.power_encoding == "dbm":
            self.level_w, self.changes = power_levels_db(pu, code.floor_w, opts.power_step_db)
        else:
            self.level_w, self.changes = power_levels(pu, self.step_w)
        self.pwm_slot = code.to_pwm(self.level_w)
        self.power_slot = code.to_power_w(self.pwm_slot)
        self.err_db = (power_error_db(self.power_slot, pu, code.floor_w)
                       if opts.power_encoding == "dbm" else math.nan)
        if self.err_db > MAX_POWER_ERROR_DB:
            raise MissionBuildError(
                f"mission cannot express the plan: the commanded jamming power is "
                f"{self.err_db:.3g} dB off the plan (limit {MAX_POWER_ERROR_DB:g} dB); lower "
                f"power_step_db (now {opts.power_step_db:g}) or power_floor_db (now "
                f"{opts.power_floor_db:g}), or widen the PWM span")

    # -- items ----------------------------------------------------------------------------
    def add(self, frame: int, command: int, params: tuple[float, float, float, float]
            = (0, 0, 0, 0), xy: tuple[int, int] = (0, 0), z: float = 0.0) -> int:
        """Append one item; its seq."""
        opts = self.opts
        if len(self.items) >= opts.max_items:  # stop early: a huge plan must not build for minutes
            dbm = opts.power_encoding == "dbm"
            raise MissionBuildError(
                f"mission: more than max_items = {opts.max_items} items; raise tolerance_m (now "
                f"{opts.tolerance_m:g} m) or power_step_{'db' if dbm else 'w'} "
                f"(now {opts.power_step_db if dbm else self.step_w:g})")
        self.items.append(MissionItem.make(len(self.items), frame, command, params, xy[0], xy[1],
                                           z))
        return len(self.items) - 1

    def latlon_e7(self, xy: np.ndarray) -> tuple[int, int]:
        lat, lon, _ = geo.enu_to_geodetic(xy[0], xy[1], self.alt_m, self.home)
        e7 = geo.deg_to_e7([float(lat), float(lon)])
        return int(e7[0]), int(e7[1])

    def servo(self, pwm: int) -> int:
        return self.add(MAV_FRAME_MISSION, MAV_CMD_DO_SET_SERVO,
                        (self.opts.servo_channel, int(pwm), 0, 0))

    def speed(self, v_mps: float) -> int:
        return self.add(MAV_FRAME_MISSION, MAV_CMD_DO_CHANGE_SPEED, (SPEED_TYPE_GROUND, v_mps, -1,
                                                                     0))

    def waypoint(self, xy: np.ndarray, hold_s: float = 0.0) -> int:
        return self.add(MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV_CMD_NAV_WAYPOINT,
                        (hold_s, 0, 0, self.yaw), self.latlon_e7(xy), self.alt_m)

    # -- the mission ----------------------------------------------------------------------
    def build(self) -> Mission:
        """Home (ArduPilot), takeoff, transit, the merged segments, the end action."""
        if not self.px4:
            self.items.append(home_item(self.home))
        home_e7 = tuple(int(v) for v in geo.deg_to_e7([self.home.lat_deg, self.home.lon_deg]))
        self.add(MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV_CMD_NAV_TAKEOFF, (0, 0, 0, self.yaw),
                 home_e7, self.alt_m)
        self.pwm_off = int(self.code.to_pwm(0.0))
        self.servo(self.pwm_off)
        self.v_cur = f32(self.plan.scenario.max_speed_mps)
        self.speed(self.v_cur)
        self.waypoint_slots = [(self.waypoint(self.q0), -1)]
        self.arrivals_s = [0.0]
        self.servo_events: list[dict[str, Any]] = []
        self._segments()
        self._end()
        return self._mission()

    def _segments(self) -> None:
        """The merged segments, flown on a simulated clock, so that a rounded hold or an
        unchanged speed is caught up at the next waypoint instead of accumulating."""
        self.knots_t, self.knots_xy = [0.0], [self.q0]
        self.t_sim, self.pos = 0.0, self.q0
        change_set = set(self.changes)
        i = 0
        while i < self.n_slots:
            k = bisect.bisect_right(self.changes, i)
            nxt = self.changes[k] if k < len(self.changes) else self.n_slots
            j = _merge_end(self.q, self.pos, self.t_sim, self.slot_s, i, nxt - 1,
                           self.opts.tolerance_m)
            if i in change_set:
                seq = self.servo(int(self.pwm_slot[i]))
                self.servo_events.append({"slot": i, "seq": seq, "power_w": float(self.level_w[i]),
                                          "pwm_us": int(self.pwm_slot[i])})
            self._segment(i, j)
            i = j + 1

    def _segment(self, i: int, j: int) -> None:
        """Slots i..j as one waypoint at q[j]: a speed change (or a hold, when slower than
        min_speed_mps), then the waypoint; the simulated clock moves on."""
        opts, q = self.opts, self.q
        end_t = (j + 1) * self.slot_s
        length = float(np.linalg.norm(q[j] - self.pos))
        avail = max(end_t - self.t_sim, 1e-9)
        v_want = length / avail
        hold = 0.0
        if v_want < opts.min_speed_mps:
            travel = length / self.v_cur if length > 0 else 0.0
            hold = max(avail - travel, 0.0)
            hold = float(round(hold)) if not self.px4 else f32(hold)  # ArduPilot: whole seconds
        else:
            v_new = f32(v_want)
            if abs(v_new - self.v_cur) > opts.speed_step_mps:
                self.speed(v_new)
                self.v_cur = v_new
            else:
                # Keep the speed in force only if the segment still stays within tolerance.
                t_k = self.slot_s * np.arange(i + 1, j + 2)
                kept = _track(self.pos, q[j], self.t_sim, self.v_cur, t_k)
                if np.max(np.linalg.norm(kept - q[i:j + 1], axis=1)) > opts.tolerance_m:
                    if v_new != self.v_cur:
                        self.speed(v_new)
                    self.v_cur = v_new
            travel = length / self.v_cur
        self.waypoint_slots.append((self.waypoint(q[j], hold), j))
        self.t_sim += travel
        self.arrivals_s.append(self.t_sim)
        self.knots_t.append(self.t_sim)
        self.knots_xy.append(q[j])
        if hold > 0:
            self.t_sim += hold
            self.knots_t.append(self.t_sim)
            self.knots_xy.append(q[j])
        self.pos = q[j]

    def _end(self) -> None:
        """Jammer off, then the end action at qf."""
        self.servo(self.pwm_off)
        qf_e7, yaw, alt = self.latlon_e7(self.q[-1]), self.yaw, self.alt_m
        rel = MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        if self.opts.end_action == "land":
            self.add(rel, MAV_CMD_NAV_LAND, (0, 0, 0, yaw), qf_e7, 0.0)
        elif self.opts.end_action == "rtl":
            self.add(MAV_FRAME_MISSION, MAV_CMD_NAV_RETURN_TO_LAUNCH)
        else:
            self.add(rel, MAV_CMD_NAV_LOITER_UNLIM, (0, 0, 0, yaw), qf_e7, alt)

    def _mission(self) -> Mission:
        knots_t, knots_xy = np.array(self.knots_t), np.array(self.knots_xy)
        dev = deviation_per_slot(knots_t, knots_xy, self.q, self.slot_s)
        worst = int(np.argmax(dev))
        return Mission(
            items=self.items, options=self.opts, plan_id=plan_id_of(self.plan),
            n_slots=self.n_slots, slot_s=self.slot_s, waypoint_slots=self.waypoint_slots,
            servo_events=self.servo_events, worst_deviation_m=float(dev[worst]),
            worst_deviation_slot=worst,
            max_power_error_w=float(np.max(np.abs(self.power_slot - self.pu))),
            power_full_scale_w=self.full_w, pwm_per_slot_us=[int(v) for v in self.pwm_slot],
            power_per_slot_w=[float(v) for v in self.power_slot], power_code=self.code,
            max_power_error_db=self.err_db, waypoint_arrival_s=self.arrivals_s,
            knots_t_s=knots_t, knots_xy_m=knots_xy)


def catch_up_speed_mps(dist_m: float, due_in_s: float, v_plan_mps: float,
                       v_max_mps: float) -> float:
    """The ground speed that covers dist_m when the waypoint is due in due_in_s: at least
    the planned speed, at most v_max_mps (also when it is already due)."""
    if due_in_s <= 0:
        return float(v_max_mps)
    return float(min(max(dist_m / due_in_s, v_plan_mps), v_max_mps))


def segment_speed_mps(mission: Mission, t_s: float) -> float:
    """The ideal mission flight's speed on the segment that arrives at slot-clock t_s."""
    t, xy = mission.knots_t_s, mission.knots_xy_m
    k = min(max(int(np.searchsorted(t, t_s, side="left")), 1), len(t) - 1)
    dt = t[k] - t[k - 1]
    return float(np.hypot(*(xy[k] - xy[k - 1])) / dt) if dt > 0 else 0.0


def deviation_per_slot(knots_t_s: np.ndarray, knots_xy_m: np.ndarray, q_xy_m: np.ndarray,
                       slot_s: float) -> np.ndarray:
    """|trajectory(t_k) - q[k]| for t_k = (k+1) slot_s, trajectory piecewise linear in time
    through the knots (and at rest after the last one)."""
    t = slot_s * np.arange(1, len(q_xy_m) + 1)
    x = np.interp(t, knots_t_s, knots_xy_m[:, 0])
    y = np.interp(t, knots_t_s, knots_xy_m[:, 1])
    return np.hypot(x - q_xy_m[:, 0], y - q_xy_m[:, 1])


def local_waypoints(items: list[MissionItem], home: Home) -> np.ndarray:
    """(x, y) local metres of every NAV_WAYPOINT in GLOBAL_RELATIVE_ALT_INT frame, back through
    pymap3d: the inverse of what build_mission did, for checks."""
    pts = [it for it in items if it.command == MAV_CMD_NAV_WAYPOINT
           and it.frame == MAV_FRAME_GLOBAL_RELATIVE_ALT_INT]
    if not pts:
        return np.zeros((0, 2))
    lat = np.array([p.lat_deg for p in pts])
    lon = np.array([p.lon_deg for p in pts])
    h = home.alt_m + np.array([p.z for p in pts])
    e, n, _ = geo.geodetic_to_enu(lat, lon, h, home)
    return np.column_stack([e, n])
