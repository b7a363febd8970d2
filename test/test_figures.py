"""`uavjam figures`: every figure is a valid PNG with a CSV of exactly its plotted series,
and the report embeds them and gives a verdict with numbers for every claim."""
from __future__ import annotations

import csv
from collections import Counter
from pathlib import Path

import pytest

from uavjam_ros import cli, figures, report, sweep

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
EXPECTED = {"fig02_convergence", "fig03_secrecy_vs_flight_time", "fig04_trajectory",
            "fig05_secrecy_vs_eve_gain", "fig06_secrecy_vs_altitude", "fig07_secrecy_vs_speed",
            "fig08_secrecy_vs_beta0", "fig09_power", "fig10_secrecy_map", "fig11_risk_alpha",
            "fig12_risk_coverage", "fig13_prior_known", "fig14_fleet"}


@pytest.fixture(scope="module")
def drawn(tmp_path_factory):
    root = tmp_path_factory.mktemp("figs")
    res = sweep.run_sweep(sweep.load_sweep("small"), root / "sweep", workers=1, progress=False)
    done, skipped = figures.draw_all(root / "sweep", root / "figs")
    return res, {f.name: f for f in done}, skipped, root


def read_csv(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with open(path, newline="") as f:
        r = csv.DictReader(f)
        return list(r.fieldnames or []), list(r)


def test_every_figure_is_drawn(drawn):
    _, figs, skipped, _ = drawn
    assert skipped == []
    assert set(figs) == EXPECTED


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_png_is_valid_and_csv_holds_the_plotted_series(drawn, name):
    import matplotlib.image as mpimg

    _, figs, _, _ = drawn
    f = figs[name]
    data = f.png.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    img = mpimg.imread(f.png)
    assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 500
    assert img[..., :3].std() > 0.05  # not a blank canvas
    cols, rows = read_csv(f.csv)
    assert cols == list(f.columns) and cols[0] == "series"
    assert len(rows) == f.rows == sum(f.series.values()) > 0
    assert Counter(r["series"] for r in rows) == Counter(f.series)
    # column names say their units, or are labels
    for c in cols:
        assert c.endswith(("_m", "_s", "_w", "_mw", "_db", "_mps", "_bps_hz", "_final")) or c in {
            "series", "method", "eve_index", "metric", "model", "status", "kind", "group",
            "iteration", "alpha", "coverage", "n_uavs", "fleet_power", "vehicle"}, c


def test_figure_data_matches_the_sweep(drawn):
    res, figs, _, _ = drawn
    rows = res.rows
    ft = [r for r in rows if r["group"] == "flight_time" and r["method"] == "expected"]
    _, f3 = read_csv(figs["fig03_secrecy_vs_flight_time"].csv)
    a = sorted((float(r["flight_time_s"]), float(r["secrecy_bps_hz"])) for r in f3
               if r["series"] == "a: expected")
    assert a == sorted((r["flight_time_s"], r["expected_bps_hz"]) for r in ft)
    # Fig. 6: the infeasible altitude is in the data as a point without a plan
    _, f6 = read_csv(figs["fig06_secrecy_vs_altitude"].csv)
    nop = [r for r in f6 if r["series"].endswith("no plan")]
    assert ({r["altitude_m"] for r in nop} == {"300.0"}
            and all(r["secrecy_bps_hz"] == "" for r in nop))
    assert all(r["status"] == "infeasible" for r in nop)
    # Fig. 9: one row per slot of the headline expected plan
    head = next(r for r in rows if r["point_id"] == "headline/expected")
    _, f9 = read_csv(figs["fig09_power"].csv)
    pa = [r for r in f9 if r["series"] == "expected: P_a"]
    assert len(pa) == head["n_slots"]
    assert max(float(r["source_power_w"]) for r in pa) == head["source_power_max_w"]
    # Fig. 10: the map covers the evaluation grid, and its mean is the plan's expected secrecy
    _, f10 = read_csv(figs["fig10_secrecy_map"].csv)
    m = [float(r["secrecy_bps_hz"]) for r in f10 if r["series"] == "expected: secrecy map"]
    assert len(m) == head["eval_points"] >= 10_000
    assert sum(m) / len(m) == pytest.approx(head["expected_bps_hz"], rel=1e-9)
    # Fig. 4: paths include q0 and end at qf
    _, f4 = read_csv(figs["fig04_trajectory"].csv)
    path = [r for r in f4 if r["series"].startswith("expected")
            and r["series"].endswith("(headline) (2-D)")]
    assert len(path) == head["n_slots"] + 1
    assert (float(path[0]["x_m"]), float(path[-1]["x_m"])) == (-100.0, 500.0)
    assert {r["series"] for r in f4} >= {"ellipse (ground) (2-D)", "guard disc Bob (2-D)",
                                         "Alice (2-D)", "Bob (2-D)", "Eve candidate 3 (3-D)"}


def test_report_has_a_verdict_with_numbers_for_every_claim(drawn, tmp_path):
    res, figs, _, root = drawn
    md = root / "docs" / "RESULTS.md"
    claims = report.write_report(root / "sweep", list(figs.values()), md,
                                 command="uavjam figures --config small --out X",
                                 figures_wall_s=1.0, total_wall_s=2.0)
    text = md.read_text()
    ids = {c.ident for c in claims}
    assert ids >= {"beats-straight", "comparable-known", "proximity-alice", "ye-stabilizes",
                   "altitude-vs-time", "altitude-increases", "altitude-infeasible", "speed",
                   "snr", "speed-vs-snr", "power", "convergence", "jamming-helps", "model-5",
                   "known-bob", "flight-time", "trajectory"}
    for c in claims:
        assert c.verdict in (report.CONFIRMED, report.CONTRADICTED, report.UNTESTABLE)
        assert c.text in text and c.how
        if c.verdict != report.UNTESTABLE:
            assert any(ch.isdigit() for ch in c.evidence), c.ident
    assert "uavjam figures --config small --out X" in text
    # The small sweep's paper objective never jams: the MODEL.md section 5 finding holds.
    f5 = next(c for c in claims if c.ident == "model-5")
    assert f5.verdict == report.CONFIRMED, f5.evidence
    inf = next(c for c in claims if c.ident == "altitude-infeasible")
    assert inf.verdict == report.CONFIRMED and "300" in inf.evidence
    # every embedded figure exists at its relative path
    import re

    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(links) == len(figs)
    for link in links:
        assert (md.parent / link).resolve().exists(), link


def test_cli_figures_no_run_and_errors(drawn, tmp_path, capsys):
    res, _, _, root = drawn
    out = tmp_path / "f"
    rc = cli.main(["figures", "--config", "small", "--no-run", "--sweep-out", str(root / "sweep"),
                   "--out", str(out), "--report", str(tmp_path / "R.md")])
    assert rc == 0
    assert {p.stem for p in out.glob("*.png")} == EXPECTED
    assert {p.stem for p in out.glob("*.csv")} == EXPECTED
    text = (tmp_path / "R.md").read_text()
    assert "uavjam figures --config small" in text
    capsys.readouterr()
    rc = cli.main(["figures", "--config", "small", "--no-run",
                   "--sweep-out", str(tmp_path / "none"), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "no sweep results" in err and err.count("\n") == 1


class FakeSweep:
    """The part of figures.SweepData the claims read, over in-memory plans."""

    def __init__(self, plans):
        self.plans = plans
        self.rows = [{"group": "headline", "method": m, "status": "ok"} for m in plans]

    def group(self, name, method=None, eve_index=None, status="ok"):
        return [r for r in self.rows if r["group"] == name and method in (None, r["method"])]

    def one(self, name, method, eve_index=None):
        rs = self.group(name, method)
        return rs[0] if rs else None

    def plan(self, row):
        return self.plans[row["method"]]


def test_trajectory_claim_can_be_confirmed_and_contradicted():
    import numpy as np

    from uavjam_ros import baselines
    from uavjam_ros.scenario import Scenario

    sc = Scenario(slot_s=5.0, eval_grid_spacing_m=10.0)
    straight = baselines.straight(sc)
    away = baselines.hover(sc, np.array([150.0, 250.0]))  # 308 m from Bob while it hovers
    verdict = report.claim_trajectory(FakeSweep({"expected": away, "straight": straight})).verdict
    assert verdict == report.CONFIRMED
    same = report.claim_trajectory(FakeSweep({"expected": straight, "straight": straight}))
    assert same.verdict == report.CONTRADICTED  # not farther from Bob than the straight line
    outside = baselines.hover(sc, np.array([600.0, 0.0]))  # leaves the ellipse
    c = report.claim_trajectory(FakeSweep({"expected": outside, "straight": straight}))
    assert c.verdict == report.CONTRADICTED and "ellipse" in c.evidence


def test_report_prose_comes_from_the_scenario():
    from uavjam_ros import baselines
    from uavjam_ros.scenario import Scenario

    table1 = FakeSweep({"straight": baselines.straight(Scenario(slot_s=5.0))})
    assert report.region_prose(table1) == ("the ellipse (a = 450 m) minus 50 m guard discs "
                                           "around Alice and Bob")
    assert report.candidates_prose(table1) == (" (candidate 2 at (300, 20) lies inside Bob's "
                                               "guard disc, so it is outside E)")
    other = Scenario(slot_s=5.0, guard_alice_m=60.0, guard_bob_m=10.0,
                     eve_candidates_m=((150.0, 250.0, 0.0), (300.0, 20.0, 0.0), (20.0, 30.0, 0.0)))
    d = FakeSweep({"straight": baselines.straight(other)})
    assert report.region_prose(d) == ("the ellipse (a = 450 m) minus guard discs of 60 m around "
                                      "Alice and 10 m around Bob")
    assert report.candidates_prose(d) == (" (candidate 2 at (20, 30) lies inside Alice's guard "
                                          "disc, so it is outside E)")


def test_report_picks_findings_by_key_not_position(drawn, monkeypatch):
    res, figs, _, root = drawn
    real = report.all_claims
    monkeypatch.setattr(report, "all_claims", lambda d: list(reversed(real(d))))
    md = root / "R2.md"
    claims = report.write_report(root / "sweep", list(figs.values()), md, command="x",
                                 figures_wall_s=1.0, total_wall_s=2.0)
    f5 = next(c for c in claims if c.ident == "model-5")
    section = (md.read_text().split("## The finding of MODEL.md section 5")[1]
               .split("## Figures")[0])
    assert f5.evidence in section
    assert "50 m guard discs" in md.read_text() and "candidate 2 at (300, 20)" in md.read_text()
