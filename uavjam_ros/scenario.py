"""Scenario: every input of a mission, validated, in SI units (MODEL.md sections 1 and 2).

A scenario file is a flat YAML mapping whose keys carry their unit. Loading checks every
field and raises :class:`ScenarioError` with a one-line message that names the key and the
rule broken, so the CLI and the nodes can report it without a traceback.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from . import models, prior
from .errors import ScenarioError
from .geometry import scenario_ellipse_slack_m
from .region import MAX_LATTICE_POINTS, MIN_REGION_SHARE, RegionGeometry
from .resources import default_file
from .yamlfile import read_yaml

#: The Table I scenario, as installed with the package.
DEFAULT_SCENARIO_PATH = default_file("scenarios", "table1.yaml")


#: Sizes beyond these cannot fit in memory (or in any time a user would wait): refused up
#: front, before anything of that size is allocated.
MAX_SLOTS = 1_000_000
MAX_OPT_SAMPLE_POINTS = 100_000


@dataclass(frozen=True)
class Scenario:
    """All inputs of a mission (defaults are Table I of MODEL.md section 2)."""

    alice_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    bob_m: tuple[float, float, float] = (300.0, 0.0, 0.0)
    eve_candidates_m: tuple[tuple[float, float, float], ...] = (
        (150.0, 250.0, 0.0), (350.0, 0.0, 0.0), (300.0, 20.0, 0.0), (300.0, 70.0, 0.0))
    uav_start_m: tuple[float, float] = (-100.0, 100.0)
    uav_end_m: tuple[float, float] = (500.0, 100.0)
    altitude_m: float = 100.0
    max_speed_mps: float = 3.0
    slot_s: float = 0.5
    flight_time_s: float = 300.0
    beta0_db: float = 90.0
    path_loss_exponent: float = 3.4
    eve_mean_gain_db: float = 20.0
    uav_power_avg_dbm: float = 10.0
    uav_power_peak_dbm: float = 10.0 + 10.0 * math.log10(4.0)
    source_power_avg_dbm: float = 30.0
    source_power_peak_dbm: float = 36.0
    ellipse_a_m: float = 450.0
    guard_bob_m: float = 50.0
    guard_alice_m: float = 50.0
    rel_tol: float = 1e-5
    max_iterations: int = 200
    opt_sample_points: int = 300
    eval_grid_spacing_m: float = 5.0
    #: Prior over Eve's position and the risk measures' levels (MODEL.md section 4.1).
    eve_prior: str = "uniform"
    eve_prior_centres_m: tuple[tuple[float, float], ...] = ()
    eve_prior_sigmas_m: tuple[float, ...] = ()
    eve_prior_weights: tuple[float, ...] = ()
    eve_prior_file: str = ""
    #: The grid prior's rows [x_m, y_m, weight], copied from eve_prior_file on loading (prior.py).
    eve_prior_grid_m: tuple[tuple[float, float, float], ...] = ()
    alpha: float = 0.5
    s_min: float = 0.05
    # ---- fleet (MODEL.md section 8; issue 18) -------------------------------------------
    #: One resolved entry per UAV; () is one UAV described by the top-level keys. With a list,
    #: the top-level per-UAV keys are vehicle 0's after loading (they default the entries).
    uavs: tuple["UavSpec", ...] = ()
    #: Smallest 3-D distance between two vehicles in every slot.
    separation_m: float = 20.0
    # ---- end fleet ----------------------------------------------------------------------

    # ---- derived quantities -------------------------------------------------------------
    @property
    def n_slots(self) -> int:
        return int(round(self.flight_time_s / self.slot_s))

    @property
    def gamma0(self) -> float:
        return models.db_to_linear(self.beta0_db)

    @property
    def eve_mean_gain(self) -> float:
        return models.db_to_linear(self.eve_mean_gain_db)

    @property
    def uav_power_avg_w(self) -> float:
        return models.dbm_to_w(self.uav_power_avg_dbm)

    @property
    def uav_power_peak_w(self) -> float:
        return models.dbm_to_w(self.uav_power_peak_dbm)

    @property
    def source_power_avg_w(self) -> float:
        return models.dbm_to_w(self.source_power_avg_dbm)

    @property
    def source_power_peak_w(self) -> float:
        return models.dbm_to_w(self.source_power_peak_dbm)

    @property
    def step_m(self) -> float:
        """Largest distance the UAV may cover in one slot, V * delta."""
        return self.max_speed_mps * self.slot_s

    @property
    def q0_m(self) -> np.ndarray:
        return np.array(self.uav_start_m, dtype=float)

    @property
    def qf_m(self) -> np.ndarray:
        return np.array(self.uav_end_m, dtype=float)

    # ---- fleet (MODEL.md section 8) -----------------------------------------------------
    @property
    def k(self) -> int:
        """The number of UAVs, K."""
        return max(1, len(self.uavs))

    @property
    def fleet(self) -> tuple["UavSpec", ...]:
        """Every vehicle, resolved (one from the top-level keys without `uavs:`)."""
        if self.uavs:
            return self.uavs
        return (UavSpec("uav0", **{key: getattr(self, key) for key in UAV_KEYS}),)

    @property
    def vehicle_ids(self) -> tuple[str, ...]:
        return tuple(u.id for u in self.fleet)

    def vehicle(self, k: int) -> "Scenario":
        """Vehicle k alone: a one-UAV scenario with its per-UAV keys (the others' absent)."""
        if not self.uavs:
            if k != 0:
                raise IndexError(f"vehicle {k}: the scenario has one UAV")
            return self
        u = self.uavs[k]
        return dataclasses.replace(self, uavs=(), separation_m=Scenario.separation_m,
                                   **{key: getattr(u, key) for key in UAV_KEYS})
    # ---- end fleet ----------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """Every input, resolved, as plain JSON-able values (the plan file's `scenario`)."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = _plain(v)
        if not self.uavs:  # one UAV: today's keys only (files stay bit-identical)
            del out["uavs"], out["separation_m"]
        return out

    def replace(self, **changes: Any) -> "Scenario":
        """A validated copy with some fields changed."""
        data = self.to_dict()
        if ({"eve_prior", "eve_prior_file"} & set(changes)) and "eve_prior_grid_m" not in changes:
            data["eve_prior_grid_m"] = []  # another prior: the old file's rows are not it
        data.update(changes)
        return scenario_from_mapping(data)


@dataclass(frozen=True)
class UavSpec:
    """One vehicle of the fleet: its id and today's per-UAV keys, resolved (in watts, and
    everything else derived: Scenario.vehicle(k))."""

    id: str
    uav_start_m: tuple[float, float]
    uav_end_m: tuple[float, float]
    altitude_m: float
    max_speed_mps: float
    uav_power_avg_dbm: float
    uav_power_peak_dbm: float


#: The keys each `uavs:` entry may set (besides `id`); a key left out takes the top level's.
UAV_KEYS = ("uav_start_m", "uav_end_m", "altitude_m", "max_speed_mps", "uav_power_avg_dbm",
            "uav_power_peak_dbm")


def _plain(v: Any) -> Any:
    if isinstance(v, UavSpec):
        return {f.name: _plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, (tuple, list)):
        return [_plain(x) for x in v]
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    return v


FIELD_NAMES = tuple(f.name for f in dataclasses.fields(Scenario))
_INT_FIELDS = {"max_iterations", "opt_sample_points"}
_POINT_FIELDS = {"alice_m": 3, "bob_m": 3, "uav_start_m": 2, "uav_end_m": 2}
#: Fields that must be > 0 (the rest of the scalars may be any finite number).
_POSITIVE = {"altitude_m", "max_speed_mps", "slot_s", "flight_time_s", "path_loss_exponent",
             "ellipse_a_m", "rel_tol", "max_iterations", "opt_sample_points",
             "eval_grid_spacing_m", "s_min"}
_NON_NEGATIVE = {"guard_bob_m", "guard_alice_m", "separation_m"}


def _finite_number(key: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ScenarioError(f"{key}: must be a number, got {v!r}")
    x = float(v)
    if not math.isfinite(x):
        raise ScenarioError(f"{key}: must be a finite number, got {v!r}")
    return x


def _point(key: str, v: Any, dim: int) -> tuple[float, ...]:
    if not isinstance(v, (list, tuple)) or len(v) not in (dim, 3):
        raise ScenarioError(f"{key}: must be a list of {dim} numbers, got {v!r}")
    pts = tuple(_finite_number(f"{key}[{i}]", x) for i, x in enumerate(v))
    return pts[:dim]


def field_value(key: str, v: Any) -> Any:
    """One key's value checked on its own (type, finite, sign); cross-field rules: validate."""
    if key not in FIELD_NAMES:
        raise ScenarioError(f"{key}: unknown key (known keys: {', '.join(FIELD_NAMES)})")
    if key in _POINT_FIELDS:
        return _point(key, v, _POINT_FIELDS[key])
    if key in ("eve_prior", "eve_prior_file"):
        if not isinstance(v, str):
            raise ScenarioError(f"{key}: must be a string, got {v!r}")
        return v
    if key == "eve_prior_centres_m":
        if not isinstance(v, (list, tuple)):
            raise ScenarioError(f"{key}: must be a list of [x, y] points, got {v!r}")
        return tuple(_point(f"{key}[{i}]", p, 2) for i, p in enumerate(v))
    if key in ("eve_prior_sigmas_m", "eve_prior_weights"):
        if not isinstance(v, (list, tuple)):
            raise ScenarioError(f"{key}: must be a list of numbers, got {v!r}")
        return tuple(_finite_number(f"{key}[{i}]", x) for i, x in enumerate(v))
    if key == "eve_prior_grid_m":
        if not isinstance(v, (list, tuple)):
            raise ScenarioError(f"{key}: must be a list of [x_m, y_m, weight] rows, got {v!r}")
        return tuple(_point(f"{key}[{i}]", p, 3) for i, p in enumerate(v))
    if key == "uavs":
        return _uav_entries(v)
    if key == "eve_candidates_m":
        if not isinstance(v, (list, tuple)):
            raise ScenarioError(f"{key}: must be a list of [x, y, 0] points, got {v!r}")
        return tuple(_point(f"{key}[{i}]", p, 3) for i, p in enumerate(v))
    x = _finite_number(key, v)
    if key in _INT_FIELDS:
        if x != int(x):
            raise ScenarioError(f"{key}: must be a whole number, got {v!r}")
        x = int(x)
    if key in _POSITIVE and x <= 0:
        raise ScenarioError(f"{key}: must be > 0, got {v!r}")
    if key in _NON_NEGATIVE and x < 0:
        raise ScenarioError(f"{key}: must be >= 0, got {v!r}")
    if key == "alpha" and not 0 < x <= 1:
        raise ScenarioError(f"{key}: must be in (0, 1], got {v!r}")
    return x


def scenario_from_mapping(data: Mapping[str, Any]) -> Scenario:
    """Validate a flat mapping of scenario keys (missing keys take Table I defaults)."""
    if not isinstance(data, Mapping):
        raise ScenarioError("scenario: must be a mapping of keys to values, got "
                            f"{type(data).__name__}")
    unknown = sorted(set(data) - set(FIELD_NAMES))
    if unknown:
        raise ScenarioError(f"{unknown[0]}: unknown key (known keys: {', '.join(FIELD_NAMES)})")
    values = {key: field_value(key, v) for key, v in data.items()}
    prior.inline_grid(values)
    _resolve_uavs(values)
    sc = Scenario(**values)
    validate(sc)
    return sc


# ---- fleet (MODEL.md section 8) -------------------------------------------------------------
def _uav_entries(v: Any) -> tuple[dict[str, Any], ...]:
    """The `uavs:` list checked entry by entry (keys left out are filled in later)."""
    if not isinstance(v, (list, tuple)) or not v:
        raise ScenarioError(f"uavs: must be a non-empty list of vehicle mappings, got {v!r}")
    out = []
    for i, e in enumerate(v):
        if isinstance(e, UavSpec):
            e = _plain(e)
        if not isinstance(e, Mapping):
            raise ScenarioError(f"uavs[{i}]: must be a mapping of per-UAV keys, got {e!r}")
        entry: dict[str, Any] = {}
        for key, x in e.items():
            if key == "id":
                if not isinstance(x, str) or not x or not all(
                        c.isascii() and (c.isalnum() or c == "_") for c in x):
                    raise ScenarioError(f"uavs[{i}].id: must be a non-empty name of letters, "
                                        f"digits and _, got {x!r}")
                entry["id"] = x
            elif key in UAV_KEYS:
                try:
                    entry[key] = field_value(key, x)
                except ScenarioError as err:
                    raise ScenarioError(f"uavs[{i}].{err}") from None
            else:
                raise ScenarioError(f"uavs[{i}].{key}: unknown key (known keys: id, "
                                    f"{', '.join(UAV_KEYS)})")
        out.append(entry)
    return tuple(out)


def _resolve_uavs(values: dict[str, Any]) -> None:
    """Fill every entry's missing keys from the top level; top-level keys become vehicle 0's."""
    entries = values.get("uavs") or ()
    if not entries:
        values["uavs"] = ()
        return
    top = {key: values.get(key, getattr(Scenario, key)) for key in UAV_KEYS}
    specs = [UavSpec(**{"id": f"uav{i}", **top, **e}) for i, e in enumerate(entries)]
    ids = [u.id for u in specs]
    for i, u in enumerate(ids):
        if u in ids[:i]:
            raise ScenarioError(f"uavs[{i}].id: {u!r} is already vehicle {ids.index(u)}'s id")
    values["uavs"] = tuple(specs)
    values.update({key: getattr(specs[0], key) for key in UAV_KEYS})


def _validate_fleet(sc: Scenario) -> None:
    """Each vehicle as a one-UAV scenario, then the separation (starts, ends, reach)."""
    if not sc.uavs:
        return
    for i in range(1, sc.k):  # vehicle 0 is the top level, validated already
        try:
            _validate_vehicle(sc.vehicle(i))
        except ScenarioError as err:
            raise ScenarioError(f"uavs[{i}].{err}") from None
    for i in range(sc.k):
        for j in range(i):
            _validate_pair(sc, j, i)


def reach_discs(u: UavSpec, n_slots: int, slot_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Per slot n, a disc (centre, radius) that holds every position vehicle u can have then:
    it lies within (n + 1) V delta of its start and within (N - 1 - n) V delta of its end, so
    in the lens of those two discs; this is the smallest disc about the lens's chord when the
    chord lies between the centres, else the smaller of the two discs."""
    n = np.arange(n_slots)
    step = u.max_speed_mps * slot_s
    r0, rf = (n + 1) * step, (n_slots - 1 - n) * step
    q0, qf = np.array(u.uav_start_m, float), np.array(u.uav_end_m, float)
    centre = np.where((r0 <= rf)[:, None], q0, qf)
    radius = np.minimum(r0, rf)
    length = float(np.linalg.norm(qf - q0))
    if length > 0.0:
        a = (length ** 2 + r0 ** 2 - rf ** 2) / (2.0 * length)
        lens = (a >= 0.0) & (a <= length)
        h = np.sqrt(np.maximum(r0 ** 2 - a ** 2, 0.0))
        chord = q0 + np.clip(a, 0.0, length)[:, None] * ((qf - q0) / length)
        centre = np.where(lens[:, None], chord, centre)
        radius = np.where(lens, np.minimum(h, radius), radius)
    return centre, radius


def _validate_pair(sc: Scenario, j: int, i: int) -> None:
    """Refuse a pair closer than separation_m at its starts or ends, or one that must cross:
    in some slot even the farthest points of the two reach discs (reach_discs) are closer
    than d_sep, so every plan violates the separation then (sound: a scenario that has a
    separated plan is never refused; a crossing with time to go round is left to the solver)."""
    a, b = sc.uavs[j], sc.uavs[i]
    dz2 = (a.altitude_m - b.altitude_m) ** 2
    for key, pa, pb in (("uav_start_m", a.uav_start_m, b.uav_start_m),
                        ("uav_end_m", a.uav_end_m, b.uav_end_m)):
        d = math.sqrt(math.dist(pa, pb) ** 2 + dz2)
        if d < sc.separation_m:
            raise ScenarioError(
                f"uavs[{i}].{key}: vehicle {b.id} is {d:.6g} m from vehicle {a.id}, closer than "
                f"separation_m = {sc.separation_m:g} m")
    need_m = math.sqrt(max(sc.separation_m ** 2 - dz2, 0.0))  # horizontal distance needed
    if need_m <= 0.0:
        return
    (ca, ra), (cb, rb) = (reach_discs(u, sc.n_slots, sc.slot_s) for u in (a, b))
    farthest = np.linalg.norm(ca - cb, axis=1) + ra + rb
    bad = np.flatnonzero(farthest < need_m - 1e-9)
    if bad.size:
        raise ScenarioError(
            f"separation_m: vehicles {a.id} and {b.id} must cross: at slot {bad[0]} they are "
            f"at most {farthest[bad[0]]:.6g} m apart (horizontally), closer than separation_m "
            f"= {sc.separation_m:g} m allows")


#: How a fleet built from a one-UAV scenario shares the jamming power (MODEL.md section 8,
#: "Baselines"): each of the K vehicles at 1/K of the base's average and peak power (the
#: fleet's total as the one UAV's), or each at the base's power (K times the total).
FLEET_POWER_SAME_TOTAL = "same_total"
FLEET_POWER_K_TIMES = "k_times"
FLEET_POWER_RULES = (FLEET_POWER_SAME_TOTAL, FLEET_POWER_K_TIMES)


def fleet_lane_offsets_m(k: int, spacing_m: float) -> list[float]:
    """Lateral offsets of K vehicles' lines from the base's: 0, +s, -s, +2s, -2s, ..."""
    return [float(spacing_m) * ((i + 1) // 2) * (1.0 if i % 2 else -1.0) if i else 0.0
            for i in range(k)]


def fleet_from_base(sc: Scenario, k: int, power: str, spacing_m: float) -> Scenario:
    """A K-vehicle scenario from a one-UAV one: vehicle 0 on the base's own start and end,
    vehicle i on the line offset by fleet_lane_offsets_m (to the left of start -> end), every
    vehicle at the base's altitude and speed, its power by `power` (FLEET_POWER_RULES); K = 1
    is the base itself, without `uavs:`. Validated (ScenarioError naming the key)."""
    if sc.uavs:
        raise ScenarioError("uavs: a fleet is built from a one-UAV scenario; this one already "
                            f"has {sc.k} vehicles")
    if isinstance(k, bool) or not isinstance(k, int) or k < 1:
        raise ScenarioError(f"fleet.k: must be a whole number >= 1, got {k!r}")
    if power not in FLEET_POWER_RULES:
        raise ScenarioError(f"fleet.power: must be one of {', '.join(FLEET_POWER_RULES)}, got "
                            f"{power!r}")
    if k == 1:
        return sc
    q0, qf = sc.q0_m, sc.qf_m
    length = float(np.linalg.norm(qf - q0))
    along = (qf - q0) / length if length > 0.0 else np.array([1.0, 0.0])
    left = np.array([-along[1], along[0]])
    cut_db = 10.0 * math.log10(k) if power == FLEET_POWER_SAME_TOTAL else 0.0
    uavs = [{"uav_start_m": (q0 + o * left).tolist(), "uav_end_m": (qf + o * left).tolist(),
             "uav_power_avg_dbm": sc.uav_power_avg_dbm - cut_db,
             "uav_power_peak_dbm": sc.uav_power_peak_dbm - cut_db}
            for o in fleet_lane_offsets_m(k, spacing_m)]
    return sc.replace(uavs=uavs)
# ---- end fleet ------------------------------------------------------------------------------


def validate(sc: Scenario) -> None:
    """Check the cross-field rules of MODEL.md section 1."""
    wa, wb = np.array(sc.alice_m), np.array(sc.bob_m)
    for key in ("alice_m", "bob_m"):
        if getattr(sc, key)[2] != 0.0:
            raise ScenarioError(f"{key}: ground nodes must have z = 0, got "
                                f"{getattr(sc, key)[2]!r}")
    focal = float(np.linalg.norm(wb - wa))
    if 2.0 * sc.ellipse_a_m <= focal:
        raise ScenarioError(
            f"ellipse_a_m: the coverage ellipse needs 2a > |bob_m - alice_m| = {focal:g} m, "
            f"got 2a = {2 * sc.ellipse_a_m:g} m")
    _validate_uav_power(sc)
    if sc.source_power_peak_dbm < sc.source_power_avg_dbm:
        raise ScenarioError(
            f"source_power_peak_dbm: peak power must be >= average power "
            f"({sc.source_power_avg_dbm:g} dBm), got {sc.source_power_peak_dbm:g} dBm")
    n = sc.flight_time_s / sc.slot_s
    if abs(n - round(n)) > 1e-9 * max(1.0, n) or round(n) < 2:
        raise ScenarioError(
            f"flight_time_s: must be a whole number (>= 2) of slots of slot_s = {sc.slot_s:g} s, "
            f"got {sc.flight_time_s:g} s")
    _validate_uav_path(sc)
    for i, e in enumerate(sc.eve_candidates_m):
        if e[2] != 0.0:
            raise ScenarioError(f"eve_candidates_m[{i}]: Eve is on the ground, z must be 0, got "
                                f"{e[2]!r}")
    _validate_sizes(sc)
    _validate_region(sc)
    prior.validate(sc)
    _validate_fleet(sc)


def _validate_uav_power(sc: Scenario) -> None:
    if sc.uav_power_peak_dbm < sc.uav_power_avg_dbm:
        raise ScenarioError(
            f"uav_power_peak_dbm: peak power must be >= average power "
            f"({sc.uav_power_avg_dbm:g} dBm), got {sc.uav_power_peak_dbm:g} dBm")


def _validate_uav_path(sc: Scenario) -> None:
    """Start and end inside the coverage ellipse, and the end in reach in time."""
    for key in ("uav_start_m", "uav_end_m"):
        slack = float(scenario_ellipse_slack_m(sc, np.array(getattr(sc, key), float)))
        s = 2.0 * sc.ellipse_a_m - slack
        if slack < -1e-9:
            raise ScenarioError(
                f"{key}: must lie inside the coverage ellipse (|q - w_a| + |q - w_b| <= 2a = "
                f"{2 * sc.ellipse_a_m:g} m at altitude_m), got {s:.6g} m")
    dist = float(np.linalg.norm(sc.qf_m - sc.q0_m))
    reach = sc.n_slots * sc.step_m
    if reach < dist:
        raise ScenarioError(
            f"flight_time_s: too short to fly |uav_end_m - uav_start_m| = {dist:g} m at "
            f"max_speed_mps = {sc.max_speed_mps:g} (needs >= {dist / sc.max_speed_mps:g} s), "
            f"got {sc.flight_time_s:g} s")


def _validate_vehicle(sc: Scenario) -> None:
    """The per-UAV rules of one vehicle's own scenario."""
    _validate_uav_power(sc)
    _validate_uav_path(sc)


def _validate_sizes(sc: Scenario) -> None:
    """Refuse sizes that cannot fit, naming the size they imply."""
    if sc.n_slots > MAX_SLOTS:
        raise ScenarioError(
            f"slot_s: {sc.slot_s:g} s over flight_time_s = {sc.flight_time_s:g} s gives "
            f"{sc.n_slots} slots; at most {MAX_SLOTS} fit")
    if sc.opt_sample_points > MAX_OPT_SAMPLE_POINTS:
        raise ScenarioError(f"opt_sample_points: at most {MAX_OPT_SAMPLE_POINTS} fit, "
                            f"got {sc.opt_sample_points}")
    size = RegionGeometry.of(sc).lattice_size(sc.eval_grid_spacing_m)
    if size > MAX_LATTICE_POINTS:
        raise ScenarioError(
            f"eval_grid_spacing_m: a {sc.eval_grid_spacing_m:g} m grid over the coverage ellipse "
            f"has {size:.3g} points; at most {MAX_LATTICE_POINTS} fit")


def _validate_region(sc: Scenario) -> None:
    """Eve's region must be a real area, and every candidate must lie in the ellipse."""
    geo = RegionGeometry.of(sc)
    share = geo.region_share()
    if share < MIN_REGION_SHARE:
        key = "guard_alice_m" if sc.guard_alice_m >= sc.guard_bob_m else "guard_bob_m"
        raise ScenarioError(
            f"{key}: the guard discs (guard_alice_m = {sc.guard_alice_m:g} m, guard_bob_m = "
            f"{sc.guard_bob_m:g} m) leave {100 * share:.2g} % of the coverage ellipse to Eve's "
            f"region; it needs >= {100 * MIN_REGION_SHARE:g} %")
    wa, wb = np.array(sc.alice_m[:2]), np.array(sc.bob_m[:2])
    for i, e in enumerate(sc.eve_candidates_m):
        p = np.array(e[:2])
        s = float(np.linalg.norm(p - wa) + np.linalg.norm(p - wb))
        if s > 2.0 * sc.ellipse_a_m + 1e-9:
            raise ScenarioError(
                f"eve_candidates_m[{i}]: must lie inside the coverage ellipse (|p - w_a| + "
                f"|p - w_b| <= 2a = {2 * sc.ellipse_a_m:g} m), got {s:.6g} m")


def scenario_warnings(sc: Scenario) -> list[str]:
    """Legitimate but unusual inputs, one line each (the CLI prints them after a run)."""
    def outside(s: Scenario) -> list[tuple[int, tuple[float, ...]]]:
        geo = RegionGeometry.of(s)
        return [(i, tuple(e[:2])) for i, e in enumerate(s.eve_candidates_m)
                if not geo.contains(np.array(e[:2]))]

    # Table I's own candidate 2 lies in Bob's guard disc: the paper's choice, no news to warn of
    shipped = {e for _, e in outside(Scenario())}
    return [f"eve_candidates_m[{i}]: ({e[0]:g}, {e[1]:g}) lies inside a guard disc, outside "
            "Eve's region (allowed: it is still evaluated)"
            for i, e in outside(sc) if e not in shipped]


def load_scenario(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None
                  ) -> Scenario:
    """Load and validate a scenario file; `None` means the Table I defaults."""
    data: dict[str, Any] = {}
    if path is not None:
        p = Path(path)
        loaded = read_yaml(p, ScenarioError, "scenario")
        if loaded is None:
            loaded = {}
        if not isinstance(loaded, dict):
            raise ScenarioError(f"scenario: {p} must hold a mapping of keys, got "
                                f"{type(loaded).__name__}")
        data.update(loaded)
    if overrides:
        data.update({k: v for k, v in overrides.items() if v is not None})
    return scenario_from_mapping(data)
