"""The planner's ``method``: the minimum-time motion by default, the steering plan as its named
alternative, fallback and warm start (planning/methods.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sphere_rotors.app.scenario_files import load_scenario
from sphere_rotors.planning.methods import plan_by_method
from sphere_rotors.planning.optimal.motion import MotionOptions
from sphere_rotors.planning.params import ParameterError
from sphere_rotors.planning.planner import PlannerOptions, plan_motion
from sphere_rotors.planning.state import wrapped_difference
from sphere_rotors.planning.status import Status
from sphere_rotors.planning.timing import plan_demand, time_plan
from sphere_rotors.simulation.pipeline import robot_for
from sphere_rotors.simulation.robot import build_robot

START = (0.3, -0.2, 1.0, 0.0, 0.0)
GOAL = (-0.4, 0.5, -2.0, 3.0, -1.5)


@pytest.fixture(scope="module")
def robot():
    return build_robot()


@pytest.fixture(scope="module")
def default(robot):
    return plan_by_method(START, GOAL, robot.planner_params, None, robot.time_limits())


def test_the_default_method_is_the_minimum_time_motion(default):
    assert PlannerOptions().method == "optimal"
    assert default.method == "optimal" and default.converged, default.message
    assert default.optimal is not None and default.optimal.status is Status.CONVERGED
    errs = np.abs(wrapped_difference(default.plan.final_state, GOAL))
    assert errs.max() <= 1e-9  # the polished end
    assert [p.name for p in default.parts] == ["launch", "landing"]
    data = default.to_dict()
    assert data["method"] == "optimal" and data["optimal"]["status"] == "converged"
    assert data["options"]["method"] == "optimal"


@pytest.mark.slow
def test_it_is_never_slower_than_the_steering_plan(robot, default):
    """Both executed with the time-optimal timing under the same limits (the steering plan is
    the one the optimiser was compared with: the default planner options)."""
    steer = plan_motion(START, GOAL, robot.planner_params)
    limits = robot.time_limits()
    fast = time_plan(default.plan, limits, "optimal")
    slow = time_plan(steer.plan, limits, "optimal")
    assert fast.ok and slow.ok
    assert fast.executed_duration < slow.executed_duration
    # ... and by far: the steering plan's figure-eights take several times longer.
    assert fast.executed_duration < 0.5 * slow.executed_duration


def test_method_steering_is_the_steering_plan_alone(robot):
    opts = PlannerOptions(method="steering")
    res = plan_by_method(START, GOAL, robot.planner_params, opts, robot.time_limits())
    ref = plan_motion(START, GOAL, robot.planner_params, opts)
    assert res.method == "steering" and res.optimal is None
    assert res.final_state == ref.final_state and res.message == ref.message
    assert res.to_dict()["optimal"] is None


def test_without_limits_it_plans_the_steering_plan_and_says_so(robot):
    res = plan_by_method(START, GOAL, robot.planner_params)
    assert res.method == "steering" and res.converged
    assert "optimal motion not run" in res.message
    assert any("needs the robot's limits" in w for w in res.warnings)


@pytest.mark.slow
def test_a_fallback_keeps_the_steering_plan_and_says_why(robot):
    """A time cap at the rigorous lower bound leaves the optimiser nothing feasible: the plan is
    the steering plan, converged, with the optimiser's status ``fallback`` in the JSON."""
    res = plan_by_method(START, GOAL, robot.planner_params, None, robot.time_limits(),
                         motion=MotionOptions(starts=1, time_cap=1.0, time_slack=0.0))  # fmt: skip
    ref = plan_motion(START, GOAL, robot.planner_params)
    assert res.method == "steering" and res.converged
    assert res.final_state == ref.final_state
    data = res.to_dict()
    assert data["optimal"]["status"] == "fallback" and data["optimal"]["method"] == "steering"
    assert "steering plan kept" in data["message"]
    assert any(w.startswith("optimal: steering plan kept") for w in data["warnings"])


def test_the_paper_scenarios_keep_the_papers_planner():
    for name in ("paper_k2.5", "paper_k10", "paper_k2.5_refined"):
        assert load_scenario(name).planner.method == "steering", name
    # Every other shipped scenario says nothing, so it gets the default.
    assert load_scenario("general").planner.method == "optimal"


def test_the_paper_case_with_default_options(robot):
    """The issue's case: from (0, 0, 3π/4, 2, 2) to rest at the origin on the paper's robot
    (k = 2.5): the planned minimum time is below the bar of 2.7 s executed, and above the
    rigorous rest-to-rest bound the optimiser reports."""
    paper = robot_for(load_scenario("paper_k2.5"))
    start = (0.0, 0.0, 3 * math.pi / 4, 2.0, 2.0)
    res = plan_by_method(start, (0.0,) * 5, paper.planner_params, None, paper.time_limits())
    assert res.method == "optimal", res.message
    assert res.optimal is not None
    assert res.optimal.lower_bound < res.duration <= 2.7  # type: ignore[attr-defined]


def test_a_bad_method_is_refused():
    with pytest.raises(ParameterError, match="method must be one of"):
        PlannerOptions(method="fastest")


def test_no_phase_shrinks_to_milliseconds():
    """upper_hemisphere_start once gave a landing phase of 45 ms whose polished speeds asked
    for 26 μ of friction between the knots (TOPP then chattered and an actuator saturated):
    each phase now lasts a quarter of the rest-to-rest bound, and a plan over its limits
    between the knots is refused."""
    sc = load_scenario("upper_hemisphere_start")
    robot = robot_for(sc)
    limits = robot.time_limits()
    res = plan_by_method(sc.start, sc.goal, robot.planner_params, None, limits)
    assert res.method == "optimal", res.message
    lower = res.optimal.lower_bound  # type: ignore[attr-defined]
    # IPOPT holds a bound to within its bound_relax_factor (1e-8, relative to max(1, |bound|)).
    assert min(seg.t1 - seg.t0 for seg in res.plan.segments) >= 0.25 * lower - 1e-8
    demand = plan_demand(res.plan, limits)
    assert demand["friction"] <= 1.05 * limits.friction.bound  # (refused beyond 1.25)
    assert demand["speed"] <= 1.05 * limits.speed.bound


class _Seen(Exception):
    """What the optimiser was called with (raised by a stand-in for plan_fastest)."""


def _record_motion(monkeypatch):
    from sphere_rotors.planning import methods

    def fake(start, goal, params, limits, motion=None, *, steering=None):
        raise _Seen(motion)

    monkeypatch.setattr(methods, "plan_fastest", fake)


def test_the_loop_planner_carries_the_optimiser_options(monkeypatch):
    from sphere_rotors.planning.methods import planner_for
    from sphere_rotors.planning.params import RobotParams

    _record_motion(monkeypatch)
    mine = MotionOptions(intervals=12, time_cap=2.0)
    planner = planner_for(PlannerOptions(), RobotParams(R=1.0, k=2.5, c=0.1), object(), mine)
    with pytest.raises(_Seen) as seen:
        planner(np.array(START), np.array(GOAL), 1e-3)
    assert seen.value.args[0] is mine


def test_the_optimal_section_and_flags_reach_the_optimiser(monkeypatch, capsys):
    from sphere_rotors.app.scenario_files import ScenarioError, parse_scenario
    from sphere_rotors.cli import main

    base = {"start": list(START), "goal": list(GOAL)}
    sc = parse_scenario({**base, "optimal": {"time_cap": 2.0, "intervals": 12}})
    assert sc.optimal == MotionOptions(time_cap=2.0, intervals=12)
    assert parse_scenario(base).optimal == MotionOptions()
    with pytest.raises(ScenarioError, match=r"\[optimal\] time_cap"):
        parse_scenario({**base, "optimal": {"time_cap": 0.5}})
    _record_motion(monkeypatch)
    with pytest.raises(_Seen) as seen:
        main(["plan", "paper_k2.5", "--method", "optimal", "--optimal-intervals", "12",
              "--optimal-tol", "1e-4", "--tol", "1e-2"])  # fmt: skip
    assert seen.value.args[0] == MotionOptions(intervals=12, tol=1e-4)  # not the planner's tol
