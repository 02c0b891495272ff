"""Exact replay (issue 36): ``plan_exact.json`` rebuilds a plan's end state with a user's own
integrator. The code of docs/replay.md (numpy, scipy and json only) is run on the export, loaded
as plain JSON, and its end state is compared with the planner's."""

from __future__ import annotations

import json
import math
import re
import time
from pathlib import Path

import numpy as np
import pytest

from sphere_rotors.app.jsonio import json_text
from sphere_rotors.app.scenario_files import Scenario, load_scenario
from sphere_rotors.planning.methods import plan_by_method
from sphere_rotors.planning.model import control_matrix_H
from sphere_rotors.planning.params import RobotParams
from sphere_rotors.planning.replay import FORMAT, VERSION, replay_export
from sphere_rotors.planning.state import in_radii, wrapped_difference

DOC = Path(__file__).resolve().parent.parent / "docs" / "replay.md"


@pytest.fixture(scope="module")
def user_code() -> dict:
    """The namespace of the docs page's code block (not run as a script)."""
    (code,) = re.findall(r"```python\n(.*?)```", DOC.read_text(encoding="utf-8"), re.S)
    namespace: dict = {"__name__": "replay_doc"}
    exec(compile(code, str(DOC), "exec"), namespace)
    return namespace


def _planned(scenario: Scenario):
    from sphere_rotors.planning.timing.options import TimingOptions
    from sphere_rotors.simulation.pipeline import planner_params, robot_for

    robot = robot_for(scenario)
    params = planner_params(scenario, robot)
    limits = robot.time_limits(TimingOptions.of(scenario.simulation))
    return plan_by_method(scenario.start, scenario.goal, params, scenario.planner, limits)


def test_the_pages_model_is_the_librarys(user_code):
    """The page's H (written from (7)-(8)) is :func:`control_matrix_H`, through the singular
    line ϑ = ±π/2 too."""
    rng = np.random.default_rng(3)
    params = RobotParams(R=0.7, k=2.5, c=0.021)
    states = rng.uniform([-7, -1.4, -7, -5, -5], [7, 1.4, 7, 5, 5], (50, 5)).tolist()
    for x in [*states, [math.pi / 2, 0.3, 1.0, 0.0, 0.0]]:
        got = user_code["H"](np.array(x), params.R, params.k, params.c)
        assert np.allclose(got, control_matrix_H(x, params), rtol=1e-13, atol=1e-13)


def _replayed(user_code, result) -> tuple[dict, float]:
    export = json.loads(json_text(replay_export(result)))  # the file, read as plain JSON
    assert export["format"] == FORMAT and export["version"] == VERSION
    assert export["final_state"] == list(result.final_state)
    t0 = time.perf_counter()
    end = user_code["replay"](export)
    print(f"replay {time.perf_counter() - t0:.1f} s")
    err = user_code["errors"](end, export["final_state"], export["params"]["R"])
    # The page's comparison is the planner's: ϑ, ψ modulo 2π, positions in radii.
    ref = in_radii(np.abs(wrapped_difference(end, result.final_state)), result.plan.params.R)
    assert np.allclose(err, ref, rtol=1e-9, atol=1e-15)
    return export, float(err.max())


@pytest.mark.slow
def test_a_30_m_minimum_time_plan_replays_to_the_planners_end_state(user_code):
    result = _planned(Scenario(name="long", start=(0.0,) * 5, goal=(0.0, 0.0, 0.0, 30.0, 0.0)))
    assert result.method == "optimal" and result.converged
    export, worst = _replayed(user_code, result)
    assert {p["type"] for s in export["segments"] for p in s["pieces"]} == {"rotor_speeds"}
    print(f"30 m minimum-time plan: replayed end state within {worst:.2e} of the planner's")
    assert worst <= result.options.tol
    assert worst <= 1e-7  # the integrator's accuracy, far inside tol


@pytest.mark.slow
def test_the_papers_steering_plan_replays_to_the_planners_end_state(user_code):
    result = _planned(load_scenario("paper_k2.5"))
    assert result.method == "steering" and result.converged
    export, worst = _replayed(user_code, result)
    assert {p["type"] for s in export["segments"] for p in s["pieces"]} == {"circle"}
    print(f"paper_k2.5 steering plan: replayed end state within {worst:.2e} of the planner's")
    assert worst <= result.options.tol
    assert worst <= 1e-7


def test_rolls_and_the_quintic_law_replay_too(user_code):
    """Off the pole the steering plan starts and ends with geodesic rolls (constant rotor
    speeds); the quintic timing law re-times, the end state is the nominal-time one."""
    from sphere_rotors.planning.planner_options import PlannerOptions

    params = RobotParams(R=1.0, k=2.5, c=0.02)
    opts = PlannerOptions(method="steering", timing="quintic", tol=1e-3)
    result = plan_by_method((0.4, -0.3, 1.0, 0.5, -0.2), (-0.2, 0.3, 0.2, 0.0, 0.4), params, opts)
    assert result.converged
    export, worst = _replayed(user_code, result)
    types = [p["type"] for s in export["segments"] for p in s["pieces"]]
    assert types[0] == types[-1] == "rotor_speeds" and "circle" in types
    assert export["timing"] == "quintic" and worst <= 1e-7


@pytest.mark.slow
def test_a_refined_plan_replays_too(user_code):
    from sphere_rotors.planning.planner_options import PlannerOptions

    params = RobotParams(R=1.0, k=2.5, c=0.02)
    opts = PlannerOptions(method="steering", optimize="rotor_effort")
    result = plan_by_method((0.0, 0.0, 0.6, 0.4, 0.3), (0.0,) * 5, params, opts)
    assert result.refinement is not None and result.refinement.converged
    export, worst = _replayed(user_code, result)
    assert [p["type"] for s in export["segments"] for p in s["pieces"]] == ["ritz"]
    print(f"refined plan: replayed end state within {worst:.2e} of the planner's")
    assert worst <= result.options.tol and worst <= 1e-7


def test_plan_export_writes_the_file_and_refuses_a_folder(tmp_path, capsys):
    from sphere_rotors.cli import main

    target = tmp_path / "sub" / "plan_exact.json"
    args = ["plan", "--start", "0,0,0.5,0.3,0.2", "--goal", "0,0,0,0,0", "--method", "steering"]
    assert main([*args, "--export", str(target)]) == 0
    export = json.loads(target.read_text(encoding="utf-8"))
    assert export["format"] == FORMAT and export["segments"] and export["tol"] == 1e-3
    assert export["final_state"] == pytest.approx(export["goal"], abs=1e-3)
    with pytest.raises(SystemExit) as e:
        main([*args, "--export", str(tmp_path)])
    assert e.value.code == 2 and "is a folder" in capsys.readouterr().err
