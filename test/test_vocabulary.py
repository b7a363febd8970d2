"""The shared words are defined once (issue 15 item 1): the Plan message's OBJECTIVE_*
constants and the launch file's help match the Objective enum, and Metrics round-trips the
plan file's JSON byte for byte (checked against a plan written by the code before Metrics)."""
from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from uavjam_ros import baselines, metrics
from uavjam_ros.errors import PlanFileError
from uavjam_ros.metrics import Metrics
from uavjam_ros.objectives import ALL, Objective
from uavjam_ros.planfile import plan_from_dict, write_plan
from uavjam_ros.scenario import Scenario

ROOT = Path(__file__).resolve().parent.parent
#: main just before Metrics was merged (evaluate_plan returned a dict): the reference writer.
#: A later deliberate change of the numbers (not of the format) moves this commit forward.
BEFORE = "f67968e"
SMALL = dict(flight_time_s=240.0, slot_s=4.0, eval_grid_spacing_m=20.0)


def test_plan_message_constants_match_the_enum_both_ways():
    text = (ROOT / "msg_defs" / "uavjam_msgs" / "msg" / "Plan.msg").read_text()
    consts = dict(re.findall(r'^string OBJECTIVE_(\w+)="([^"]*)"\s*$', text, re.M))
    assert consts, "no OBJECTIVE_* constants found in Plan.msg"
    assert {k: Objective[k].value for k in consts} == consts  # each constant is a member
    assert set(consts) == {o.name for o in Objective}  # and each member has a constant


def test_launch_help_lists_every_objective():
    tree = ast.parse((ROOT / "launch" / "uavjam.launch.py").read_text())
    arg = next(c for c in ast.walk(tree) if isinstance(c, ast.Call)
               and getattr(c.func, "id", None) == "DeclareLaunchArgument"
               and ast.literal_eval(c.args[0]) == "objective")
    kw = {k.arg: k.value for k in arg.keywords}
    # The help is built from the enum's list: evaluate it with that list only.
    help_text = eval(compile(ast.Expression(kw["description"]), "launch", "eval"),
                     {"OBJECTIVES": ALL})
    assert help_text.split(" | ") == [o.value for o in Objective]
    assert "cvar" in help_text and "coverage" in help_text


def _plan_json_before(tmp_path: Path, objective: str) -> bytes:
    """The plan file the code at BEFORE writes for the small scenario."""
    src = tmp_path / "before"
    src.mkdir()
    tar = subprocess.run(["git", "-C", str(ROOT), "archive", BEFORE, "uavjam_ros"],
                         capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(src)], input=tar, check=True)
    out = tmp_path / f"{objective}-before.json"
    code = ("import sys; from uavjam_ros.planning import make_plan; "
            "from uavjam_ros.planfile import write_plan; "
            "from uavjam_ros.scenario import Scenario; "
            f"o = make_plan(Scenario().replace(**{SMALL!r}), {objective!r}, "
            "eve_xy_m=(150.0, 250.0) if sys.argv[2] == 'hover' else None); "
            "o.plan.solve_s = 0.0; write_plan(sys.argv[1], o.plan)")
    subprocess.run([sys.executable, "-c", code, str(out), objective], cwd=src, check=True,
                   env={"PYTHONPATH": str(src), "PATH": "/usr/bin:/bin"})
    return out.read_bytes()


@pytest.mark.parametrize("objective", [Objective.STRAIGHT.value, Objective.HOVER.value])
def test_plan_file_unchanged_by_metrics(tmp_path, objective):
    from uavjam_ros.planning import make_plan

    out = make_plan(Scenario().replace(**SMALL), objective,
                    eve_xy_m=(150.0, 250.0) if objective == Objective.HOVER else None)
    out.plan.solve_s = 0.0  # the one wall-clock field
    write_plan(tmp_path / "after.json", out.plan)
    after = json.loads((tmp_path / "after.json").read_bytes())
    before = json.loads(_plan_json_before(tmp_path, objective))
    # the plan itself (scenario, slots, every array) to the byte; the figures scored from it
    # to 1e-12 relative: issue 17's faster evaluation sums in another order (1e-16 moves)
    figures = ("metrics", "history")
    assert {k: v for k, v in after.items() if k not in figures} == {
        k: v for k, v in before.items() if k not in figures}
    for key in figures:
        _assert_numbers_close(after[key], before[key], key)


def _assert_numbers_close(a, b, where: str) -> None:
    """The same JSON structure, floats within 1e-12 relative, everything else equal."""
    if isinstance(b, dict):
        assert isinstance(a, dict) and a.keys() == b.keys(), where
        for k in b:
            _assert_numbers_close(a[k], b[k], f"{where}.{k}")
    elif isinstance(b, list):
        assert isinstance(a, list) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_numbers_close(x, y, f"{where}[{i}]")
    elif isinstance(b, float) and not isinstance(b, bool):
        assert a == pytest.approx(b, rel=1e-12, abs=1e-15), where
    else:
        assert a == b, where


def test_metrics_round_trip_and_types():
    sc = Scenario().replace(**SMALL)
    m = metrics.evaluate_plan(baselines.straight(sc), exact=True)
    assert isinstance(m, Metrics) and m.exact_ergodic is not None
    d = json.loads(json.dumps(m.to_dict()))
    back = Metrics.from_dict(d)
    assert back == m
    assert back.to_dict() == d
    assert [c.eve_m[:2] for c in m.at_candidates] == [tuple(e[:2]) for e in sc.eve_candidates_m]
    with pytest.raises(AttributeError):  # frozen
        m.expected_bps_hz = 1.0  # type: ignore[misc]
    no_exact = metrics.evaluate_plan(baselines.straight(sc), exact=False)
    assert "exact_ergodic" not in no_exact.to_dict()


@pytest.mark.parametrize("change, where", [
    (lambda d: d.pop("worst_bps_hz"), "metrics.worst_bps_hz: missing"),
    (lambda d: d.update(coverage="x"), "metrics.coverage: must be a finite number"),
    (lambda d: d["at_candidates"][0].update(eve_m=[1, 2]), "metrics.at_candidates[0].eve_m"),
    (lambda d: d["evaluation_set"].update(points=0), "metrics.evaluation_set.points"),
])
def test_metrics_from_dict_names_the_bad_key(change, where):
    d = metrics.evaluate_plan(baselines.straight(Scenario().replace(**SMALL)),
                              exact=False).to_dict()
    change(d)
    with pytest.raises(PlanFileError, match=re.escape(where)):
        Metrics.from_dict(d)


def test_plan_file_metrics_read_back_typed(tmp_path):
    from uavjam_ros.planning import make_plan

    out = make_plan(Scenario().replace(**SMALL), Objective.STRAIGHT, exact_metrics=False)
    write_plan(tmp_path / "p.json", out.plan)
    plan = plan_from_dict(json.loads((tmp_path / "p.json").read_text()))
    assert Metrics.from_dict(plan.metrics) == out.metrics
    assert out.metrics.objective_bps_hz == out.metrics.expected_bps_hz  # a baseline's


def _error_classes_outside_errors_py() -> list[str]:
    """Public exception classes defined outside errors.py (mavlink/ has its own section)."""
    pkg = ROOT / "uavjam_ros"
    found = []
    for path in pkg.rglob("*.py"):
        rel = path.relative_to(pkg)
        if rel.parts[0] == "mavlink" or rel.name == "errors.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
                bases = [getattr(b, "id", getattr(b, "attr", "")) for b in node.bases]
                if any(b.endswith(("Error", "Exception", "Failed")) for b in bases):
                    found.append(f"{rel}:{node.name}")
    return found


def test_every_error_class_is_in_errors_py():
    assert _error_classes_outside_errors_py() == []


@pytest.mark.parametrize("name, status", [
    ("UsageError", 2), ("ScenarioError", 2), ("PlanFileError", 2), ("ObjectiveError", 2),
    ("StartError", 2), ("BagError", 2), ("MessageError", 2), ("VehicleError", 1),
    ("SolveError", 1), ("ConicError", 1), ("SolveFailed", 1), ("InfeasiblePlanError", 1),
])
def test_cli_maps_each_branch_to_its_exit_status(monkeypatch, capsys, name, status):
    """cli.main turns any UavjamError into one line and errors.exit_code's status."""
    from uavjam_ros import cli, errors
    from uavjam_ros.commands import evaluate

    cls = getattr(errors, name)
    exc = cls("field", "why") if cls is errors.MessageError else cls("what went wrong")

    def fail(args):
        raise exc

    monkeypatch.setattr(evaluate, "run", fail)
    assert cli.main(["evaluate", "x.json"]) == status == errors.exit_code(exc)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("uavjam evaluate: ")
