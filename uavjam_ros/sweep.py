"""Sweeps: a grid of scenarios and objectives, each point a plan file and a row of metrics.

A sweep file (`config/sweeps/*.yaml`) names a base scenario and a list of groups; each group
sets some scenario keys, varies others over a Cartesian grid (flight time, y_e, altitude,
speed, beta0, ...), and lists the methods to run at every grid value: the solver's objectives
(`expected`, `worst`, `known`, `paper`) and the baselines (`straight`, `hover`). `known` and
`hover` need an Eve position and expand over the scenario's Eve candidates (`eve: all`, or a
list of indices). A group with `bound: true` also certifies each plan (`bound.attach`: an
upper bound on what any feasible plan reaches, issue 17): the plan file's `metrics.bound` and
the rows' `bound_*` columns.

Every point is identified by a SHA-256 over every resolved input (the scenario dict, the
method, Eve's position, whether exact ergodic metrics are wanted, the solver's version and
config, and a digest of the library's source): `OUT/points/<key>.json` is its cached result
and `OUT/plans/<key>.plan.json` its plan. A point file is written atomically after its plan,
so an interrupted sweep loses at most the points in flight, and a rerun computes only the
points whose key has no valid result. A point file carries a SHA-256 `digest` over its
content (and the plan file's): an entry edited or damaged is computed again, and said so on
stderr. Points with the same key in two groups run once.

The rows (`OUT/rows.csv`, `OUT/rows.json`) are in grid order and hold no wall times (those
go to `OUT/timings.csv`), and floats are written with `repr` (shortest round trip), so a
sweep gives byte-identical rows whether it ran serially, on a process pool or on Dask.
"""
from __future__ import annotations

import concurrent.futures as cf
import csv
import dataclasses
import hashlib
import io
import itertools
import json
import math
import multiprocessing as mp
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np
from tqdm import tqdm

from . import __version__, objectives
from .errors import UsageError
from .objectives import Objective
from .planfile import atomic_write_text, plan_from_dict, write_plan
from .resources import default_file
from .scenario import (DEFAULT_SCENARIO_PATH, FIELD_NAMES, FLEET_POWER_RULES, ScenarioError,
                       field_value, fleet_from_base, load_scenario, scenario_from_mapping)
from .yamlfile import read_yaml

SWEEP_SCHEMA = "uavjam.sweep/1"
POINT_SCHEMA = "uavjam.sweep-point/1"
#: The methods a group may list are the objectives (objectives.ALL); those that need an Eve
#: position (objectives.NEEDS_EVE) expand to one point per Eve candidate.
METHODS = objectives.ALL
PACKAGE_DIR = Path(__file__).resolve().parent
SWEEPS_DIR = default_file("sweeps")
#: Parts of the package that do not change a point's numbers (adapters, drawing, and this
#: module, whose part in a point's result is `compute_point`, versioned by COMPUTE_VERSION).
_NOT_NUMERICS = {"cli.py", "errors.py", "figures.py", "report.py", "resources.py", "sweep.py"}
#: Bump when `compute_point` changes what it computes or stores: it is part of every key.
COMPUTE_VERSION = 3
_NOT_NUMERICS_DIRS = {"commands", "nodes", "mavlink", "__pycache__"}

#: Scenario keys that rows always carry (the axes of the paper's figures).
AXIS_KEYS = ("flight_time_s", "slot_s", "altitude_m", "max_speed_mps", "beta0_db",
             "eve_mean_gain_db", "alpha", "s_min")

ROW_COLUMNS = (
    "index", "group", "point_id", "method", "eve_index", "eve_x_m", "eve_y_m",
    *AXIS_KEYS, "n_slots", "status", "message",
    "objective_bps_hz", "expected_bps_hz", "worst_bps_hz", "positive_share",
    "cvar_bps_hz", "coverage", "unprotectable_share",
    "bob_rate_mean_bps_hz", "paper_model_bps_hz",
    "secrecy_at_eve0_bps_hz", "secrecy_at_eve1_bps_hz", "secrecy_at_eve2_bps_hz",
    "secrecy_at_eve3_bps_hz",
    "exact_expected_bps_hz", "exact_worst_bps_hz",
    "source_power_mean_w", "source_power_max_w", "jam_power_mean_w", "jam_power_max_w",
    "iterations", "converged", "success", "eval_points", "plan_file", "key",
    "bound_objective", "bound_bps_hz", "bound_share",  # ---- bound (issue 17) ----
    # ---- fleet (issue 18): K vehicles and a fleet group's power rule; for K > 1 the
    # jam_power_* columns are of the fleet's total jamming (summed over the vehicles) ----
    "n_uavs", "fleet_power",
)
TIMING_COLUMNS = ("index", "group", "point_id", "key", "status", "from_cache", "solve_s",
                  "eval_s", "compute_s", "iterations")


# ---- the grid ----------------------------------------------------------------------------------
#: A fleet group's default lateral spacing of the vehicles' lines (3 x MODEL.md section 8's
#: default separation_m of 20 m; bench/fleet_quality.py's lines).
FLEET_SPACING_M = 60.0


@dataclass(frozen=True)
class FleetSpec:
    """A group's `fleet:` block: K vehicles made from the base (scenario.fleet_from_base), for
    each K and power rule (scenario.FLEET_POWER_RULES), lines `spacing_m` apart."""

    k: tuple[int, ...]
    power: tuple[str, ...]
    spacing_m: float = FLEET_SPACING_M


@dataclass(frozen=True)
class GroupSpec:
    name: str
    about: str
    set: dict[str, Any]
    vary: dict[str, list[Any]]
    methods: tuple[str, ...]
    eve: tuple[int, ...] | None          # None: every candidate
    exact: bool
    bound: bool = False                  # certify each plan (bound.attach; issue 17)
    fleet: FleetSpec | None = None       # K vehicles made from the base (issue 18)


@dataclass(frozen=True)
class SweepSpec:
    name: str
    description: str
    scenario_path: Path | None
    base: dict[str, Any]
    groups: tuple[GroupSpec, ...]
    source: str                          # the file it came from ("" if built in code)
    workers_hint: int | None = None


@dataclass
class Point:
    """One run: a resolved scenario and a method (with Eve for `known`/`hover`)."""

    index: int
    group: str
    point_id: str                        # readable, unique within the sweep
    method: str
    eve_index: int | None
    eve_m: list[float] | None
    axes: dict[str, Any]                 # the varied values of this grid point
    scenario: dict[str, Any] | None      # resolved; None when the inputs are infeasible
    inputs: dict[str, Any]               # the overrides that made it (for infeasible rows)
    exact: bool
    infeasible: str | None = None        # the ScenarioError, if any
    key: str = ""
    bound: bool = False                  # certify the plan (the bound_* columns)

    def task(self) -> dict[str, Any]:
        """What a worker needs (plain JSON values, so any backend can ship it)."""
        return {"key": self.key, "method": self.method, "eve_index": self.eve_index,
                "eve_m": self.eve_m, "scenario": self.scenario, "exact": self.exact,
                "bound": self.bound}


def _as_list(key: str, v: Any) -> list[Any]:
    if isinstance(v, list) and v:
        return v
    if isinstance(v, (int, float, str)) and not isinstance(v, bool):
        return [v]
    raise UsageError(f"{key}: must be a non-empty list of values, got {v!r}")


def _mapping(key: str, v: Any) -> dict[str, Any]:
    if v is None:
        return {}
    if not isinstance(v, dict):
        raise UsageError(f"{key}: must be a mapping of scenario keys, got {v!r}")
    for k in v:
        if k not in FIELD_NAMES:
            raise UsageError(f"{key}.{k}: unknown scenario key")
    return dict(v)


def _check_values(key: str, values: Mapping[str, Any], listed: bool) -> None:
    """Each value on its own must be a valid scenario value (NaN, inf, text: refused here,
    not turned into rows that say 'infeasible')."""
    for k, v in values.items():
        for i, x in enumerate(v if listed else [v]):
            try:
                field_value(k, x)
            except ScenarioError as e:
                where = f"{key}.{k}[{i}]" if listed else f"{key}.{k}"
                raise UsageError(f"{where}: {str(e).split(': ', 1)[-1]}") from None


def _flag(where: str, g: Mapping[str, Any], key: str) -> bool:
    """A group's true/false key (false when left out)."""
    v = g.get(key, False)
    if not isinstance(v, bool):
        raise UsageError(f"{where}.{key}: must be true or false, got {v!r}")
    return v


def _fleet_spec(gk: str, v: Any, gset: Mapping[str, Any], vary: Mapping[str, Any]
                ) -> FleetSpec | None:
    """A group's `fleet:` block ({k: [...], power: [...], spacing_m: ...}), checked."""
    if v is None:
        return None
    where = f"{gk}.fleet"
    if not isinstance(v, dict):
        raise UsageError(f"{where}: must be a mapping with k, power and spacing_m, got {v!r}")
    for key in v:
        if key not in ("k", "power", "spacing_m"):
            raise UsageError(f"{where}.{key}: unknown key (known: k, power, spacing_m)")
    if "uavs" in gset or "uavs" in vary:
        raise UsageError(f"{where}: a fleet group makes its own uavs: list; do not set uavs too")
    ks = _as_list(f"{where}.k", v.get("k", [1]))
    if not all(isinstance(k, int) and not isinstance(k, bool) and k >= 1 for k in ks):
        raise UsageError(f"{where}.k: must be a list of whole numbers >= 1, got {ks!r}")
    power = _as_list(f"{where}.power", v.get("power", list(FLEET_POWER_RULES)))
    for p in power:
        if p not in FLEET_POWER_RULES:
            raise UsageError(f"{where}.power: unknown rule {p!r} (known: "
                             f"{', '.join(FLEET_POWER_RULES)})")
    sp = v.get("spacing_m", FLEET_SPACING_M)
    if isinstance(sp, bool) or not isinstance(sp, (int, float)) or not 0 < sp < math.inf:
        raise UsageError(f"{where}.spacing_m: must be a number > 0 (metres), got {sp!r}")
    return FleetSpec(tuple(dict.fromkeys(ks)), tuple(dict.fromkeys(power)), float(sp))


def parse_sweep(data: Any, *, source: str = "", base_dir: Path | None = None) -> SweepSpec:
    """Validate a decoded sweep file; problems are one-line UsageErrors naming the key."""
    where = source or "sweep"
    if not isinstance(data, dict):
        raise UsageError(f"{where}: must hold a mapping with name, groups, ...")
    known = {"name", "description", "scenario", "base", "groups", "workers"}
    for k in data:
        if k not in known:
            raise UsageError(f"{where}: {k}: unknown key (known: {', '.join(sorted(known))})")
    name = data.get("name") or (Path(source).stem if source else "sweep")
    if not isinstance(name, str) or not name.replace("-", "").replace("_", "").isalnum():
        raise UsageError(f"{where}: name: must be a word (letters, digits, - and _), got {name!r}")
    scen = data.get("scenario")
    scenario_path: Path | None = None
    if scen is not None:
        if not isinstance(scen, str):
            raise UsageError(f"{where}: scenario: must be a path, got {scen!r}")
        p = Path(scen)
        if not p.is_absolute() and base_dir is not None:
            p = (base_dir / p).resolve()
        scenario_path = p
    groups_raw = data.get("groups")
    if not isinstance(groups_raw, list) or not groups_raw:
        raise UsageError(f"{where}: groups: must be a non-empty list")
    groups = []
    seen = set()
    for gi, g in enumerate(groups_raw):
        gk = f"{where}: groups[{gi}]"
        if not isinstance(g, dict):
            raise UsageError(f"{gk}: must be a mapping")
        gknown = {"name", "about", "set", "vary", "methods", "eve", "exact", "bound", "fleet"}
        for k in g:
            if k not in gknown:
                raise UsageError(f"{gk}.{k}: unknown key (known: {', '.join(sorted(gknown))})")
        gname = g.get("name", f"group{gi}")
        if not isinstance(gname, str) or not gname or gname in seen:
            raise UsageError(f"{gk}.name: must be a unique non-empty string, got {gname!r}")
        seen.add(gname)
        vary_raw = _mapping(f"{gk}.vary", g.get("vary"))
        vary = {k: _as_list(f"{gk}.vary.{k}", v) for k, v in vary_raw.items()}
        _check_values(f"{gk}.vary", vary, listed=True)
        methods = g.get("methods", [Objective.EXPECTED.value])
        if isinstance(methods, str):
            methods = [methods]
        if not isinstance(methods, list) or not methods:
            raise UsageError(f"{gk}.methods: must be a non-empty list of {', '.join(METHODS)}")
        for m in methods:
            if m not in METHODS:
                raise UsageError(f"{gk}.methods: unknown method {m!r} (known: "
                                 f"{', '.join(METHODS)})")
        eve = g.get("eve", "all")
        if eve == "all" or eve is None:
            eve_t = None
        else:
            eve_l = _as_list(f"{gk}.eve", eve)
            if not all(isinstance(i, int) and not isinstance(i, bool) and i >= 0 for i in eve_l):
                raise UsageError(f"{gk}.eve: must be 'all' or a list of candidate indices, got "
                                 f"{eve!r}")
            eve_t = tuple(eve_l)
        exact, cert = _flag(gk, g, "exact"), _flag(gk, g, "bound")  # bound: issue 17
        about = g.get("about", "")
        gset = _mapping(f"{gk}.set", g.get("set"))
        _check_values(f"{gk}.set", gset, listed=False)
        fleet = _fleet_spec(gk, g.get("fleet"), gset, vary)
        groups.append(GroupSpec(gname, str(about), gset, vary,
                                tuple(dict.fromkeys(methods)), eve_t, exact, cert, fleet))
    workers = data.get("workers")
    if workers is not None and (not isinstance(workers, int) or workers < 1):
        raise UsageError(f"{where}: workers: must be a whole number >= 1, got {workers!r}")
    base = _mapping(f"{where}: base", data.get("base"))
    _check_values(f"{where}: base", base, listed=False)
    if scenario_path is not None:  # missing or unreadable: an error, not rows of 'infeasible'
        scen_data = read_yaml(scenario_path, UsageError, f"{where}: scenario")
        if scen_data is not None and not isinstance(scen_data, dict):
            raise UsageError(f"{where}: scenario: {scenario_path} must hold a mapping of keys")
    return SweepSpec(name, str(data.get("description", "")), scenario_path,
                     base, tuple(groups), source, workers)


def load_sweep(path: str | Path) -> SweepSpec:
    """Read a sweep YAML file (a bare name means `config/sweeps/<name>.yaml`)."""
    p = Path(path)
    if not p.exists() and not p.suffix and (SWEEPS_DIR / f"{p}.yaml").exists():
        p = SWEEPS_DIR / f"{p}.yaml"
    data = read_yaml(p, UsageError, "sweep")
    return parse_sweep(data, source=str(p), base_dir=p.resolve().parent)


def _fmt_axis(v: Any) -> str:
    if isinstance(v, float) and v == int(v):
        return str(int(v))
    return str(v)


def _fleet_axes(g: GroupSpec) -> list[dict[str, Any]]:
    """A group's fleet grid values ({k, power}, K-major), or one empty entry."""
    if g.fleet is None:
        return [{}]
    return [{"k": k, "power": p} for k in g.fleet.k for p in g.fleet.power]


def expand(spec: SweepSpec) -> list[Point]:
    """Every point of the grid, in a fixed order: groups, grid values (a fleet group's K and
    power rule last), methods, Eve."""
    points: list[Point] = []
    base_path = spec.scenario_path if spec.scenario_path is not None else DEFAULT_SCENARIO_PATH
    for g in spec.groups:
        keys = list(g.vary)
        combos = list(itertools.product(*(g.vary[k] for k in keys))) if keys else [()]
        for combo, fl in itertools.product(combos, _fleet_axes(g)):
            axes = {**dict(zip(keys, combo)), **fl}
            inputs = {**spec.base, **g.set, **dict(zip(keys, combo))}
            try:
                sc = load_scenario(base_path, inputs)
                if fl:
                    sc = fleet_from_base(sc, fl["k"], fl["power"], g.fleet.spacing_m)
                scen, infeasible = sc.to_dict(), None
                cands = [list(map(float, e)) for e in sc.eve_candidates_m]
            except ScenarioError as e:
                scen, infeasible, cands = None, str(e), []
                try:  # still name the candidates when only the geometry is infeasible
                    cands = [list(map(float, e))
                             for e in load_scenario(base_path).eve_candidates_m]
                except ScenarioError:
                    pass
            if fl:  # the key of an infeasible point names its fleet too
                inputs["fleet"] = {**fl, "spacing_m": g.fleet.spacing_m}
            label = ",".join(f"{k}={_fmt_axis(v)}" for k, v in axes.items())
            for m in g.methods:
                if objectives.needs_eve(m):
                    idx = list(range(len(cands))) if g.eve is None else list(g.eve)
                    for i in idx:
                        if i >= len(cands) and scen is not None:
                            raise UsageError(f"{spec.source or 'sweep'}: group {g.name}: eve "
                                             "index "
                                             f"{i} but the scenario has {len(cands)} candidates")
                        eve_m = cands[i] if i < len(cands) else None
                        pid = f"{g.name}/{m}-eve{i}" + (f"/{label}" if label else "")
                        points.append(Point(len(points), g.name, pid, m, i, eve_m, axes, scen,
                                            inputs, g.exact, infeasible, bound=g.bound))
                else:
                    pid = f"{g.name}/{m}" + (f"/{label}" if label else "")
                    points.append(Point(len(points), g.name, pid, m, None, None, axes, scen,
                                        inputs, g.exact, infeasible, bound=g.bound))
    fp = fingerprint()
    for p in points:
        p.key = point_key(p, fp)
    return points


# ---- cache keys ---------------------------------------------------------------------------------
def canonical_json(obj: Any) -> str:
    """JSON with sorted keys and repr floats: equal inputs give equal text."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def code_version() -> str:
    """The package version and a digest of every source file that shapes a point's numbers."""
    h = hashlib.sha256()
    for path in sorted(PACKAGE_DIR.rglob("*.py")):
        rel = path.relative_to(PACKAGE_DIR)
        if rel.parts[0] in _NOT_NUMERICS_DIRS or (len(rel.parts) == 1
                                                  and rel.name in _NOT_NUMERICS):
            continue
        h.update(str(rel).encode() + b"\0" + path.read_bytes() + b"\0")
    return f"uavjam_ros {__version__} src:{h.hexdigest()[:20]}"


def solver_config() -> dict[str, Any]:
    """The solver's version and fixed settings (solver.settings), as plain JSON values."""
    from . import solver  # the solver (clarabel, scipy.sparse) only when points are keyed

    return json.loads(json.dumps(solver.settings(), sort_keys=True))


def fingerprint() -> dict[str, Any]:
    return {"code": code_version(), "solver": solver_config(), "schema": POINT_SCHEMA,
            "compute": COMPUTE_VERSION}


def point_key(p: Point, fp: Mapping[str, Any] | None = None) -> str:
    ident = {"scenario": p.scenario, "inputs": p.inputs if p.scenario is None else None,
             "method": p.method, "eve_m": p.eve_m, "exact": p.exact,
             "fingerprint": dict(fp or fingerprint())}
    if p.bound:  # only then, so the keys of points without a bound do not change
        ident["bound"] = True
    return hashlib.sha256(canonical_json(ident).encode()).hexdigest()


# ---- one point (runs in a worker: pure function of the task) ------------------------------------
def compute_point(task: Mapping[str, Any]) -> dict[str, Any]:
    """Make the plan (planning.make_plan), return the plan dict, metrics and timings."""
    from .planning import make_plan  # the solver only in a worker that computes points
    t0 = time.perf_counter()
    sc = scenario_from_mapping(task["scenario"])
    method = task["method"]
    eve_xy = None if task.get("eve_m") is None else np.array(task["eve_m"][:2], float)
    try:
        out = make_plan(sc, method, eve_xy_m=eve_xy, exact_metrics=bool(task.get("exact")))
        if not out.feasible:
            raise RuntimeError(out.message)
    except Exception as e:  # a failed point is a row saying so, not a failed sweep
        msg = " ".join(f"{type(e).__name__}: {e}".split())
        return {"key": task["key"], "status": "error", "message": msg[:500],
                "plan": None, "metrics": None,
                "info": {"iterations": None, "converged": None, "success": None},
                "timing": {"solve_s": time.perf_counter() - t0, "eval_s": 0.0}}
    plan = out.plan
    if method in objectives.NEEDS_EVE:
        plan.extra.setdefault("eve_m", list(task["eve_m"]))
    info = {"iterations": int(plan.iterations), "converged": bool(plan.converged),
            "success": bool(out.success), "message": out.message,
            "objective_bps_hz": out.metrics.objective_bps_hz}
    solve_s = float(plan.solve_s)
    pd = plan.to_dict()
    pd["metrics"] = plan.metrics
    if task.get("bound"):  # ---- bound (issue 17): the certificate in the plan's metrics ----
        from .bound import attach_cached

        t1 = time.perf_counter()
        attach_cached(plan, pd["metrics"])
        info["bound_s"] = time.perf_counter() - t1
    return {"key": task["key"], "status": "ok", "message": out.message, "plan": pd,
            "metrics": plan.metrics, "info": info,
            "timing": {"solve_s": solve_s,
                       "eval_s": max(0.0, time.perf_counter() - t0 - solve_s)}}


def _num(v: Any) -> Any:
    return None if v is None else float(v)


def make_row(p: Point, result: Mapping[str, Any] | None, plan_file: str | None) -> dict[str, Any]:
    """The point's row: inputs, status, metrics (no wall times, so rows are reproducible)."""
    sc = p.scenario or {}
    axes_src = {**p.inputs, **sc}
    row: dict[str, Any] = {c: None for c in ROW_COLUMNS}
    row.update(index=p.index, group=p.group, point_id=p.point_id, method=p.method,
               eve_index=p.eve_index, key=p.key,
               eve_x_m=None if p.eve_m is None else float(p.eve_m[0]),
               eve_y_m=None if p.eve_m is None else float(p.eve_m[1]))
    for k in AXIS_KEYS:
        v = axes_src.get(k)
        row[k] = None if v is None else float(v)
    if p.scenario is not None:
        row["n_slots"] = int(round(sc["flight_time_s"] / sc["slot_s"]))
        row["n_uavs"] = max(1, len(sc.get("uavs") or ()))
    row["fleet_power"] = p.axes.get("power")
    if p.infeasible is not None:
        row.update(status="infeasible", message=p.infeasible)
        return row
    if result is None:
        row.update(status="missing")
        return row
    row.update(status=result["status"], message=result.get("message", ""))
    info = result.get("info") or {}
    row.update(iterations=info.get("iterations"), converged=info.get("converged"),
               success=info.get("success"))
    m = result.get("metrics")
    if not m:
        return row
    row.update(objective_bps_hz=_num(m.get("objective_bps_hz")),
               expected_bps_hz=_num(m["expected_bps_hz"]), worst_bps_hz=_num(m["worst_bps_hz"]),
               positive_share=_num(m["positive_share"]),
               cvar_bps_hz=_num(m.get("cvar_bps_hz")), coverage=_num(m.get("coverage")),
               unprotectable_share=_num(m.get("unprotectable_share")),
               bob_rate_mean_bps_hz=_num(m["bob_rate_mean_bps_hz"]),
               paper_model_bps_hz=_num(m["paper_model_bps_hz"]),
               eval_points=int(m["evaluation_set"]["points"]), plan_file=plan_file)
    for i, c in enumerate(m.get("at_candidates", [])[:4]):
        row[f"secrecy_at_eve{i}_bps_hz"] = _num(c["secrecy_bps_hz"])
    ex = m.get("exact_ergodic")
    if ex:
        row.update(exact_expected_bps_hz=_num(ex["expected_bps_hz"]),
                   exact_worst_bps_hz=_num(ex["worst_bps_hz"]))
    b = m.get("bound")  # ---- bound (issue 17) ----
    if b:
        row.update(bound_objective=b["objective"], bound_bps_hz=_num(b["upper_bps_hz"]),
                   bound_share=_num(b["plan_share"]))
    slots = result["plan"]["slots"]
    pa = slots["source_power_w"]
    vehicles = result["plan"].get("vehicles")  # uavjam.plan/2: the fleet's total per slot
    pu = ([math.fsum(v) for v in zip(*(u["jam_power_w"] for u in vehicles))] if vehicles
          else slots["jam_power_w"])
    row.update(source_power_mean_w=math.fsum(pa) / len(pa), source_power_max_w=max(pa),
               jam_power_mean_w=math.fsum(pu) / len(pu), jam_power_max_w=max(pu))
    return row


# ---- files --------------------------------------------------------------------------------------
def fmt_cell(v: Any) -> str:
    """One CSV cell: floats as repr (round trip), booleans true/false, None empty."""
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def csv_text(columns: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow([fmt_cell(r.get(c)) for c in columns])
    return buf.getvalue()


def _plan_rel(key: str) -> str:
    return f"plans/{key[:20]}.plan.json"


def _point_path(out: Path, key: str) -> Path:
    return out / "points" / f"{key}.json"


def _record_digest(rec: Mapping[str, Any]) -> str:
    """SHA-256 over a point file's every field but the digest itself."""
    return hashlib.sha256(canonical_json({k: v for k, v in rec.items() if k != "digest"})
                          .encode()).hexdigest()


def load_cached(out: Path, p: Point, warn: Callable[[str], None] | None = None
                ) -> dict[str, Any] | None:
    """The cached result of a point, or None if missing, foreign or damaged (a damaged entry
    is reported to `warn`, default stderr, and will be computed again)."""
    path = _point_path(out, p.key)

    def bad(why: str) -> None:
        (warn or (lambda m: sys.stderr.write(m + "\n")))(
            f"sweep: cache entry {path.relative_to(out)} {why}; computing the point again")

    try:
        text = path.read_text()
    except FileNotFoundError:
        return None
    except (OSError, ValueError):
        return bad("cannot be read")
    try:
        d = json.loads(text)
    except (ValueError, RecursionError):
        return bad("is not valid JSON")
    if not isinstance(d, dict) or d.get("digest") != _record_digest(d):
        return bad("fails its digest (edited or damaged)")
    if d.get("schema") != POINT_SCHEMA or d.get("key") != p.key:
        return bad("belongs to another point")
    if d.get("task") != json.loads(canonical_json(p.task())):
        return bad("belongs to another task")
    res = d.get("result")
    if not isinstance(res, dict) or res.get("status") != "ok":
        return bad("holds no result")
    plan_path = out / str(d.get("plan_file", ""))
    try:
        text = plan_path.read_text()
    except (OSError, ValueError):
        return bad(f"names a plan file that cannot be read ({d.get('plan_file')})")
    if hashlib.sha256(text.encode()).hexdigest() != d.get("plan_sha256"):
        return bad(f"does not match its plan file {d.get('plan_file')} (edited or damaged)")
    res = dict(res)
    res["plan"] = json.loads(text)
    return res


def store_result(out: Path, p: Point, res: Mapping[str, Any]) -> str | None:
    """Write the plan (atomically, constraints checked) and then the point file."""
    if res.get("status") != "ok" or res.get("plan") is None:
        return None
    rel = _plan_rel(p.key)
    plan = plan_from_dict(res["plan"], rel)
    write_plan(out / rel, plan)  # checks the constraints again, writes atomically
    text = (out / rel).read_text()
    rec = {"schema": POINT_SCHEMA, "key": p.key, "point_id": p.point_id,
           "task": json.loads(canonical_json(p.task())), "fingerprint": fingerprint(),
           "plan_file": rel, "plan_sha256": hashlib.sha256(text.encode()).hexdigest(),
           "result": json.loads(canonical_json({k: v for k, v in res.items() if k != "plan"}))}
    rec["digest"] = _record_digest(rec)
    atomic_write_text(_point_path(out, p.key), json.dumps(rec, indent=1, allow_nan=False) + "\n")
    return rel


# ---- running ------------------------------------------------------------------------------------
@dataclass
class SweepResult:
    spec: SweepSpec
    out: Path
    points: list[Point]
    rows: list[dict[str, Any]]
    computed: list[str] = field(default_factory=list)   # keys computed in this run
    cached: list[str] = field(default_factory=list)     # keys served from the cache
    failed: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    backend: str = "serial"
    workers: int = 1
    plans: dict[str, dict[str, Any]] = field(default_factory=dict)  # key -> plan dict

    def plan(self, key: str) -> dict[str, Any] | None:
        if key not in self.plans:
            p = self.out / _plan_rel(key)
            self.plans[key] = json.loads(p.read_text()) if p.exists() else None
        return self.plans[key]


_METHOD_COST = {Objective.WORST: 8.0, Objective.CVAR: 8.0, Objective.COVERAGE: 5.0,
                Objective.EXPECTED: 3.0, Objective.KNOWN: 2.0,
                Objective.PAPER: 0.1, Objective.STRAIGHT: 0.05, Objective.HOVER: 0.05}


def _cost_estimate(p: Point) -> float:
    """Rough relative cost of a point, only to order the work (slots x method weight)."""
    sc = p.scenario or {}
    n = sc.get("flight_time_s", 1.0) / sc.get("slot_s", 1.0) * max(1, len(sc.get("uavs") or ()))
    return n * _METHOD_COST.get(p.method, 1.0) * (2.0 if p.exact else 1.0)


def _iter_pool(tasks: list[dict[str, Any]], workers: int):
    ctx = mp.get_context("spawn")  # a clean interpreter: no inherited locks or threads
    ex = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
    finished = False
    try:
        futs = [ex.submit(compute_point, t) for t in tasks]
        for f in cf.as_completed(futs):
            yield f.result()
        finished = True
    finally:
        if finished:
            ex.shutdown(wait=True)
        else:  # interrupted: drop the points in flight rather than wait for them
            procs = list(getattr(ex, "_processes", {}).values())
            ex.shutdown(wait=False, cancel_futures=True)
            for p in procs:
                if p.is_alive():
                    p.terminate()
            for p in procs:
                p.join(timeout=10)


def _iter_dask(tasks: list[dict[str, Any]], scheduler: Any):
    from distributed import Client, as_completed  # dask: only for a --scheduler run

    client = scheduler if hasattr(scheduler, "submit") else Client(scheduler, timeout="30s")
    try:
        futs = [client.submit(compute_point, t, key=f"uavjam-point-{t['key'][:24]}", pure=False)
                for t in tasks]
        try:
            for f in as_completed(futs):
                yield f.result()
        finally:
            for f in futs:
                f.cancel()
    finally:
        if client is not scheduler:
            client.close()


def _split_cached(points: list[Point], out: Path, recompute: bool,
                  only: Callable[[Point], bool] | None, log: Callable[[str], None] | None
                  ) -> tuple[dict[str, list[Point]], dict[str, dict[str, Any]], list[str],
                             list[Point]]:
    """The points by run key, the cached results, their keys, and one point per run to do."""
    by_key: dict[str, list[Point]] = {}
    for p in points:
        if p.infeasible is None:
            by_key.setdefault(p.key, []).append(p)
    results: dict[str, dict[str, Any]] = {}
    cached: list[str] = []
    todo: list[Point] = []
    for key, ps in by_key.items():
        hit = None if recompute else load_cached(out, ps[0], log)
        if hit is not None:
            results[key] = hit
            cached.append(key)
        elif only is None or any(only(p) for p in ps):
            todo.append(ps[0])
    return by_key, results, cached, todo


def _backend(spec: SweepSpec, scheduler: Any, workers: int | None, n_todo: int
             ) -> tuple[str, int]:
    """(backend, workers): dask with a scheduler, else serial for one worker or one task."""
    if scheduler is not None:
        return "dask", 0
    nw = int(workers or spec.workers_hint or os.cpu_count() or 1)
    if nw <= 1 or n_todo <= 1:
        return "serial", 1
    return "pool", nw


def run_sweep(spec: SweepSpec, out: str | Path, *, workers: int | None = None,
              scheduler: Any = None, progress: bool = True, recompute: bool = False,
              only: Callable[[Point], bool] | None = None,
              on_point: Callable[[Point, dict[str, Any]], None] | None = None,
              log: Callable[[str], None] | None = None) -> SweepResult:
    """Run (or resume) a sweep into `out`.

    workers: 1 runs in this process, > 1 on a process pool (default: all cores);
    scheduler: a `tcp://host:port` address (or a distributed Client) runs on Dask instead.
    recompute: ignore the cache and compute every point again.
    only: compute only the points it accepts (the others are reported as cached or missing).
    on_point(point, result): called in this process after each computed point is stored.
    """
    out = Path(out)
    t_start = time.perf_counter()
    points = expand(spec)
    by_key, results, cached, todo = _split_cached(points, out, recompute, only, log)
    backend, nw = _backend(spec, scheduler, workers, len(todo))
    # Longest first (a better finish on a pool); the rows keep grid order whatever the order.
    todo.sort(key=lambda p: -_cost_estimate(p))
    tasks = [p.task() for p in todo]
    out.mkdir(parents=True, exist_ok=True)
    computed: list[str] = []
    failed: list[str] = []
    bar = None
    if progress and todo:
        bar = tqdm(total=len(todo), file=sys.stderr, desc=f"sweep {spec.name} ({backend})",
                   unit="pt", dynamic_ncols=True)
    if log:
        log(f"sweep {spec.name}: {len(points)} points, {len(by_key)} distinct runs, "
            f"{len(cached)} cached, {len(todo)} to compute ({backend}"
            f"{'' if backend != 'pool' else f', {nw} workers'})")
    if not tasks:  # everything cached: do not even contact a cluster
        it: Iterable[dict[str, Any]] = iter(())
    elif backend == "serial":
        it = (compute_point(t) for t in tasks)
    elif backend == "pool":
        it = _iter_pool(tasks, min(nw, len(tasks)))
    else:
        it = _iter_dask(tasks, scheduler)
    first = {p.key: p for p in todo}
    timings: dict[str, dict[str, Any]] = {}
    try:
        for res in it:
            key = res["key"]
            p = first[key]
            store_result(out, p, res)
            results[key] = res
            (computed if res["status"] == "ok" else failed).append(key)
            timings[key] = dict(res.get("timing") or {}, from_cache=False)
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(p.point_id[-40:], refresh=False)
            if on_point is not None:
                on_point(p, res)
    finally:
        if bar is not None:
            bar.close()
        wall = time.perf_counter() - t_start
        rows = _write_outputs(spec, out, points, results, timings, cached, computed, failed,
                              wall, backend, nw)
    return SweepResult(spec, out, points, rows, computed, cached, failed, wall, backend, nw)


def _write_outputs(spec, out, points, results, timings, cached, computed, failed, wall,
                   backend, nw) -> list[dict[str, Any]]:
    rows = []
    trows = []
    for p in points:
        res = results.get(p.key) if p.infeasible is None else None
        plan_file = _plan_rel(p.key) if res is not None and res.get("status") == "ok" else None
        rows.append(make_row(p, res, plan_file))
        if res is not None:
            t = timings.get(p.key) or dict(res.get("timing") or {}, from_cache=True)
            solve_s, eval_s = float(t.get("solve_s", 0.0)), float(t.get("eval_s", 0.0))
            trows.append({"index": p.index, "group": p.group, "point_id": p.point_id,
                          "key": p.key, "status": res["status"],
                          "from_cache": bool(t.get("from_cache")), "solve_s": solve_s,
                          "eval_s": eval_s, "compute_s": solve_s + eval_s,
                          "iterations": (res.get("info") or {}).get("iterations")})
    rows_text = csv_text(ROW_COLUMNS, rows)
    atomic_write_text(out / "rows.csv", rows_text)
    atomic_write_text(out / "rows.json", json.dumps(rows, indent=0, allow_nan=False) + "\n")
    atomic_write_text(out / "timings.csv", csv_text(TIMING_COLUMNS, trows))
    meta = {"schema": SWEEP_SCHEMA, "name": spec.name, "description": spec.description,
            "source": spec.source,
            "scenario": str(spec.scenario_path or DEFAULT_SCENARIO_PATH),
            "base": spec.base, "fingerprint": fingerprint(),
            "groups": [dataclasses.asdict(g) for g in spec.groups],
            "points": len(points)}
    atomic_write_text(out / "sweep.json", json.dumps(meta, indent=1, default=list) + "\n")
    run = {"finished_unix": round(time.time(), 3), "backend": backend, "workers": nw,
           "points": len(points), "computed": len(computed), "cached": len(cached),
           "failed": len(failed),
           "missing": sum(1 for r in rows if r["status"] == "missing"),
           "wall_s": round(wall, 3),
           "compute_s_this_run": round(sum(float(t.get("solve_s", 0)) + float(t.get("eval_s", 0))
                                           for t in timings.values()), 3),
           "cores": os.cpu_count(),
           "load_avg_1min": round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None,
           "rows_sha256": hashlib.sha256(rows_text.encode()).hexdigest()[:16],
           "code": meta["fingerprint"]["code"]}
    with open(out / "runs.jsonl", "a") as f:
        f.write(json.dumps(run) + "\n")
    return rows


def read_rows(out: str | Path) -> list[dict[str, Any]]:
    """The rows of a finished sweep directory (as written: None for empty cells)."""
    p = Path(out) / "rows.json"
    try:
        return json.loads(p.read_text())
    except FileNotFoundError:
        raise UsageError(f"no sweep results in {out} (rows.json missing): run `uavjam sweep` "
                         "first") from None


def read_runs(out: str | Path) -> list[dict[str, Any]]:
    p = Path(out) / "runs.jsonl"
    if not p.exists():
        return []
    return [json.loads(line) for line in p.read_text().splitlines() if line.strip()]
