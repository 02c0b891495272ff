"""The closed loop: receding-horizon re-planning from the measured state with feedback in
between, with default planner options, and its gates (which can fail)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sphere_rotors.io.scenario_files import parse_scenario
from sphere_rotors.planning.feedback import FeedbackOptions
from sphere_rotors.planning.methods import planner_for
from sphere_rotors.planning.planner_options import PlannerOptions
from sphere_rotors.planning.state import wrapped_difference
from sphere_rotors.planning.status import Status
from sphere_rotors.simulation.closed_loop import APPROACH, StepRule, _growth, steer_receding
from sphere_rotors.simulation.faults import Faults
from sphere_rotors.simulation.pipeline import run_pipeline
from sphere_rotors.simulation.plant import PlantRun
from sphere_rotors.simulation.robot import build_robot

START = [0.0, 0.0, 0.6, 0.4, 0.3]
GOAL = [0.0, 0.0, 0.0, 0.0, 0.0]
TOL = 1e-3


def closed_loop(simulation=None, faults=None, feedback=None, planner=None):
    data = {"name": "cl", "start": START, "goal": GOAL, "robot": {"k": 4.0},
            "simulation": {"closed_loop": True, **(simulation or {})}}  # fmt: skip
    for key, table in (("faults", faults), ("feedback", feedback), ("planner", planner)):
        if table:
            data[key] = table
    return run_pipeline(parse_scenario(data))


@pytest.fixture(scope="module")
def wrong_k():
    return closed_loop({"planner_k_scale": 1.3})


@pytest.mark.slow
def test_the_closed_loop_reaches_the_goal_with_default_planner_options(wrong_k):
    run = wrong_k
    cl = run.closed_loop
    assert run.scenario.planner == PlannerOptions()  # no [planner] table
    assert max(run.goal_error) > 0.05  # the open loop misses with k × 1.3
    assert cl.status is Status.CONVERGED and cl.passed and run.passed, run.cause
    assert max(cl.errors) <= TOL
    # The two errors are reported apart: to the goal (true state) and to the plan tracked.
    assert max(cl.tracking_error) <= FeedbackOptions().tracking_tolerance
    assert max(cl.tracking_error) > 10 * max(cl.errors)
    assert cl.gates.passed and cl.gates.slip_max < 1e-4
    assert cl.iterations["plans"] > 1
    # It re-plans with the scenario's planner: the minimum-time motion, a few parts at a time.
    assert {g.split()[0] for s in cl.stretches for g in s.parts.split(", ")} <= {
        "optimal",
        "cruise",
        "trivial_start",
        "trivial_end",
        "heading",
        "position",
    }
    assert any(s.parts.startswith("optimal") for s in cl.stretches)
    # Within APPROACH of the goal it makes the final approach with steering plans (a
    # minimum-time correction of a small error would roll a loop of about its square root).
    first = {}
    for i, s in enumerate(cl.stretches):
        first.setdefault(s.plan, i)
    late = [s for s in cl.stretches
            if first[s.plan] > 0
            and max(np.abs(wrapped_difference(cl.stretches[first[s.plan] - 1].measured, GOAL)))
            <= APPROACH]  # fmt: skip
    assert late and not any(s.parts.startswith("optimal") for s in late)
    assert max(s.worst for s in cl.stretches) <= FeedbackOptions().tracking_tolerance
    # Its estimate is what it judged on; without estimate noise it is the true state averaged
    # over the second half of the last rest (the robot creeps by micrometres meanwhile).
    assert np.abs(wrapped_difference(cl.estimate, cl.final_state)).max() < 1e-5


@pytest.mark.slow
def test_every_stretch_is_timed_within_the_limits(wrong_k):
    """No rotor-speed jump is played: the commands stay inside the ctrlrange and the friction
    demand measured in MuJoCo within the gate (the old loop failed on −378 rad/s here)."""
    run = wrong_k
    cl = run.closed_loop
    assert np.abs(cl.trace.command).max() <= run.robot.ctrl_limit
    assert cl.gates.friction_demand_max <= run.scenario.simulation.friction_gate * run.robot.mu


@pytest.mark.slow
@pytest.mark.parametrize(
    ("feedback", "simulation", "gate", "planner"),
    [
        # The steering loop sizes its steps to hold the tracking tolerance; a first step far
        # too large for the planner's wrong k breaks it. The violation is in the first stretch
        # (t = 0.96 s): three plans show it (the full run takes 150 plans, a minute, to end at
        # the goal with the same gate failed).
        (
            {"tracking_tolerance": 1e-3, "initial_step": 1.0, "max_replans": 3},
            {"planner_k_scale": 1.3},
            "error to plan",
            {"method": "steering"},
        ),
        # The receding loop cuts its stretches to hold it, but never below one part.
        (
            {"tracking_tolerance": 1e-6, "max_replans": 2},
            {"planner_k_scale": 1.3},
            "error to plan",
            None,
        ),
        ({}, {"friction_gate": 0.2}, "friction demand", None),
        ({}, {"slip_tolerance": 1e-9}, "slip", None),
    ],
)
def test_the_gates_under_feedback_can_fail(feedback, simulation, gate, planner):
    """Each gate of the closed loop, made strict enough, fails the run and says why (a short
    run)."""
    run = closed_loop(simulation, feedback=feedback, planner=planner)
    cl = run.closed_loop
    assert not run.passed and not cl.gates.passed
    assert any(gate in r for r in cl.gates.reasons), cl.gates.reasons
    assert gate in run.cause


@pytest.mark.slow
def test_the_goal_gate_can_fail():
    run = closed_loop({"planner_k_scale": 1.3}, feedback={"max_replans": 1})
    cl = run.closed_loop
    assert cl.status is Status.MAX_ITERATIONS and not run.passed
    assert "error to the goal" in run.cause and max(cl.errors) > TOL


@pytest.mark.slow
def test_a_push_is_absorbed_by_the_closed_loop_and_not_by_the_open_loop():
    run = closed_loop(faults={"push_impulse": 1.0, "push_time": 1.0, "push_bearing": 1.0})
    assert max(run.goal_error) > 0.05  # the open loop, pushed
    assert run.closed_loop.passed, run.cause


@pytest.mark.slow
def test_noisy_estimates_are_reproducible():
    faults = {"angle_noise": 2e-4, "position_noise": 2e-4, "seed": 4}
    a, b = closed_loop(faults=faults), closed_loop(faults=faults)
    assert np.array_equal(a.closed_loop.trace.state, b.closed_loop.trace.state)
    assert a.closed_loop.passed, a.cause


def test_the_step_rule_sizes_steps_on_the_measured_deviation():
    budget = 0.1
    assert _growth(budget / 1.5, budget) == pytest.approx(1.5)  # grow like the deviation,
    assert _growth(budget / 4, budget) == pytest.approx(2.0)  # by at most 2 near the budget,
    assert _growth(budget / 1e4, budget) == pytest.approx(100.0)  # by √ far below it
    assert _growth(4 * budget, budget) == pytest.approx(4**-1.5)  # shrink like its 2/3 power
    rule = StepRule((0.05, 0.05))
    start = np.array([0.0, 0.0, 1.0, 0.0, 0.0])
    predicted = np.array([0.0, 0.0, 0.95, 0.0, 0.0])
    measured = np.array([0.0, 0.0, 0.90, 0.0, 0.0])  # twice the planned heading change
    after = rule.after({"heading"}, start, predicted, measured, 0.075, budget)
    assert after.gain[0] == pytest.approx(2.0) and after.gain[1] == 1.0
    assert after.step[0] == pytest.approx(0.05 * 0.1 / 0.075) and after.step[1] == 0.05
    # The next target aims at half the heading change (the plant doubles it), clipped.
    from sphere_rotors.planning.params import RobotParams

    p = RobotParams(R=1.0, k=4.0, c=0.05)
    x, goal = np.array([0.0, 0.0, 0.5, 0.0, 0.0]), np.zeros(5)
    t = after.target(x, goal, p, 1e-3)
    assert t[2] == pytest.approx(0.5 - after.step[0])  # half the way, clipped to the cap
    t = StepRule((1.0, 1.0), (2.0, 1.0)).target(x, goal, p, 1e-3)
    assert t[2] == pytest.approx(0.5 - 0.25)  # half the way
    assert StepRule((1.0, 1.0)).target(x, goal, p, 1e-3) is goal  # nothing to change
    # Exact rolls tell nothing about the steps: the rule is unchanged by them.
    assert rule.after({"trivial_start"}, start, predicted, measured, 0.05, budget) == rule


def test_the_target_does_not_flip_as_the_plant_rolls_over_the_north_pole():
    # A straight roll towards the goal from its image 30 m along x: half a turn on (the contact point at
    # the north pole), the geodesic to the south pole turns back, and the plain image jumps by
    # 2πR. The loop's target must not jump with it (it kept the 30 m k × 1.3 case rolling to and
    # fro half a turn from the goal for 800 plans): the image taken is the one towards the goal.
    from sphere_rotors.planning.params import RobotParams
    from sphere_rotors.planning.trivial import GeodesicRoll, south_pole_image

    p = RobotParams(R=1.0, k=4.0, c=0.05)
    goal = np.zeros(5)
    roll = GeodesicRoll(
        "r", (0.0, 0.0, 0.5, 30.0, 0.0), np.array([0.0, -1.0, 0.0]), 2 * np.pi, 2 * np.pi, p.R
    )  # fmt: skip  (1 rad/s: local time is the angle)
    before, after = roll.state(np.pi - 0.01), roll.state(np.pi + 0.01)
    plain = [south_pole_image(s, p)[3:5] for s in (before, after)]
    assert np.linalg.norm(plain[1] - plain[0]) == pytest.approx(2 * np.pi, rel=1e-3)  # the jump
    towards = [south_pole_image(s, p, towards=goal[3:5])[3:5] for s in (before, after)]
    assert np.linalg.norm(towards[1] - towards[0]) < 0.05
    assert np.linalg.norm(towards[0]) < np.linalg.norm(plain[0])  # the goal's side of the two
    # The same orientation either way round: only the centre differs.
    np.testing.assert_allclose(south_pole_image(before, p, towards=goal[3:5])[2],
                               south_pole_image(before, p)[2])  # fmt: skip
    rule = StepRule((math.inf, math.inf), (1.3, 1.3))  # the plant moves 1.3 × the plan
    t0, t1 = (rule.target(s, goal, p, 1e-3) for s in (before, after))
    assert np.linalg.norm(t1[3:5] - t0[3:5]) < 0.05
    # In the lower hemisphere the plain image stands (the way round is undefined at the pole).
    low = roll.state(0.3)
    np.testing.assert_array_equal(south_pole_image(low, p, towards=(100.0, 0.0)),
                                  south_pole_image(low, p))  # fmt: skip


@pytest.mark.slow
def test_steer_receding_on_its_own():
    robot = build_robot(k=4.0)
    run = PlantRun(robot, Faults(), 0, START, GOAL)
    planner = planner_for(PlannerOptions(), robot.planner_params)
    res = steer_receding(START, GOAL, planner, robot, run, FeedbackOptions(initial_step=1.0))
    assert res.passed and max(res.errors) <= TOL
    assert math.isnan(res.time_scale)


@pytest.mark.slow
def test_a_loop_that_cycles_fails_after_the_stall_window():
    """A planner that aims by turns at two points off the goal (the error to the goal cycles
    between theirs): with ``stall`` = 3 the loop fails after 3 plans without progress, naming
    it; without ``stall`` only the plan budget would end it."""
    robot = build_robot(k=4.0)
    run = PlantRun(robot, Faults(), 0, START, GOAL)
    inner = planner_for(PlannerOptions(), robot.planner_params)
    points = (np.array([0.0, 0.0, 0.3, 0.2, 0.1]), np.array([0.0, 0.0, 0.5, 0.3, 0.3]))
    calls = [0]

    def cycling(x, target, tol):
        calls[0] += 1
        return inner(x, points[calls[0] % 2], tol)

    o = FeedbackOptions(initial_step=1.0, max_replans=40)
    res = steer_receding(START, GOAL, cycling, robot, run, o, stall=3)
    assert res.status is Status.FAILED and "no progress in 3 plans" in res.message, res.message
    assert "cycles or diverges" in res.message
    assert res.iterations["plans"] <= 3 + 3  # the window after the best error, not the budget
