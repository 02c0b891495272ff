"""A start that is its goal (within tol) gives an empty, converged plan of zero length for every
method, on and off the south pole; ``plan`` and ``play`` handle it (issue 36: on c85190e off the
pole it was a 1.44 s out-and-back roll with "knots must increase" in the message)."""

from __future__ import annotations

import json

import pytest

from sphere_rotors.cli import main
from sphere_rotors.planning.methods import plan_by_method
from sphere_rotors.planning.params import RobotParams
from sphere_rotors.planning.planner import AT_GOAL
from sphere_rotors.planning.planner_options import PlannerOptions

OFF_POLE = "0.3,0.2,0.5,1,1"
ON_POLE = "0,0,0.5,1,1"


@pytest.mark.parametrize("method", ["optimal", "steering"])
@pytest.mark.parametrize("state", [OFF_POLE, ON_POLE], ids=["off_pole", "on_pole"])
def test_plan_of_a_start_that_is_its_goal_is_empty_and_converged(capsys, state, method):
    assert main(["plan", "--start", state, "--goal", state, "--method", method, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "converged" and out["converged"]
    assert out["method"] == method and out["message"] == AT_GOAL
    assert out["duration"] == 0.0 and out["parts"] == [] and out["final_error"] == 0.0
    assert out["final_state"] == [float(v) for v in state.split(",")]
    assert "knots" not in json.dumps(out)
    # The text output too.
    assert main(["plan", "--start", state, "--goal", state, "--method", method]) == 0
    text = capsys.readouterr().out
    assert "duration   0.00 s of motion" in text and "started from" not in text


def test_within_tol_is_at_the_goal_and_beyond_it_is_a_motion():
    params = RobotParams(R=1.0, k=2.5, c=0.02)
    start = (0.3, 0.2, 0.5, 1.0, 1.0)
    opts = PlannerOptions(method="steering", tol=1e-3)
    near = plan_by_method(start, (0.3, 0.2, 0.5, 1.0 + 9e-4, 1.0), params, opts)
    assert near.converged and near.duration == 0.0 and near.final_error == pytest.approx(9e-4)
    far = plan_by_method(start, (0.3, 0.2, 0.5, 1.0 + 2e-3, 1.0), params, opts)
    assert far.converged and far.duration > 0.0 and far.final_error <= 1e-3
    assert far.message != AT_GOAL


@pytest.mark.slow
def test_play_of_a_start_that_is_its_goal_passes(tmp_path, capsys):
    scenario = tmp_path / "same.toml"
    scenario.write_text('name = "same"\nstart = [0.3, 0.2, 0.5, 1, 1]\n'
                        'goal = [0.3, 0.2, 0.5, 1, 1]\n', encoding="utf-8")  # fmt: skip
    out = tmp_path / "out"
    assert main(["play", str(scenario), "--out", str(out), "--no-video", "--no-progress"]) == 0
    report = json.loads((out / "report.json").read_text(encoding="utf-8"))
    assert report["passed"], report
    plan = json.loads((out / "plan.json").read_text(encoding="utf-8"))
    assert plan["duration"] == 0.0 and plan["message"] == AT_GOAL
