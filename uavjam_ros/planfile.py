"""The plan: its in-memory form, the `uavjam.plan/1` JSON file (MODEL.md section 7) and the
fleet's `uavjam.plan/2` (section 8), and the constraint check every plan passes before it is
returned, written or published.

A plan of K UAVs holds ``q_xy_m`` (K, N, 2) and ``jam_power_w`` (K, N); a one-UAV plan holds
them as (N, 2) and (N,), as it always did. Per vehicle, read ``plan.vehicles[k]`` (id, x_m,
y_m, z_m, q_xy_m, jam_power_w); ``plan.k`` is K; ``plan.vehicle_plan(k)`` is vehicle k alone
as a one-UAV plan (its own scenario, the shared P_a). K = 1 is written as `/1`, bit for bit
as before; a `/1` file reads as a one-vehicle plan.
"""
from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InfeasiblePlanError, PlanFileError, ScenarioError
from .geometry import fleet_separation_m, scenario_ellipse_slack_m
from .scenario import Scenario, scenario_from_mapping

SCHEMA = "uavjam.plan/1"
#: The fleet's schema (MODEL.md section 8), written when K > 1.
SCHEMA_FLEET = "uavjam.plan/2"
#: Per-vehicle slot keys of a `/2` file's `vehicles` entries.
VEHICLE_KEYS = ("x_m", "y_m", "z_m", "jam_power_w")
#: Constraint tolerances of MODEL.md section 6.
POS_TOL_M = 1e-6
POW_TOL_W = 1e-9
SLOT_KEYS = ("t_s", "x_m", "y_m", "z_m", "source_power_w", "jam_power_w")


#: The process umask, read once (os.umask can only be read by setting it).
_UMASK = os.umask(0o022)
os.umask(_UMASK)


@dataclass(frozen=True)
class VehicleSlots:
    """One vehicle's slots of a plan (views of the plan's arrays)."""

    id: str
    altitude_m: float
    q_xy_m: np.ndarray            # (N, 2)
    jam_power_w: np.ndarray       # (N,)

    @property
    def x_m(self) -> np.ndarray:
        return self.q_xy_m[:, 0]

    @property
    def y_m(self) -> np.ndarray:
        return self.q_xy_m[:, 1]

    @property
    def z_m(self) -> np.ndarray:
        return np.full(self.q_xy_m.shape[0], float(self.altitude_m))

    @property
    def q_xyz_m(self) -> np.ndarray:
        return np.column_stack([self.q_xy_m, self.z_m])


@dataclass
class Plan:
    """A flight plan: per-slot UAV position q[n] and powers, plus how it was made."""

    scenario: Scenario
    objective: str
    q_xy_m: np.ndarray            # (N, 2); q[n] at the end of slot n; (K, N, 2) for K > 1
    source_power_w: np.ndarray    # (N,) P_a[n], shared
    jam_power_w: np.ndarray       # (N,) P_u[n]; (K, N) for K > 1
    # The file's `metrics` object as it is stored: `Metrics.to_dict()` for a plan made here,
    # possibly partial in a foreign file; `metrics.Metrics.from_dict` reads it typed.
    metrics: dict[str, Any] = field(default_factory=dict)
    history: list[dict[str, Any]] = field(default_factory=list)
    converged: bool = True
    iterations: int = 0
    solve_s: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def n_slots(self) -> int:
        return int(np.shape(self.q_xy_m)[-2])

    # ---- fleet (MODEL.md section 8) -----------------------------------------------------
    @property
    def k(self) -> int:
        """The number of vehicles, K."""
        return int(np.shape(self.q_xy_m)[0]) if np.ndim(self.q_xy_m) == 3 else 1

    @property
    def fleet_q_xy_m(self) -> np.ndarray:
        """(K, N, 2) for every K."""
        return np.asarray(self.q_xy_m, float).reshape(self.k, self.n_slots, 2)

    @property
    def fleet_jam_power_w(self) -> np.ndarray:
        """(K, N) for every K."""
        return np.asarray(self.jam_power_w, float).reshape(self.k, self.n_slots)

    @property
    def vehicles(self) -> tuple[VehicleSlots, ...]:
        """Each vehicle's id and slots, in the scenario's order."""
        q, pu = self.fleet_q_xy_m, self.fleet_jam_power_w
        return tuple(VehicleSlots(u.id, float(u.altitude_m), q[i], pu[i])
                     for i, u in enumerate(self.scenario.fleet))

    def vehicle_plan(self, k: int) -> "Plan":
        """Vehicle k alone, as a one-UAV plan of its own scenario (P_a shared); the other
        vehicles' jamming is absent from it, so score the fleet from the fleet plan."""
        if self.k == 1 and k == 0:
            return self
        v = self.vehicles[k]
        return Plan(self.scenario.vehicle(k), self.objective, v.q_xy_m, self.source_power_w,
                    v.jam_power_w, converged=self.converged, iterations=self.iterations,
                    solve_s=self.solve_s, extra={"vehicle_id": v.id})
    # ---- end fleet ----------------------------------------------------------------------

    @property
    def slot_s(self) -> float:
        return self.scenario.slot_s

    @property
    def t_s(self) -> np.ndarray:
        """End time of each slot."""
        return self.slot_s * np.arange(1, self.n_slots + 1)

    @property
    def q_xyz_m(self) -> np.ndarray:
        """(N, 3); (K, N, 3) for K > 1."""
        if self.k > 1:
            return np.stack([v.q_xyz_m for v in self.vehicles])
        return np.column_stack([self.q_xy_m, np.full(self.n_slots, self.scenario.altitude_m)])

    def to_dict(self) -> dict[str, Any]:
        if self.k > 1:
            return self._fleet_dict()
        d = {
            "schema": SCHEMA,
            "scenario": self.scenario.to_dict(),
            "objective": self.objective,
            "slot_s": self.slot_s,
            "slots": {
                "t_s": self.t_s.tolist(),
                "x_m": self.q_xy_m[:, 0].tolist(),
                "y_m": self.q_xy_m[:, 1].tolist(),
                "z_m": [float(self.scenario.altitude_m)] * self.n_slots,
                "source_power_w": np.asarray(self.source_power_w, float).tolist(),
                "jam_power_w": np.asarray(self.jam_power_w, float).tolist(),
            },
        }
        return self._with_record(d)

    def _with_record(self, d: dict[str, Any]) -> dict[str, Any]:
        """The fields after the slots, in the file's order, then the extra ones."""
        d.update({"metrics": _jsonable(self.metrics), "history": _jsonable(self.history),
                  "converged": bool(self.converged), "iterations": int(self.iterations),
                  "solve_s": float(self.solve_s)})
        for k, v in self.extra.items():
            d.setdefault(k, _jsonable(v))
        return d

    def _fleet_dict(self) -> dict[str, Any]:
        """The `uavjam.plan/2` form: shared slots, and each vehicle's in `vehicles`."""
        d = {
            "schema": SCHEMA_FLEET,
            "scenario": self.scenario.to_dict(),
            "objective": self.objective,
            "slot_s": self.slot_s,
            "slots": {"t_s": self.t_s.tolist(),
                      "source_power_w": np.asarray(self.source_power_w, float).tolist()},
            "vehicles": [{"id": v.id, "x_m": v.x_m.tolist(), "y_m": v.y_m.tolist(),
                          "z_m": v.z_m.tolist(), "jam_power_w": v.jam_power_w.tolist()}
                         for v in self.vehicles],
        }
        return self._with_record(d)


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return v.item()
    return v


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write a file so that readers see the old or the new content, never a partial one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp makes the file 0600; give it the mode a plain open() would have.
        os.chmod(tmp, 0o666 & ~_UMASK)
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def write_plan(path: str | Path, plan: Plan) -> None:
    """Check the constraints, then write the plan file atomically."""
    require_feasible(plan)
    atomic_write_text(path, json.dumps(plan.to_dict(), indent=1, allow_nan=False) + "\n")


def _only_numbers(values: list) -> bool:
    """Every slot entry a JSON number (not a string, a boolean or a list)."""
    return all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in values)


def _number_list(source: str, name: str, v: Any) -> np.ndarray:
    """A non-empty flat list of finite JSON numbers, as an array (names `name` if not)."""
    if not isinstance(v, list) or not v:
        raise PlanFileError(f"{source}: {name} must be a non-empty list of numbers")
    try:
        a = np.array(v, dtype=float)
    except (TypeError, ValueError):
        raise PlanFileError(f"{source}: {name} must hold only numbers") from None
    if a.ndim != 1:
        raise PlanFileError(f"{source}: {name} must be a flat list of numbers")
    if not _only_numbers(v):  # "1.5" and true would convert: refused like "x"
        raise PlanFileError(f"{source}: {name} must hold only numbers")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise PlanFileError(f"{source}: {name}[{bad[0]}] is not a finite number "
                            f"({a[bad[0]]})")
    return a


def _check_z(source: str, name: str, z: Any, n: int, altitude_m: float, what: str) -> None:
    """z_m, if given in full, must be the altitude in every slot."""
    if isinstance(z, list) and len(z) == n:
        if not _only_numbers(z):
            raise PlanFileError(f"{source}: {name} must hold only numbers")
        za = np.array(z, dtype=float)
        if not np.all(np.isfinite(za)):
            raise PlanFileError(f"{source}: {name} holds a value that is not finite")
        if np.max(np.abs(za - altitude_m)) > POS_TOL_M:
            raise PlanFileError(f"{source}: {name} must equal {what} "
                                f"({altitude_m:g} m) in every slot")


def _same_length(source: str, arrays: dict[str, np.ndarray], ref: str) -> int:
    n = len(arrays[ref])
    for k, a in arrays.items():
        if len(a) != n:
            raise PlanFileError(f"{source}: {k} has {len(a)} entries, {ref} has {n}")
    return n


def _fleet_slots(source: str, d: dict, slots: dict, sc: Scenario
                 ) -> tuple[dict[str, np.ndarray], list[Any]]:
    """A `/2` file's arrays: slots.source_power_w, and each vehicle's x_m, y_m, jam_power_w."""
    vehicles = d.get("vehicles")
    if not isinstance(vehicles, list) or not vehicles:
        raise PlanFileError(f"{source}: vehicles must be a non-empty list of objects with id, "
                            f"{', '.join(VEHICLE_KEYS)}")
    if len(vehicles) != sc.k:
        raise PlanFileError(f"{source}: vehicles has {len(vehicles)} entries, scenario.uavs "
                            f"describes {sc.k}")
    arrays = {"slots.source_power_w": _number_list(source, "slots.source_power_w",
                                                   slots.get("source_power_w"))}
    for i, (v, u) in enumerate(zip(vehicles, sc.fleet)):
        if not isinstance(v, dict):
            raise PlanFileError(f"{source}: vehicles[{i}] must be an object")
        if v.get("id", u.id) != u.id:
            raise PlanFileError(f"{source}: vehicles[{i}].id must be {u.id!r} (scenario.uavs"
                                f"[{i}].id), got {v.get('id')!r}")
        for k in ("x_m", "y_m", "jam_power_w"):
            name = f"vehicles[{i}].{k}"
            arrays[name] = _number_list(source, name, v.get(k))
    return arrays, vehicles


def plan_from_dict(d: Any, source: str = "plan") -> Plan:
    """Validate a decoded plan file (ours or anyone's; `/1` or `/2`) and build a Plan."""
    if not isinstance(d, dict):
        raise PlanFileError(f"{source}: not a JSON object")
    schema = d.get("schema")
    if schema not in (SCHEMA, SCHEMA_FLEET):
        raise PlanFileError(f"{source}: schema must be {SCHEMA!r} or {SCHEMA_FLEET!r}, got "
                            f"{schema!r}")
    try:
        sc = scenario_from_mapping(d.get("scenario") or {})
    except ScenarioError as e:
        raise PlanFileError(f"{source}: scenario.{e}") from None
    fleet = schema == SCHEMA_FLEET
    if not fleet and sc.k > 1:
        raise PlanFileError(f"{source}: scenario.uavs: a {SCHEMA} file holds one UAV; a fleet "
                            f"is a {SCHEMA_FLEET} file")
    slots = d.get("slots")
    if not isinstance(slots, dict):
        keys = ("t_s", "source_power_w") if fleet else SLOT_KEYS
        raise PlanFileError(f"{source}: slots must be an object with {', '.join(keys)}")
    if fleet:
        arrays, vehicles = _fleet_slots(source, d, slots, sc)
        n = _same_length(source, arrays, "slots.source_power_w")
    else:
        arrays = {f"slots.{k}": _number_list(source, f"slots.{k}", slots.get(k))
                  for k in ("x_m", "y_m", "source_power_w", "jam_power_w")}
        n = _same_length(source, arrays, "slots.x_m")
    slot_s = d.get("slot_s", sc.slot_s)
    if not isinstance(slot_s, (int, float)) or not math.isfinite(slot_s) or slot_s <= 0:
        raise PlanFileError(f"{source}: slot_s must be a positive number, got {slot_s!r}")
    if abs(slot_s - sc.slot_s) > 1e-12 or n != sc.n_slots:
        # A foreign plan may omit the scenario's timing: take it from the slots.
        try:
            sc = sc.replace(slot_s=float(slot_s), flight_time_s=float(slot_s) * n)
        except ScenarioError as e:
            raise PlanFileError(f"{source}: scenario.{e}") from None
    if fleet:
        for i, (v, u) in enumerate(zip(vehicles, sc.fleet)):
            _check_z(source, f"vehicles[{i}].z_m", v.get("z_m"), n, u.altitude_m,
                     f"scenario.uavs[{i}].altitude_m")
        q = np.stack([np.column_stack([arrays[f"vehicles[{i}].x_m"],
                                       arrays[f"vehicles[{i}].y_m"]]) for i in range(sc.k)])
        pu = np.stack([arrays[f"vehicles[{i}].jam_power_w"] for i in range(sc.k)])
        if sc.k == 1:
            q, pu = q[0], pu[0]
    else:
        _check_z(source, "slots.z_m", slots.get("z_m"), n, sc.altitude_m,
                 "scenario.altitude_m")
        q = np.column_stack([arrays["slots.x_m"], arrays["slots.y_m"]])
        pu = arrays["slots.jam_power_w"]
    known = {"schema", "scenario", "objective", "slot_s", "slots", "metrics", "history",
             "converged", "iterations", "solve_s"} | ({"vehicles"} if fleet else set())
    for k, types, what in (("metrics", dict, "an object"), ("history", list, "a list"),
                           ("converged", bool, "true or false"),
                           ("iterations", int, "a whole number"),
                           ("solve_s", (int, float), "a number")):
        v = d.get(k)
        if v is not None and (not isinstance(v, types)
                              or (isinstance(v, bool) and types is not bool)):
            raise PlanFileError(f"{source}: {k} must be {what}, got {type(v).__name__}")
    return Plan(
        scenario=sc,
        objective=str(d.get("objective", "unknown")),
        q_xy_m=q,
        source_power_w=arrays["slots.source_power_w"],
        jam_power_w=pu,
        metrics=d.get("metrics") or {},
        history=d.get("history") or [],
        converged=bool(d.get("converged", True)),
        iterations=int(d.get("iterations", 0) or 0),
        solve_s=float(d.get("solve_s", 0.0) or 0.0),
        extra={k: v for k, v in d.items() if k not in known},
    )


def read_plan(path: str | Path) -> Plan:
    """Read and validate a plan file; every problem is a one-line PlanFileError."""
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise PlanFileError(f"{p}: file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise PlanFileError(f"{p}: cannot read: {e}") from None

    def _no_constants(name: str) -> float:
        raise PlanFileError(f"{p}: holds {name}, which is not a number")

    try:
        d = json.loads(text, parse_constant=_no_constants)
    except RecursionError:
        raise PlanFileError(f"{p}: JSON nested too deeply") from None
    except json.JSONDecodeError as e:
        raise PlanFileError(f"{p}: not valid JSON (line {e.lineno}, column {e.colno}: "
                            f"{e.msg})") from None
    return plan_from_dict(d, str(p))


# ---- constraints (MODEL.md sections 1 and 6) -------------------------------------------------
@dataclass
class ConstraintReport:
    ok: bool
    violations: list[str]
    max_step_m: float
    max_ellipse_excess_m: float
    end_error_m: float
    #: The smallest 3-D distance between two vehicles in any slot (inf for one vehicle).
    min_separation_m: float = math.inf

    def __str__(self) -> str:
        return "all constraints hold" if self.ok else "; ".join(self.violations)


def check_constraints(sc: Scenario, q_xy_m: np.ndarray, source_power_w: np.ndarray,
                      jam_power_w: np.ndarray, *, start_xy_m: np.ndarray | None = None,
                      end_xy_m: np.ndarray | None = None) -> ConstraintReport:
    """Mobility, end point, ellipse, peak and average power limits (tol 1e-6 m, 1e-9 W)."""
    q = np.asarray(q_xy_m, float)
    pa = np.asarray(source_power_w, float)
    pu = np.asarray(jam_power_w, float)
    q0 = sc.q0_m if start_xy_m is None else np.asarray(start_xy_m, float)
    qf = sc.qf_m if end_xy_m is None else np.asarray(end_xy_m, float)
    v: list[str] = []
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(pa)) and np.all(np.isfinite(pu))):
        return ConstraintReport(False, ["plan holds non-finite values"], math.inf, math.inf,
                                math.inf)
    steps = np.linalg.norm(np.diff(np.vstack([q0, q]), axis=0), axis=1)
    max_step = float(steps.max()) if steps.size else 0.0
    if max_step > sc.step_m + POS_TOL_M:
        i = int(steps.argmax())
        v.append(f"speed: slot {i} moves {max_step:.9g} m > V*delta = {sc.step_m:g} m")
    end_err = float(np.linalg.norm(q[-1] - qf))
    if end_err > POS_TOL_M:
        v.append(f"end: q[N] is {end_err:.3g} m from qf")
    slack = scenario_ellipse_slack_m(sc, q)
    excess = float(np.max(-slack))
    if excess > POS_TOL_M:
        v.append(f"ellipse: slot {int(np.argmin(slack))} is {excess:.3g} m outside 2a")
    for name, p, peak, avg in (("source_power_w", pa, sc.source_power_peak_w,
                                sc.source_power_avg_w),
                               ("jam_power_w", pu, sc.uav_power_peak_w, sc.uav_power_avg_w)):
        if p.min() < -POW_TOL_W:
            v.append(f"{name}: negative power {p.min():.3g} W")
        if p.max() > peak + POW_TOL_W:
            v.append(f"{name}: peak {p.max():.9g} W > {peak:.9g} W")
        if p.mean() > avg + POW_TOL_W:
            v.append(f"{name}: average {p.mean():.9g} W > {avg:.9g} W")
    return ConstraintReport(not v, v, max_step, excess, end_err)


def check_fleet_constraints(sc: Scenario, q_xy_m: np.ndarray, source_power_w: np.ndarray,
                            jam_power_w: np.ndarray) -> ConstraintReport:
    """Every vehicle's constraints in its own scenario (names the vehicle), then the
    separation |q_k[n] - q_j[n]| >= separation_m in every slot (MODEL.md section 8).
    q_xy_m is (K, N, 2), jam_power_w (K, N)."""
    q, pu = np.asarray(q_xy_m, float), np.asarray(jam_power_w, float)
    reps = [check_constraints(sc.vehicle(k), q[k], source_power_w, pu[k]) for k in range(sc.k)]
    v = [f"{u.id}: {x}" for u, r in zip(sc.fleet, reps) for x in r.violations]
    sep = fleet_separation_m(q, [u.altitude_m for u in sc.fleet])
    min_sep = float(sep.min()) if np.all(np.isfinite(q)) else math.inf
    if min_sep < sc.separation_m - POS_TOL_M:
        v.append(f"separation: slot {int(sep.argmin())} has two vehicles {min_sep:.6g} m apart "
                 f"< separation_m = {sc.separation_m:g} m")
    return ConstraintReport(not v, v, max(r.max_step_m for r in reps),
                            max(r.max_ellipse_excess_m for r in reps),
                            max(r.end_error_m for r in reps), min_sep)


def check_plan(plan: Plan, **kw: Any) -> ConstraintReport:
    """check_constraints for one UAV, check_fleet_constraints for K > 1."""
    if plan.k > 1:
        return check_fleet_constraints(plan.scenario, plan.q_xy_m, plan.source_power_w,
                                       plan.jam_power_w)
    return check_constraints(plan.scenario, plan.q_xy_m, plan.source_power_w, plan.jam_power_w,
                             **kw)


def require_feasible(plan: Plan, **kw: Any) -> ConstraintReport:
    rep = check_plan(plan, **kw)
    if not rep.ok:
        raise InfeasiblePlanError(f"plan violates constraints: {rep}")
    return rep


#: Key of ``Plan.extra`` that holds the plan's id (the planner sets it when it accepts a plan).
PLAN_ID_KEY = "plan_id"


def plan_id_of(plan: Plan) -> str:
    """The plan's id: ``extra["plan_id"]`` if it carries one, else a stable content hash."""
    pid = plan.extra.get(PLAN_ID_KEY) if isinstance(plan.extra, dict) else None
    if isinstance(pid, str) and pid:
        return pid
    import hashlib  # ids only: `uavjam evaluate` never loads it (test_import_graph)

    h = hashlib.sha256()
    for a in (plan.q_xy_m, plan.source_power_w, plan.jam_power_w):
        h.update(np.ascontiguousarray(np.asarray(a, float)).tobytes())
    h.update(repr(plan.scenario.to_dict()).encode())
    return h.hexdigest()[:12]
