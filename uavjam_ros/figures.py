"""The paper's Figures 2 to 9 (and a secrecy map it lacks), redrawn from sweep results.

Every figure is a PNG with a CSV beside it that holds exactly the plotted series, in long
format (one row per plotted point, a `series` column, units in the column names). Plotting
goes through :class:`Recorder`, which draws a series and writes its CSV rows from the same
arrays, so the picture and the data cannot drift apart.

Figures read the groups of a sweep by name (see `config/sweeps/paper.yaml`):
`headline` (Table I, one flight time, every method), `flight_time`, `eve_gain`, `altitude`,
`speed`, `beta0`. A figure whose group is missing from the sweep is not drawn, and
`draw_all` says so.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from . import geometry
from .objectives import NEEDS_EVE, Objective
from .planfile import atomic_write_text
from .scenario import FLEET_POWER_K_TIMES, FLEET_POWER_SAME_TOTAL
from .sweep import csv_text

SECRECY_LABEL = "average secrecy rate (bits/s/Hz)"
AXIS_OF_GROUP = {"flight_time": ("flight_time_s", "flight time T (s)"),
                 "eve_gain": ("eve_mean_gain_db", "Eve's mean channel gain y_e (dB)"),
                 "altitude": ("altitude_m", "UAV altitude H (m)"),
                 "speed": ("max_speed_mps", "UAV maximum speed V (m/s)"),
                 "beta0": ("beta0_db", "reference SNR beta0 (dB)")}
METHOD_STYLE = {"expected": dict(color="tab:blue", marker="o"),
                "worst": dict(color="tab:orange", marker="s", linestyle="--",
                              markerfacecolor="none"),
                "paper": dict(color="tab:purple", marker="v"),
                "straight": dict(color="tab:gray", marker="x", linestyle="--"),
                "known": dict(color="tab:green", marker="^"),
                "cvar": dict(color="tab:red", marker="D"),
                "coverage": dict(color="tab:olive", marker="P"),
                "hover": dict(color="tab:brown", marker="d", linestyle=":")}
EVE_COLORS = ["tab:green", "tab:red", "tab:cyan", "tab:olive", "tab:pink", "tab:brown"]
METHOD_LABEL = {"expected": "optimized, expected over E (ours)",
                "worst": "optimized, worst case over E (ours)",
                "paper": "optimized, paper's objective (P1)",
                "straight": "straight line, constant power",
                "known": "optimized for a known Eve (JT&P)",
                "hover": "hover above a known Eve"}
GRID_NOTE = "consistent model, evaluation grid"
#: Panel titles and axis labels for row columns (the risk figures plot columns by name).
METRIC_TITLE = {"cvar_bps_hz": "CVaR_alpha: mean over the worst alpha share of E",
                "expected_bps_hz": "expected: mean over E",
                "worst_bps_hz": "worst case: minimum over E",
                "coverage": "coverage: share of E with secrecy >= s_min"}
AXIS_LABEL = {"alpha": "alpha (share of E the CVaR averages)",
              "s_min": "s_min (bits/s/Hz a point needs to count as covered)"}


def _mpl():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


@dataclass
class FigureOut:
    """A drawn figure: its files, what it shows and the CSV's shape."""

    name: str
    title: str
    png: Path
    csv: Path
    columns: tuple[str, ...]
    rows: int
    series: dict[str, int]             # series name -> number of plotted points
    caption: str = ""
    notes: list[str] = field(default_factory=list)


class Recorder:
    """Plots series and keeps their data rows for the CSV (one row per plotted point)."""

    def __init__(self, columns: Sequence[str]) -> None:
        self.columns = tuple(["series", *columns])
        self.rows: list[dict[str, Any]] = []
        self.series: dict[str, int] = {}

    def _add(self, series: str, cols: Mapping[str, Sequence[Any]], const: Mapping[str, Any]):
        n = len(next(iter(cols.values()))) if cols else 0
        for k in list(cols) + list(const):
            if k not in self.columns:
                raise KeyError(f"column {k!r} not declared for this figure")
        for i in range(n):
            r = {"series": series, **const}
            for k, v in cols.items():
                x = v[i]
                r[k] = None if x is None or (isinstance(x, float) and math.isnan(x)) else (
                    float(x) if isinstance(x, (float, np.floating, int, np.integer))
                    and not isinstance(x, bool) else x)
            self.rows.append(r)
        self.series[series] = self.series.get(series, 0) + n

    def line(self, ax, series: str, x_col: str, x, y_col: str, y, *, const=None, extra=None,
             label: str | None = None, **style):
        x, y = np.asarray(x, float), np.asarray(y, float)
        ax.plot(x, y, label=series if label is None else label, **style)
        cols = {x_col: list(x), y_col: list(y), **(extra or {})}
        self._add(series, cols, const or {})

    def line3d(self, ax, series, xs, ys, zs, *, const=None, extra=None, label=None, **style):
        ax.plot(xs, ys, zs, label=series if label is None else label, **style)
        self._add(series, {"x_m": list(map(float, xs)), "y_m": list(map(float, ys)),
                           "z_m": list(map(float, zs)), **(extra or {})}, const or {})

    def scatter(self, ax, series, x_col, x, y_col, y, *, c=None, c_col=None, const=None,
                label=None, **style):
        x, y = np.asarray(x, float), np.asarray(y, float)
        art = ax.scatter(x, y, c=c, label=series if label is None else label, **style)
        cols = {x_col: list(x), y_col: list(y)}
        if c_col is not None:
            cols[c_col] = list(np.asarray(c, float))
        self._add(series, cols, const or {})
        return art

    def record(self, series: str, cols: Mapping[str, Sequence[Any]], const=None) -> None:
        """Rows for something drawn by other means (e.g. markers off the data axis)."""
        self._add(series, cols, const or {})

    def save(self, fig, out_dir: Path, name: str, title: str, caption: str = "",
             notes: Sequence[str] = ()) -> FigureOut:
        out_dir.mkdir(parents=True, exist_ok=True)
        png, csvp = out_dir / f"{name}.png", out_dir / f"{name}.csv"
        tmp = out_dir / f".{name}.tmp.png"
        fig.savefig(tmp, dpi=110, metadata={"Software": None})
        tmp.replace(png)
        _mpl().close(fig)
        atomic_write_text(csvp, csv_text(self.columns, self.rows))
        return FigureOut(name, title, png, csvp, self.columns, len(self.rows),
                         dict(self.series), caption, list(notes))


# ---- data access --------------------------------------------------------------------------------
class SweepData:
    """Rows and plans of a finished sweep directory."""

    def __init__(self, sweep_dir: str | Path, only: Sequence[str] | None = None) -> None:
        import json

        from .sweep import read_rows

        self.dir = Path(sweep_dir)
        self.rows = [r for r in read_rows(self.dir) if only is None or r["group"] in only]
        meta = self.dir / "sweep.json"
        self.meta = json.loads(meta.read_text()) if meta.exists() else {}
        self._plans: dict[str, Any] = {}

    def group(self, name: str, method: str | None = None, eve_index: int | None = None,
              status: str | None = "ok") -> list[dict[str, Any]]:
        out = [r for r in self.rows if r["group"] == name
               and (method is None or r["method"] == method)
               and (eve_index is None or r["eve_index"] == eve_index)
               and (status is None or r["status"] == status)]
        return out

    def has(self, name: str) -> bool:
        return any(r["group"] == name for r in self.rows)

    def methods(self, name: str) -> list[str]:
        return list(dict.fromkeys(r["method"] for r in self.rows if r["group"] == name))

    def eve_indices(self, name: str) -> list[int]:
        return sorted({r["eve_index"] for r in self.rows
                       if r["group"] == name and r["eve_index"] is not None})

    def plan(self, row: Mapping[str, Any]):
        """The Plan object of a row (read and validated from its plan file)."""
        from .planfile import read_plan

        rel = row.get("plan_file")
        if not rel:
            return None
        if rel not in self._plans:
            self._plans[rel] = read_plan(self.dir / rel)
        return self._plans[rel]

    def plan_dict(self, row: Mapping[str, Any]) -> dict[str, Any] | None:
        import json

        rel = row.get("plan_file")
        return json.loads((self.dir / rel).read_text()) if rel else None

    def one(self, name: str, method: str, eve_index: int | None = None):
        rs = self.group(name, method, eve_index)
        return rs[0] if rs else None


def own_measure(r: Mapping[str, Any]) -> tuple[str, str]:
    """The measure a row's plan was optimized for: (row column, what it is)."""
    m = r["method"]
    if m in (Objective.KNOWN, Objective.HOVER):
        return f"secrecy_at_eve{r['eve_index']}_bps_hz", f"at Eve {r['eve_index']}"
    if m == Objective.WORST:
        return "worst_bps_hz", "worst case over E"
    if m == Objective.PAPER:
        return "paper_model_bps_hz", "paper model"
    if m == Objective.CVAR:
        return "cvar_bps_hz", "CVaR_alpha over E"
    if m == Objective.COVERAGE:
        return "coverage", "share of E with S >= s_min"
    return "expected_bps_hz", "expected over E"


def _sorted_by(rows: Iterable[Mapping[str, Any]], key: str) -> list[Mapping[str, Any]]:
    return sorted(rows, key=lambda r: (r[key] is None, r[key]))


def _eve_label(sc: Mapping[str, Any] | None, i: int,
               rows: Sequence[Mapping[str, Any]] = ()) -> str:
    for r in rows:
        if r.get("eve_index") == i and r.get("eve_x_m") is not None:
            return f"Eve {i} ({r['eve_x_m']:g}, {r['eve_y_m']:g})"
    return f"Eve {i}"


def _slot_note(rows: Sequence[Mapping[str, Any]]) -> str:
    slots = sorted({r["slot_s"] for r in rows if r.get("slot_s") is not None})
    return "slot " + "/".join(f"{s:g}" for s in slots) + " s" if slots else ""


# ---- Figure 2: convergence ----------------------------------------------------------------------
def _iteration_log_axis(ax) -> None:
    """Iterations on a symlog axis (linear to 10, then logarithmic) with ticks a reader can use:
    matplotlib's default leaves only 0 and 10^1."""
    from matplotlib.ticker import FixedLocator, NullFormatter, ScalarFormatter

    ax.set_xscale("symlog", linthresh=10, linscale=1.5)
    lo, hi = ax.get_xlim()
    ticks = [t for t in (0, 2, 4, 6, 8, 10, 20, 50, 100, 200, 500, 1000) if t <= max(hi, 10)]
    ax.xaxis.set_major_locator(FixedLocator(ticks))
    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlim(0, max(hi, 10))
    ax.set_xlabel("iteration (linear to 10, logarithmic beyond)")


def fig_convergence(d: SweepData, out: Path) -> FigureOut | None:
    if not (d.has("flight_time") or d.has("headline")):
        return None
    plt = _mpl()
    rec = Recorder(["method", "flight_time_s", "slot_s", "iteration", "objective_bps_hz",
                    "objective_over_final"])
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
    drew = False
    ft = (_sorted_by(d.group("flight_time", "expected"), "flight_time_s")
          if d.has("flight_time") else [])
    cmap = plt.get_cmap("viridis")
    for k, r in enumerate(ft):
        pd = d.plan_dict(r)
        h = [float(x["objective_bps_hz"]) for x in pd.get("history", [])]
        if not h:
            continue
        it = np.arange(len(h))
        rec.line(axes[0], f"expected T={r['flight_time_s']:g} s", "iteration", it,
                 "objective_bps_hz", h,
                 const={"method": "expected", "flight_time_s": r["flight_time_s"],
                        "slot_s": r["slot_s"]},
                 extra={"objective_over_final":
                        list(np.array(h) / h[-1] if h[-1] else np.zeros_like(h))},
                 color=cmap(k / max(1, len(ft) - 1)), marker=".", ms=3)
        drew = True
    axes[0].set(title=f"(a) `expected` objective, flight times ({_slot_note(ft)})",
                xlabel="iteration", ylabel="objective: mean secrecy over the sample (bits/s/Hz)")
    solved = (Objective.EXPECTED, Objective.WORST, Objective.KNOWN, Objective.PAPER)
    hl = [r for r in d.group("headline") if r["method"] in solved]
    for r in hl:
        pd = d.plan_dict(r)
        h = np.array([float(x["objective_bps_hz"]) for x in pd.get("history", [])])
        if h.size == 0:
            continue
        name = r["method"] if r["eve_index"] is None else f"known Eve {r['eve_index']}"
        rel = h / h[-1] if h[-1] else np.zeros_like(h)
        style = dict(METHOD_STYLE.get(r["method"], {}))
        style.pop("marker", None)
        if r["eve_index"] is not None:
            style["color"] = EVE_COLORS[r["eve_index"] % len(EVE_COLORS)]
        rec.line(axes[1], f"{name} T={r['flight_time_s']:g} s", "iteration", np.arange(h.size),
                 "objective_over_final", rel,
                 const={"method": r["method"], "flight_time_s": r["flight_time_s"],
                        "slot_s": r["slot_s"]},
                 extra={"objective_bps_hz": list(h)}, **style)
        drew = True
    axes[1].set(title=f"(b) every objective, Table I ({_slot_note(hl)}), relative to its "
                      "final value",
                xlabel="iteration", ylabel="objective / final objective")
    if any(r["method"] == Objective.KNOWN for r in hl):
        _iteration_log_axis(axes[1])
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    if not drew:
        plt.close(fig)
        return None
    fig.suptitle("Fig. 2: convergence of Algorithm 1 (true objective after each iteration)")
    fig.tight_layout()
    return rec.save(fig, out, "fig02_convergence", "Convergence of Algorithm 1",
                    "True objective (on the optimization sample) after each block-ascent "
                    "iteration; (b) divides by the final value so objectives of different size "
                    "share one axis.")


# ---- Figure 3: secrecy versus flight time -------------------------------------------------------
def _bound_line(rec: Recorder, ax, rows: Sequence[Mapping[str, Any]], metric: str, panel: str,
                only_eve: int | None) -> None:
    """Fig. 3's certified upper bound (bound.py, issue 17) over every feasible plan where the
    rows carry one: `expected` on the mean panel, `known` at each candidate (from any method
    certified as that objective there; the least where several are)."""
    obj, i = ((Objective.EXPECTED.value, None) if metric == "expected_bps_hz" else
              (Objective.KNOWN.value, only_eve) if only_eve is not None else (None, None))
    best: dict[float, Mapping[str, Any]] = {}
    for r in rows:
        if (r.get("bound_objective") == obj and r.get("bound_bps_hz") is not None
                and (i is None or r["eve_index"] == i)):
            t = r["flight_time_s"]
            if t not in best or r["bound_bps_hz"] < best[t]["bound_bps_hz"]:
                best[t] = r
    if rs := [best[t] for t in sorted(best)]:
        rec.line(ax, f"{panel}: certified bound", "flight_time_s", [r["flight_time_s"]
                 for r in rs], "secrecy_bps_hz", [r["bound_bps_hz"] for r in rs],
                 const={"method": "bound", "eve_index": i, "metric": metric},
                 extra={"slot_s": [r["slot_s"] for r in rs]},
                 label="certified upper bound (any plan)", color="black", ls="-.", lw=1.2)


def fig_secrecy_vs_flight_time(d: SweepData, out: Path) -> FigureOut | None:
    if not d.has("flight_time"):
        return None
    plt = _mpl()
    g = "flight_time"
    rec = Recorder(["method", "eve_index", "flight_time_s", "slot_s", "metric", "secrecy_bps_hz"])
    rows_all = d.group(g)
    eves = d.eve_indices(g)
    # A panel whose every value is 0 (the worst case over E on Table I, an Eve inside a guard
    # disc) says one number: it goes into a note under the figure, not an empty panel.
    panels = [("expected_bps_hz", "expected over Eve's region E", None),
              ("worst_bps_hz", "worst case over E", None)]
    panels += [(f"secrecy_at_eve{i}_bps_hz", f"Eve at candidate {_eve_label(None, i, rows_all)}",
                i) for i in eves]
    zero = [p for p in panels if not any((r.get(p[0]) or 0.0) != 0.0 for r in rows_all)]
    panels = [p for p in panels if p not in zero] or panels[:1]
    ncol = min(3, len(panels))
    nrow = math.ceil(len(panels) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5 * ncol, 4.2 * nrow), squeeze=False)
    axes = axes.ravel()

    def series_for(method, eve_index=None):
        return _sorted_by(d.group(g, method, eve_index), "flight_time_s")

    def plot_metric(ax, metric, panel, only_eve=None):
        for m in d.methods(g):
            idxs = eves if m in NEEDS_EVE else [None]
            for i in idxs:
                if only_eve is not None and m in NEEDS_EVE and i != only_eve:
                    continue
                rs = [r for r in series_for(m, i) if r[metric] is not None]
                if not rs:
                    continue
                style = dict(METHOD_STYLE[m])
                name = m if i is None else f"{m} Eve {i}"
                if i is not None:
                    style["color"] = EVE_COLORS[i % len(EVE_COLORS)]
                rec.line(ax, f"{panel}: {name}", "flight_time_s", [r["flight_time_s"] for r in rs],
                         "secrecy_bps_hz", [r[metric] for r in rs],
                         const={"method": m, "eve_index": i, "metric": metric},
                         extra={"slot_s": [r["slot_s"] for r in rs]}, label=name, **style)
        _bound_line(rec, ax, rows_all, metric, panel, only_eve)
        ax.set_xlabel("flight time T (s)")
        ax.set_ylabel(SECRECY_LABEL)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)

    # series keep their panel letters of the full layout (a, b, c + k), as in the CSV before
    full = ["expected_bps_hz", "worst_bps_hz"] + [f"secrecy_at_eve{i}_bps_hz" for i in eves]
    letter = {m: chr(ord("a") + k) for k, m in enumerate(full)}
    for k, (metric, title, eve) in enumerate(panels):
        plot_metric(axes[k], metric, letter[metric], only_eve=eve)
        axes[k].set_title(f"({chr(ord('a') + k)}) {title}")
    for ax in axes[len(panels):]:
        ax.axis("off")
    notes = [f"{title}: 0 for every method and flight time (no panel)" for _, title, _ in zero]
    if notes:
        fig.text(0.5, 0.005, "; ".join(notes), ha="center", va="bottom", fontsize=8)
    fig.suptitle(f"Fig. 3: average secrecy versus flight time ({GRID_NOTE}, "
                 f"{_slot_note(rows_all)})")
    fig.tight_layout(rect=(0, 0.03 if notes else 0, 1, 1))
    return rec.save(fig, out, "fig03_secrecy_vs_flight_time", "Secrecy versus flight time",
                    "Average secrecy rate of every method against Eve anywhere in E (mean and "
                    "minimum over the evaluation grid) and at each Eve candidate; `known`/`hover` "
                    "are planned for the candidate of their panel. Dash-dot black, where the "
                    "sweep certifies its plans: an upper bound on what any feasible plan can "
                    "reach (bound.py; `expected` on the mean panel, `known` at a candidate).",
                    notes=notes)


# ---- Figure 4: trajectory -----------------------------------------------------------------------
def _scene_rows(rec: Recorder, ax, sc, *, three_d: bool = False) -> None:
    """Ellipse, guard discs and nodes; series names end in (2-D) or (3-D)."""
    from .region import RegionGeometry
    from .scenario import scenario_from_mapping

    s = scenario_from_mapping(sc) if isinstance(sc, dict) else sc
    geo = RegionGeometry.of(s)
    ell = geo.ellipse_outline(181)
    t = np.linspace(0, 2 * np.pi, 91)
    if three_d:
        z0 = np.zeros(len(ell))
        rec.line3d(ax, "ellipse (ground) (3-D)", ell[:, 0], ell[:, 1], z0,
                   const={"kind": "ellipse"}, label="coverage ellipse (ground)", color="k", lw=1)
    else:
        rec.line(ax, "ellipse (ground) (2-D)", "x_m", ell[:, 0], "y_m", ell[:, 1],
                 const={"kind": "ellipse"}, label="coverage ellipse (ground)", color="k", lw=1)
    for name, c, r in (("guard disc Alice", s.alice_m, s.guard_alice_m),
                       ("guard disc Bob", s.bob_m, s.guard_bob_m)):
        if r <= 0:
            continue
        xs, ys = c[0] + r * np.cos(t), c[1] + r * np.sin(t)
        if three_d:
            rec.line3d(ax, f"{name} (3-D)", xs, ys, np.zeros_like(xs), const={"kind": "guard"},
                       label=name, color="0.5", lw=0.8, ls="--")
        else:
            rec.line(ax, f"{name} (2-D)", "x_m", xs, "y_m", ys, const={"kind": "guard"},
                     label=name, color="0.5", lw=0.8, ls="--")
    nodes = [("Alice", s.alice_m, dict(marker="^", color="tab:blue", s=90)),
             ("Bob", s.bob_m, dict(marker="s", color="navy", s=80))]
    for i, e in enumerate(s.eve_candidates_m):
        nodes.append((f"Eve candidate {i}", e,
                      dict(marker="X", color=EVE_COLORS[i % len(EVE_COLORS)], s=70)))
    h = s.altitude_m
    nodes += [("UAV start q0", (*s.uav_start_m, h), dict(marker="o", color="k", s=40)),
              ("UAV end qf", (*s.uav_end_m, h), dict(marker="*", color="k", s=90))]
    for name, p, st in nodes:
        z = p[2] if len(p) > 2 else 0.0
        if three_d:
            ax.scatter([p[0]], [p[1]], [z], label=name, depthshade=False, **st)
            rec.record(f"{name} (3-D)", {"x_m": [float(p[0])], "y_m": [float(p[1])],
                                         "z_m": [float(z)]}, {"kind": "node"})
        else:
            rec.scatter(ax, f"{name} (2-D)", "x_m", [p[0]], "y_m", [p[1]],
                        const={"kind": "node", "z_m": float(z)}, label=name, zorder=5, **st)


def fig_trajectory(d: SweepData, out: Path) -> FigureOut | None:
    shown = (Objective.EXPECTED, Objective.WORST, Objective.STRAIGHT)
    hl = [r for r in d.group("headline") if r["method"] in shown]
    if not hl:
        return None
    plt = _mpl()
    rec = Recorder(["kind", "group", "method", "flight_time_s", "slot_s", "t_s", "x_m", "y_m",
                    "z_m"])
    fig = plt.figure(figsize=(16, 6.4))
    ax2 = fig.add_axes([0.05, 0.1, 0.36, 0.8])
    ax3 = fig.add_axes([0.62, 0.06, 0.37, 0.86], projection="3d")
    sc = hl[0]
    plan0 = d.plan(sc)
    _scene_rows(rec, ax2, plan0.scenario)
    _scene_rows(rec, ax3, plan0.scenario, three_d=True)
    paths = list(hl)
    ft = (_sorted_by(d.group("flight_time", "expected"), "flight_time_s")
          if d.has("flight_time") else [])
    paths += ft
    for r in paths:
        p = d.plan(r)
        q = p.q_xyz_m
        q = np.vstack([[*p.scenario.uav_start_m, p.scenario.altitude_m], q])
        t = np.concatenate([[0.0], p.t_s])
        base = "headline" if r["group"] == "headline" else "flight_time"
        name = f"{r['method']} T={r['flight_time_s']:g} s, slot {r['slot_s']:g} s"
        if base == "headline":
            name += " (headline)"
        style = dict(METHOD_STYLE[r["method"]])
        style.pop("marker")
        if base == "flight_time":
            style.update(lw=0.8, alpha=0.6, color=plt.get_cmap("viridis")(
                ft.index(r) / max(1, len(ft) - 1)))
        else:
            style.update(lw=1.8)
        const = {"kind": "path", "group": base, "method": r["method"],
                 "flight_time_s": r["flight_time_s"], "slot_s": r["slot_s"]}
        rec.line(ax2, f"{name} (2-D)", "x_m", q[:, 0], "y_m", q[:, 1], const=const,
                 extra={"t_s": list(t), "z_m": list(q[:, 2])}, label=name, **style)
        rec.line3d(ax3, f"{name} (3-D)", q[:, 0], q[:, 1], q[:, 2], const=const,
                   extra={"t_s": list(t)}, label=name, **style)
    ax2.set(xlabel="x east (m)", ylabel="y north (m)", title="(a) 2-D, top view")
    ax2.set_aspect("equal")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0)
    ax3.set(xlabel="x east (m)", ylabel="y north (m)", zlabel="z (m)", title="(b) 3-D")
    ax3.view_init(elev=25, azim=-60)
    ax3.set_zlim(0, max(1.0, plan0.scenario.altitude_m) * 1.1)
    fig.suptitle("Fig. 4: UAV trajectory (Eve's region E: ellipse minus guard discs)")
    return rec.save(fig, out, "fig04_trajectory", "UAV trajectory in 2-D and 3-D",
                    "Optimized paths of the headline point (Table I) and of `expected` at each "
                    "flight time of the flight-time group, with the coverage ellipse, guard "
                    "discs, Alice, Bob, the Eve candidates and the UAV's start and end.")


# ---- Figures 5 to 8: secrecy versus a parameter -------------------------------------------------
def fig_secrecy_vs_param(d: SweepData, out: Path, group: str, number: int, name: str,
                         title: str) -> FigureOut | None:
    if not d.has(group):
        return None
    plt = _mpl()
    col, xlabel = AXIS_OF_GROUP[group]
    rec = Recorder(["method", "eve_index", col, "slot_s", "flight_time_s", "metric", "model",
                    "status", "secrecy_bps_hz"])
    panels = [("expected_bps_hz", "(a) expected over E", "consistent"),
              ("worst_bps_hz", "(b) worst case over E", "consistent")]
    if group == "eve_gain":
        panels = [("paper_model_bps_hz", "(a) paper's model (P1), Eve gain ~ Exp(y_e)", "paper"),
                  ("expected_bps_hz", "(b) consistent model, expected over E (y_e not used)",
                   "consistent")]
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6))
    all_rows = d.group(group, status=None)
    for ax, (metric, ptitle, model) in zip(axes, panels):
        for m in d.methods(group):
            for i in (d.eve_indices(group) if m in NEEDS_EVE else [None]):
                rs = [r for r in _sorted_by(d.group(group, m, i), col) if r[metric] is not None]
                if not rs:
                    continue
                style = dict(METHOD_STYLE[m])
                if i is not None:
                    style["color"] = EVE_COLORS[i % len(EVE_COLORS)]
                lab = m if i is None else f"{m} Eve {i}"
                rec.line(ax, f"{ptitle[:3]} {lab}", col, [r[col] for r in rs], "secrecy_bps_hz",
                         [r[metric] for r in rs],
                         const={"method": m, "eve_index": i, "metric": metric, "model": model,
                                "status": "ok"},
                         extra={"slot_s": [r["slot_s"] for r in rs],
                                "flight_time_s": [r["flight_time_s"] for r in rs]},
                         label=lab, **style)
        bad = [r for r in all_rows if r["status"] != "ok"]
        if bad:
            xs = sorted({r[col] for r in bad if r[col] is not None})
            ax.scatter(xs, [0.0] * len(xs), marker="x", color="red", s=80, zorder=6,
                       transform=ax.get_xaxis_transform(), clip_on=False,
                       label="no plan: " + "/".join(sorted({r["status"] for r in bad})))
            for x in xs:
                st = sorted({r["status"] for r in bad if r[col] == x})
                rec.record(f"{ptitle[:3]} no plan", {col: [x]},
                           {"metric": metric, "model": model, "status": "/".join(st)})
        ax.set(xlabel=xlabel, ylabel=SECRECY_LABEL, title=ptitle)
        if group == "eve_gain" and metric == "paper_model_bps_hz":
            ys = [v for r in all_rows if (v := r.get(metric)) is not None]
            if ys and min(ys) > 0:
                ax.set_yscale("log")
            elif ys and max(ys) > 0:
                ax.set_yscale("symlog", linthresh=max(1e-9, 1e-3 * max(ys)))
        xs_all = [r[col] for r in all_rows if r[col] is not None]
        if xs_all:
            lo, hi = min(xs_all), max(xs_all)
            pad = 0.05 * (hi - lo) if hi > lo else 1.0
            ax.set_xlim(lo - pad, hi + pad)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"Fig. {number}: {title} ({_slot_note(all_rows)}, evaluation grid)")
    fig.tight_layout()
    return rec.save(fig, out, name, title,
                    f"Average secrecy rate versus {xlabel}; red crosses on the axis mark values "
                    "whose inputs are infeasible or whose solve failed (no plan).")


# ---- Figure 9: powers over time -----------------------------------------------------------------
def fig_power(d: SweepData, out: Path) -> FigureOut | None:
    rs = [r for r in d.group("headline") if r["method"] in (Objective.EXPECTED, Objective.WORST)]
    if not rs:
        return None
    plt = _mpl()
    rec = Recorder(["method", "flight_time_s", "slot_s", "t_s", "source_power_w", "jam_power_mw",
                    "uav_bob_distance_m"])
    fig, axes = plt.subplots(3, 1, figsize=(11, 8.5), sharex=True)
    for r in rs:
        p = d.plan(r)
        sc = p.scenario
        dist = geometry.uav_dist_m(p.q_xy_m, sc.bob_m[:2], sc.altitude_m)
        const = {"method": r["method"], "flight_time_s": r["flight_time_s"], "slot_s": r["slot_s"]}
        # Values hold over a slot, (t_s - slot_s, t_s]: draw them as steps.
        style = dict(color=METHOD_STYLE[r["method"]]["color"], lw=1, drawstyle="steps-pre")
        rec.line(axes[0], f"{r['method']}: P_a", "t_s", p.t_s, "source_power_w", p.source_power_w,
                 const=const, label=f"{r['method']}: Alice P_a", **style)
        # the optimum jams at microwatts: P_u in mW, on its own scale
        rec.line(axes[1], f"{r['method']}: P_u", "t_s", p.t_s, "jam_power_mw",
                 1e3 * p.jam_power_w, const=const, label=f"{r['method']}: UAV P_u", **style)
        style.pop("drawstyle")
        rec.line(axes[2], f"{r['method']}: distance UAV-Bob", "t_s", p.t_s, "uav_bob_distance_m",
                 dist, const=const, label=f"{r['method']}: |q[n] - w_b| (3-D, end of slot)",
                 **style)
    sc = d.plan(rs[0]).scenario
    axes[0].axhline(sc.source_power_peak_w, color="k", ls=":", lw=0.8, label="peak")
    axes[0].axhline(sc.source_power_avg_w, color="k", ls="--", lw=0.8, label="average limit")
    axes[1].set_ylim(bottom=0.0)
    axes[1].set_title(f"UAV jamming power in mW, on its own scale (peak "
                      f"{1e3 * sc.uav_power_peak_w:g} mW, average limit "
                      f"{1e3 * sc.uav_power_avg_w:g} mW are far above)", fontsize=9)
    axes[0].set_ylabel("Alice's power P_a (W)")
    axes[1].set_ylabel("UAV jamming power P_u (mW)")
    axes[2].set_ylabel("UAV-Bob distance (m)")
    axes[2].set_xlabel("time t (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    fig.suptitle(f"Fig. 9: Alice's and the UAV's power over time (Table I, T = "
                 f"{rs[0]['flight_time_s']:g} s, {_slot_note(rs)}); P_a: dotted peak, "
                 "dashed average limit")
    fig.tight_layout()
    return rec.save(fig, out, "fig09_power", "Alice's and the UAV's power over time",
                    "Per-slot powers of the optimized plans, and the UAV's distance to Bob.")


# ---- Figure 10 (new): secrecy map over Eve's region ---------------------------------------------
def _map_cells(ax, pts: np.ndarray, values: np.ndarray, vmax: float):
    """Colour each grid cell: a triangulation of the cell centres without the long triangles
    that would bridge the guard discs or the outside of the ellipse."""
    import matplotlib.tri as mtri

    tri = mtri.Triangulation(pts[:, 0], pts[:, 1])
    xy = pts[tri.triangles]
    edges = np.linalg.norm(xy - np.roll(xy, 1, axis=1), axis=2).max(axis=1)
    spacing = float(np.median(edges))
    tri.set_mask(edges > 1.6 * spacing)
    return ax.tripcolor(tri, values, shading="gouraud", cmap="magma", vmin=0.0, vmax=vmax,
                        rasterized=True)


def fig_secrecy_map(d: SweepData, out: Path) -> FigureOut | None:
    opt = d.one("headline", "expected")
    base = d.one("headline", "straight")
    if opt is None or base is None:
        return None
    from .metrics import SecrecyEvaluator

    plt = _mpl()
    rec = Recorder(["kind", "method", "x_m", "y_m", "secrecy_bps_hz"])
    plans = [(opt, d.plan(opt)), (base, d.plan(base))]
    maps = []
    for r, p in plans:
        ev = SecrecyEvaluator(p.scenario)
        maps.append((r, p, ev.points_xy_m,
                     ev.secrecy_per_point(p.q_xy_m, p.source_power_w, p.jam_power_w)))
    vmax = max(float(np.max(s)) for *_, s in maps) or 1.0
    fig, axes = plt.subplots(1, 2, figsize=(14, 5.6), sharey=True)
    art = None
    for ax, (r, p, pts, s) in zip(axes, maps):
        art = _map_cells(ax, pts, s, vmax)
        rec.record(f"{r['method']}: secrecy map", {"x_m": list(pts[:, 0]), "y_m": list(pts[:, 1]),
                                                   "secrecy_bps_hz": list(s)},
                   {"kind": "map", "method": r["method"]})
        q = np.vstack([p.scenario.uav_start_m, p.q_xy_m])
        rec.line(ax, f"{r['method']}: path", "x_m", q[:, 0], "y_m", q[:, 1],
                 const={"kind": "path", "method": r["method"]}, color="cyan", lw=1.2,
                 label="UAV path")
        for nm, pt, mk in (("Alice", p.scenario.alice_m, "^"), ("Bob", p.scenario.bob_m, "s")):
            rec.scatter(ax, f"{r['method']}: {nm}", "x_m", [pt[0]], "y_m", [pt[1]],
                        const={"kind": "node", "method": r["method"]}, marker=mk, color="lime",
                        s=60, edgecolors="k", zorder=5, label=nm)
        ax.set_aspect("equal")
        ax.set(xlabel="x east (m)",
               title=f"{METHOD_LABEL[r['method']]}\nmean {float(np.mean(s)):.4g}, "
               f"min {float(np.min(s)):.3g}, max {float(np.max(s)):.3g} bits/s/Hz")
        ax.legend(fontsize=7, loc="lower left")
    axes[0].set_ylabel("y north (m)")
    fig.colorbar(art, ax=list(axes), shrink=0.85,
                 label="secrecy rate S(w) against Eve at w (bits/s/Hz)")
    fig.suptitle(f"Secrecy map over Eve's region E (new; {GRID_NOTE}, Table I, T = "
                 f"{opt['flight_time_s']:g} s, {len(maps[0][2])} points)")
    return rec.save(fig, out, "fig10_secrecy_map", "Secrecy over Eve's region (new)",
                    "S(w) for every point w of the evaluation grid: the optimized `expected` plan "
                    "beside the straight baseline, on one colour scale.")


# ---- Figures 11-13: the risk objectives and priors (issue 12, groups of config/sweeps/paper.yaml)
def _risk_lines(d: SweepData, rec: Recorder, ax, group: str, col: str, x_col: str,
                metric: str, y_col: str, methods, ylabel: str) -> None:
    """One line per method of `metric` against the row key `col` (CSV columns x_col, y_col)."""
    for m in methods:
        rs = [r for r in _sorted_by(d.group(group, m), col) if r[metric] is not None]
        if rs:
            style = {k: v for k, v in METHOD_STYLE.get(m, {}).items() if k != "marker"}
            rec.line(ax, f"{m} {metric}", x_col, [r[col] for r in rs], y_col,
                     [r[metric] for r in rs], const={"method": m, "metric": metric}, label=m,
                     marker="o", **style)
    ax.set(xlabel=AXIS_LABEL.get(col, col), ylabel=ylabel, title=METRIC_TITLE.get(metric, metric))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)


def fig_risk_alpha(d: SweepData, out: Path) -> FigureOut | None:
    """CVaR_alpha, expected and worst against alpha: cvar plans and the expected plan."""
    if not d.has("risk_alpha"):
        return None
    plt = _mpl()
    rec = Recorder(["method", "alpha", "metric", "secrecy_bps_hz"])
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    for ax, metric in zip(axes, ("cvar_bps_hz", "expected_bps_hz", "worst_bps_hz")):
        _risk_lines(d, rec, ax, "risk_alpha", "alpha", "alpha", metric, "secrecy_bps_hz",
                    ("cvar", "expected"), SECRECY_LABEL)
    fig.suptitle("Fig. 11: secrecy against alpha, cvar plans and the expected plan (Table I, "
                 "evaluation grid)")
    fig.tight_layout()
    return rec.save(fig, out, "fig11_risk_alpha", "Secrecy against alpha (cvar)",
                    "CVaR_alpha (the mean over the worst alpha share of E), the expected and the "
                    "worst-case secrecy of the cvar plan solved at each alpha, and of the "
                    "expected plan measured at the same alpha.")


def fig_risk_coverage(d: SweepData, out: Path) -> FigureOut | None:
    """The covered share of E against s_min: coverage plans and the expected plan."""
    if not d.has("risk_coverage"):
        return None
    plt = _mpl()
    rec = Recorder(["method", "s_min_bps_hz", "metric", "coverage", "secrecy_bps_hz"])
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    _risk_lines(d, rec, axes[0], "risk_coverage", "s_min", "s_min_bps_hz", "coverage", "coverage",
                ("coverage", "expected"), "share of E with S >= s_min")
    rs = d.group("risk_coverage")
    if rs and rs[0].get("unprotectable_share") is not None:
        axes[0].axhline(1.0 - rs[0]["unprotectable_share"], color="grey", ls=":",
                        label="1 - unprotectable share")
        axes[0].legend(fontsize=7)
    _risk_lines(d, rec, axes[1], "risk_coverage", "s_min", "s_min_bps_hz", "expected_bps_hz",
                "secrecy_bps_hz", ("coverage", "expected"), SECRECY_LABEL)
    fig.suptitle("Fig. 12: coverage against s_min (Table I, evaluation grid)")
    fig.tight_layout()
    return rec.save(fig, out, "fig12_risk_coverage", "Coverage against s_min",
                    "The true share of E with secrecy >= s_min of the coverage plan solved at "
                    "each s_min (a smooth surrogate is maximized) and of the expected plan.")


def fig_prior_known(d: SweepData, out: Path) -> FigureOut | None:
    """The expected plan under a Gaussian prior around each Eve candidate, beside known."""
    groups = [r["group"] for r in d.rows if r["group"].startswith("prior_eve")]
    groups = list(dict.fromkeys(groups))
    if not groups:
        return None
    plt = _mpl()
    rec = Recorder(["group", "eve_index", "method", "metric", "secrecy_bps_hz"])
    fig, ax = plt.subplots(figsize=(8, 4.4))
    width = 0.38
    for gi, g in enumerate(groups):
        i = int(g[len("prior_eve"):])
        for k, (m, lab) in enumerate((("expected", "expected, Gaussian prior (30 m)"),
                                      ("known", "known Eve"))):
            r = d.one(g, m, i if m == Objective.KNOWN else None)
            v = None if r is None else r.get(f"secrecy_at_eve{i}_bps_hz")
            if v is None:
                continue
            ax.bar(gi + (k - 0.5) * width, v, width, color=("C0", "C3")[k],
                   label=lab if gi == 0 else None)
            rec.record(f"{g} {m}", {"secrecy_bps_hz": [v]},
                       {"group": g, "eve_index": i, "method": m,
                        "metric": f"secrecy_at_eve{i}_bps_hz"})
    ax.set_xticks(range(len(groups)))
    ax.set_xticklabels([_eve_label(None, int(g[len('prior_eve'):]), d.rows) for g in groups])
    ax.set(ylabel=SECRECY_LABEL + " at the candidate",
           title="Fig. 13: expected plan under a prior around Eve, beside the known plan")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return rec.save(fig, out, "fig13_prior_known", "Gaussian prior around Eve versus known Eve",
                    "Secrecy at each Eve candidate of the expected plan under a Gaussian prior "
                    "(sigma 30 m) centred there, and of the known plan for that candidate.")


# ---- Figure 14 (new): a fleet of K jammers (issue 18, group `fleet` of config/sweeps/paper.yaml)
FLEET_GROUP = "fleet"
#: The objectives of a fleet group the figure and the report read (in this order).
FLEET_METHODS = (Objective.EXPECTED.value, Objective.CVAR.value, Objective.COVERAGE.value,
                 Objective.KNOWN.value)
FLEET_POWER_LABEL = {FLEET_POWER_SAME_TOTAL: "same total power (each 1/K)",
                     FLEET_POWER_K_TIMES: "K x the power"}
FLEET_POWER_STYLE = {FLEET_POWER_SAME_TOTAL: dict(ls="-", marker="o"),
                     FLEET_POWER_K_TIMES: dict(ls="--", marker="s", markerfacecolor="none")}
VEHICLE_COLORS = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple"]


def fleet_measure(r: Mapping[str, Any]) -> str:
    """The row column a fleet row's plan is measured by (its own objective's)."""
    return own_measure(r)[0]


def fleet_lines(d: SweepData) -> dict[tuple[str, Any, str], list[Mapping[str, Any]]]:
    """The fleet group's rows by (method, eve index, power rule), each sorted by K; a K = 1
    row belongs to every rule (one UAV is the same under both)."""
    out: dict[tuple[str, Any, str], list[Mapping[str, Any]]] = {}
    for r in d.group(FLEET_GROUP):
        if r["method"] in FLEET_METHODS:
            out.setdefault((r["method"], r["eve_index"], r["fleet_power"]), []).append(r)
    return {k: _sorted_by(v, "n_uavs") for k, v in out.items()}


def fleet_path_rows(d: SweepData) -> list[Mapping[str, Any]]:
    """The plans whose paths Fig. 14 draws: the largest fleet at K x the power (else the
    largest), for `expected`, `cvar` and for `known` at the candidate where that fleet gains
    most over one UAV."""
    rows = [r for r in d.group(FLEET_GROUP) if r.get("n_uavs")]
    if not rows:
        return []
    kmax = max(r["n_uavs"] for r in rows)
    big = [r for r in rows if r["n_uavs"] == kmax]
    big = [r for r in big if r["fleet_power"] == FLEET_POWER_K_TIMES] or big
    out = [r for m in (Objective.EXPECTED, Objective.CVAR)
           for r in big if r["method"] == m][:2]
    one = {(r["method"], r["eve_index"]): r for r in rows if r["n_uavs"] == 1}

    def gain(r):
        base = one.get((r["method"], r["eve_index"]))
        col = fleet_measure(r)
        return (r[col] or 0.0) - ((base or {}).get(col) or 0.0)

    known = [r for r in big if r["method"] == Objective.KNOWN]
    if known:
        out.append(max(known, key=gain))
    return out


def fig_fleet(d: SweepData, out: Path) -> FigureOut | None:
    """Each objective's own measure against K, at the same total power and at K x the power,
    and where the largest fleet's vehicles fly and jam."""
    lines = fleet_lines(d)
    if not lines:
        return None
    plt = _mpl()
    rec = Recorder(["kind", "method", "eve_index", "fleet_power", "n_uavs", "metric",
                    "secrecy_bps_hz", "coverage", "vehicle", "t_s", "x_m", "y_m", "z_m",
                    "jam_power_w"])
    methods = [m for m in FLEET_METHODS if any(k[0] == m for k in lines)]
    paths = fleet_path_rows(d)
    ncol = max(len(methods), len(paths), 1)
    fig, axes = plt.subplots(2 if paths else 1, ncol, figsize=(4.6 * ncol, 8.6 if paths else 4.2),
                             squeeze=False)
    for ax, m in zip(axes[0], methods):
        for (mm, i, power), rs in sorted(lines.items(), key=lambda kv: (kv[0][1] or -1, kv[0][2])):
            if mm != m:
                continue
            col = fleet_measure(rs[0])
            rs = [r for r in rs if r[col] is not None]
            style = dict(FLEET_POWER_STYLE.get(power, {}))
            style["color"] = (EVE_COLORS[i % len(EVE_COLORS)] if i is not None
                              else METHOD_STYLE[m]["color"])
            lab = FLEET_POWER_LABEL.get(power, power) + ("" if i is None else f", Eve {i}")
            rec.line(ax, f"{m}{'' if i is None else f' Eve {i}'} {power}", "n_uavs",
                     [r["n_uavs"] for r in rs], "coverage" if col == "coverage" else
                     "secrecy_bps_hz", [r[col] for r in rs],
                     const={"kind": "measure", "method": m, "eve_index": i,
                            "fleet_power": power, "metric": col}, label=lab, **style)
        title = {"expected": "`expected` plans: expected over E",
                 "cvar": "`cvar` plans: CVaR_alpha over E",
                 "coverage": "`coverage` plans: share of E with S >= s_min",
                 "known": "`known` plans: S at their own candidate"}[m]
        ax.set(xlabel="number of jammer UAVs K", title=title,
               ylabel="share of E" if m == "coverage" else SECRECY_LABEL)
        ax.set_xticks(sorted({r["n_uavs"] for r in d.group(FLEET_GROUP) if r.get("n_uavs")}))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    for ax in axes[0][len(methods):]:
        ax.axis("off")
    for ax, r in zip(axes[1] if paths else (), paths):
        p = d.plan(r)
        _scene_rows(rec, ax, p.scenario)
        peak = max(float(np.max(v.jam_power_w)) for v in p.vehicles) or 1.0
        name = r["method"] if r["eve_index"] is None else f"known Eve {r['eve_index']}"
        for k, v in enumerate(p.vehicles):
            c = VEHICLE_COLORS[k % len(VEHICLE_COLORS)]
            const = {"kind": "path", "method": r["method"], "eve_index": r["eve_index"],
                     "fleet_power": r["fleet_power"], "n_uavs": r["n_uavs"], "vehicle": v.id}
            rec.line(ax, f"{name} K={r['n_uavs']} {v.id} path", "x_m", v.x_m, "y_m", v.y_m,
                     const=const, extra={"t_s": list(p.t_s), "jam_power_w": list(v.jam_power_w)},
                     label=f"{v.id} path", color=c, lw=1.0)
            on = np.flatnonzero(v.jam_power_w > 1e-3 * peak)
            if on.size:
                rec.scatter(ax, f"{name} K={r['n_uavs']} {v.id} jamming", "x_m", v.x_m[on],
                            "y_m", v.y_m[on], const={**const, "kind": "jamming"},
                            s=4 + 60 * v.jam_power_w[on] / peak, color=c, alpha=0.5,
                            edgecolors="none", label=f"{v.id} jamming (size: P_u)")
        ax.set_aspect("equal")
        ax.set(xlabel="x east (m)", ylabel="y north (m)",
               title=f"{name}, K = {r['n_uavs']} ({FLEET_POWER_LABEL.get(r['fleet_power'])})")
        ax.legend(fontsize=5, loc="lower left", ncol=2)
    for ax in (axes[1][len(paths):] if paths else ()):
        ax.axis("off")
    rows = d.group(FLEET_GROUP)
    fig.suptitle(f"Fig. 14: a fleet of K jammer UAVs ({GRID_NOTE}, {_slot_note(rows)})")
    fig.tight_layout()
    return rec.save(fig, out, "fig14_fleet", "A fleet of K jammers (new)",
                    "Top: each fleet plan measured by its own objective (expected, CVaR, "
                    "coverage over E; known: S at its candidate) against the number of "
                    "vehicles K, with the fleet's total jamming power held at one UAV's "
                    "(solid) or K times it (dashed). Bottom: where the largest fleet's "
                    "vehicles fly, and where they jam (dots, size by power).")


FIGURES = (
    ("fig02_convergence", fig_convergence),
    ("fig03_secrecy_vs_flight_time", fig_secrecy_vs_flight_time),
    ("fig04_trajectory", fig_trajectory),
    ("fig05_secrecy_vs_eve_gain", lambda d, o: fig_secrecy_vs_param(
        d, o, "eve_gain", 5, "fig05_secrecy_vs_eve_gain", "Secrecy versus Eve's mean gain y_e")),
    ("fig06_secrecy_vs_altitude", lambda d, o: fig_secrecy_vs_param(
        d, o, "altitude", 6, "fig06_secrecy_vs_altitude", "Secrecy versus UAV altitude")),
    ("fig07_secrecy_vs_speed", lambda d, o: fig_secrecy_vs_param(
        d, o, "speed", 7, "fig07_secrecy_vs_speed", "Secrecy versus UAV speed")),
    ("fig08_secrecy_vs_beta0", lambda d, o: fig_secrecy_vs_param(
        d, o, "beta0", 8, "fig08_secrecy_vs_beta0", "Secrecy versus reference SNR beta0")),
    ("fig09_power", fig_power),
    ("fig10_secrecy_map", fig_secrecy_map),
    ("fig11_risk_alpha", fig_risk_alpha),
    ("fig12_risk_coverage", fig_risk_coverage),
    ("fig13_prior_known", fig_prior_known),
    ("fig14_fleet", fig_fleet),
)


def draw_all(sweep_dir: str | Path, out_dir: str | Path, only: Sequence[str] | None = None
             ) -> tuple[list[FigureOut], list[str]]:
    """Draw every figure whose data the sweep has (only the groups `only`, when given: the
    other figures are neither drawn nor touched); return them and the names skipped."""
    d = SweepData(sweep_dir, only)
    out = Path(out_dir)
    done, skipped = [], []
    for name, fn in FIGURES:
        f = fn(d, out)
        (done.append(f) if f is not None else skipped.append(name))
    return done, skipped
