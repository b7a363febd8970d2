"""The plan: its in-memory form, the `uavjam.plan/1` JSON file (MODEL.md section 7), and the
constraint check every plan passes before it is returned, written or published.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InfeasiblePlanError, PlanFileError, ScenarioError
from .geometry import scenario_ellipse_slack_m
from .scenario import Scenario, scenario_from_mapping

SCHEMA = "uavjam.plan/1"
#: Constraint tolerances of MODEL.md section 6.
POS_TOL_M = 1e-6
POW_TOL_W = 1e-9
SLOT_KEYS = ("t_s", "x_m", "y_m", "z_m", "source_power_w", "jam_power_w")


#: The process umask, read once (os.umask can only be read by setting it).
_UMASK = os.umask(0o022)
os.umask(_UMASK)


@dataclass
class Plan:
    """A flight plan: per-slot UAV position q[n] and powers, plus how it was made."""

    scenario: Scenario
    objective: str
    q_xy_m: np.ndarray            # (N, 2); q[n] at the end of slot n
    source_power_w: np.ndarray    # (N,) P_a[n]
    jam_power_w: np.ndarray       # (N,) P_u[n]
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
        return int(self.q_xy_m.shape[0])

    @property
    def slot_s(self) -> float:
        return self.scenario.slot_s

    @property
    def t_s(self) -> np.ndarray:
        """End time of each slot."""
        return self.slot_s * np.arange(1, self.n_slots + 1)

    @property
    def q_xyz_m(self) -> np.ndarray:
        return np.column_stack([self.q_xy_m, np.full(self.n_slots, self.scenario.altitude_m)])

    def to_dict(self) -> dict[str, Any]:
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
            "metrics": _jsonable(self.metrics),
            "history": _jsonable(self.history),
            "converged": bool(self.converged),
            "iterations": int(self.iterations),
            "solve_s": float(self.solve_s),
        }
        for k, v in self.extra.items():
            d.setdefault(k, _jsonable(v))
        return d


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


def plan_from_dict(d: Any, source: str = "plan") -> Plan:
    """Validate a decoded plan file (ours or anyone's) and build a Plan from it."""
    if not isinstance(d, dict):
        raise PlanFileError(f"{source}: not a JSON object")
    schema = d.get("schema")
    if schema != SCHEMA:
        raise PlanFileError(f"{source}: schema must be {SCHEMA!r}, got {schema!r}")
    try:
        sc = scenario_from_mapping(d.get("scenario") or {})
    except ScenarioError as e:
        raise PlanFileError(f"{source}: scenario.{e}") from None
    slots = d.get("slots")
    if not isinstance(slots, dict):
        raise PlanFileError(f"{source}: slots must be an object with {', '.join(SLOT_KEYS)}")
    arrays = {}
    for k in ("x_m", "y_m", "source_power_w", "jam_power_w"):
        v = slots.get(k)
        if not isinstance(v, list) or not v:
            raise PlanFileError(f"{source}: slots.{k} must be a non-empty list of numbers")
        try:
            a = np.array(v, dtype=float)
        except (TypeError, ValueError):
            raise PlanFileError(f"{source}: slots.{k} must hold only numbers") from None
        if a.ndim != 1:
            raise PlanFileError(f"{source}: slots.{k} must be a flat list of numbers")
        if not _only_numbers(v):  # "1.5" and true would convert: refused like "x"
            raise PlanFileError(f"{source}: slots.{k} must hold only numbers")
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise PlanFileError(f"{source}: slots.{k}[{bad[0]}] is not a finite number "
                                f"({a[bad[0]]})")
        arrays[k] = a
    n = len(arrays["x_m"])
    for k, a in arrays.items():
        if len(a) != n:
            raise PlanFileError(f"{source}: slots.{k} has {len(a)} entries, slots.x_m has {n}")
    slot_s = d.get("slot_s", sc.slot_s)
    if not isinstance(slot_s, (int, float)) or not math.isfinite(slot_s) or slot_s <= 0:
        raise PlanFileError(f"{source}: slot_s must be a positive number, got {slot_s!r}")
    if abs(slot_s - sc.slot_s) > 1e-12 or n != sc.n_slots:
        # A foreign plan may omit the scenario's timing: take it from the slots.
        try:
            sc = sc.replace(slot_s=float(slot_s), flight_time_s=float(slot_s) * n)
        except ScenarioError as e:
            raise PlanFileError(f"{source}: scenario.{e}") from None
    z = slots.get("z_m")
    if isinstance(z, list) and len(z) == n:
        if not _only_numbers(z):
            raise PlanFileError(f"{source}: slots.z_m must hold only numbers")
        za = np.array(z, dtype=float)
        if not np.all(np.isfinite(za)):
            raise PlanFileError(f"{source}: slots.z_m holds a value that is not finite")
        if np.max(np.abs(za - sc.altitude_m)) > POS_TOL_M:
            raise PlanFileError(f"{source}: slots.z_m must equal scenario.altitude_m "
                                f"({sc.altitude_m:g} m) in every slot")
    known = {"schema", "scenario", "objective", "slot_s", "slots", "metrics", "history",
             "converged", "iterations", "solve_s"}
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
        q_xy_m=np.column_stack([arrays["x_m"], arrays["y_m"]]),
        source_power_w=arrays["source_power_w"],
        jam_power_w=arrays["jam_power_w"],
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


def require_feasible(plan: Plan, **kw: Any) -> ConstraintReport:
    rep = check_constraints(plan.scenario, plan.q_xy_m, plan.source_power_w, plan.jam_power_w,
                            **kw)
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
    h = hashlib.sha256()
    for a in (plan.q_xy_m, plan.source_power_w, plan.jam_power_w):
        h.update(np.ascontiguousarray(np.asarray(a, float)).tobytes())
    h.update(repr(plan.scenario.to_dict()).encode())
    return h.hexdigest()[:12]
