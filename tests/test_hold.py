"""Holding the goal after a converged closed loop (``[feedback] hold_time``, issue 34): the
station keeping, its figures, its verdict, the option's errors and the campaign's columns."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sphere_rotors.batch.rows import arrow_schema, outcome_columns
from sphere_rotors.cli import main
from sphere_rotors.io.scenario_files import parse_scenario
from sphere_rotors.planning.feedback import FeedbackOptions
from sphere_rotors.planning.methods import planner_for
from sphere_rotors.planning.model import pose_derivative
from sphere_rotors.planning.orientation import orientation_matrix
from sphere_rotors.planning.params import ParameterError
from sphere_rotors.planning.planner_options import PlannerOptions
from sphere_rotors.planning.state import wrapped_difference
from sphere_rotors.simulation.closed_loop import steer_receding
from sphere_rotors.simulation.faults import Faults
from sphere_rotors.simulation.hold import HOLD_PART, hold_goal, rolling_gain
from sphere_rotors.simulation.pipeline import run_pipeline
from sphere_rotors.simulation.plant import PlantRun, plant_for
from sphere_rotors.simulation.robot import build_robot

START = [0.0, 0.0, 0.6, 0.4, 0.3]
GOAL = [0.0, 0.0, 0.0, 0.0, 0.0]
HOLD = 2.0


#: Bad ``[feedback] hold_time`` values and what the error says.
BAD_HOLD_TIMES = {
    "-1": "[feedback] hold_time: -1 is outside the supported range [0, 3600]",
    "inf": "[feedback] hold_time", "nan": "[feedback] hold_time",
    '"long"': "[feedback] hold_time: 'long' is not a number",
}  # fmt: skip


def test_bad_hold_times_exit_2_from_the_command_line(capsys, tmp_path):
    for value, words in BAD_HOLD_TIMES.items():
        path = tmp_path / "s.toml"
        head = 'name = "s"\nstart = [0, 0, 0.4, 0.3, 0.2]\ngoal = [0, 0, 0, 0, 0]\n'
        path.write_text(f"{head}[feedback]\nhold_time = {value}\n", encoding="utf-8")
        assert main(["plan", str(path)]) == 2, value
        assert words in capsys.readouterr().err, value


def test_the_hold_time_is_checked_where_it_is_declared():
    with pytest.raises(ParameterError, match="hold_time"):
        FeedbackOptions(hold_time=-0.5)
    assert FeedbackOptions(hold_time=2.0).hold_time == 2.0


def test_the_rolling_gain_is_the_models_rate_at_rest():
    """``G`` against the reduced model (6) itself: the rate of ``s = ½ (δp + R S η)`` per unit
    rotor pair speed, at rest at a tilted pose (η̇ = ω there, ṗ = R (ω_y, −ω_x))."""
    robot = build_robot(k=4.0)
    p = robot.planner_params
    pose = np.array([0.3, -0.2, 0.7, 0.0, 0.0])
    rot = orientation_matrix(*pose[:3])
    g = rolling_gain(pose, robot)
    for j in range(2):
        rot_dot, xy_dot = pose_derivative(rot, np.eye(2)[j], p)
        w = (rot_dot @ rot.T)[[2, 0, 1], [1, 2, 0]]  # ω from the skew matrix Ω = Ṙ Rᵀ
        s_dot = 0.5 * (xy_dot + p.R * np.array([w[1], -w[0]]))
        np.testing.assert_allclose(g[:, j], s_dot, rtol=1e-12, atol=1e-15)
    assert abs(np.linalg.det(g)) > 0  # both rolling directions reachable


def _loop(faults: Faults, com_offset_x: float = 0.0):
    robot = build_robot(k=4.0)
    sc = parse_scenario({"name": "h", "start": START, "goal": GOAL, "robot": {"k": 4.0},
                         "simulation": {"closed_loop": True},
                         "faults": {"com_offset_x": com_offset_x}})  # fmt: skip
    run = PlantRun(plant_for(sc, robot), faults, 0, START, GOAL)
    planner = planner_for(PlannerOptions(), robot.planner_params)
    res = steer_receding(START, GOAL, planner, robot, run, FeedbackOptions(initial_step=1.0))
    return robot, run, res


@pytest.mark.slow
def test_a_converged_run_holds_the_goal_and_the_trace_shows_the_hold():
    robot, run, res = _loop(Faults())
    assert res.passed and res.hold_time == 0.0 and math.isnan(res.hold_max_error)
    held = hold_goal(res, GOAL, robot, run, FeedbackOptions(initial_step=1.0, hold_time=HOLD))
    assert held.hold_time == pytest.approx(HOLD, abs=robot.dt)
    assert math.isfinite(held.hold_max_error) and held.hold_max_error <= held.tolerance
    # The figure is the largest true error over the hold, measured on its samples.
    hold = held.trace.segment_part[held.trace.segment] == HOLD_PART
    assert hold.sum() == round(HOLD / robot.dt)
    err = np.abs(wrapped_difference(held.trace.state[hold], GOAL)).max()
    # (The hold's first sample is the loop's last: its error is in the figure.)
    assert held.hold_max_error == pytest.approx(max(err, max(res.errors)), rel=1e-9)
    assert 0.0 < held.hold_headroom <= 1.0
    assert held.duration == pytest.approx(res.duration + HOLD, abs=robot.dt)
    assert held.passed and held.gates.passed, held.reasons
    # The loop's figures stay the loop's: where it converged.
    assert held.errors == res.errors and held.final_state == res.final_state
    for key in ("hold_time", "hold_error", "hold_max_error", "hold_headroom"):
        assert key in held.summary()


@pytest.mark.slow
def test_the_hold_balances_a_centre_of_mass_offset_the_servos_alone_do_not():
    """A 1.5e-4 R offset (the robustness campaign's bound) rolls the robot off the goal by
    gravity: with the servos alone it leaves the tolerance within the hold; the PI keeps it."""
    robot, run, res = _loop(Faults(com_offset_x=1.5e-4), com_offset_x=1.5e-4)
    assert res.passed, res.reasons
    end = run.physics_state().copy()
    o = FeedbackOptions(initial_step=1.0, hold_time=HOLD)
    held = hold_goal(res, GOAL, robot, run, o)
    run.set_physics_state(end)
    alone = hold_goal(res, GOAL, robot, run, replace(o, feedback=False))
    assert held.passed, held.reasons
    assert not alone.passed and alone.hold_max_error > 3 * alone.tolerance
    assert any(r.startswith("hold: error to the goal") for r in alone.reasons), alone.reasons
    # Held by accelerating the rotors: some of their speed headroom spent.
    assert held.hold_headroom < 1.0


def _scenario(faults=None, hold=HOLD):
    data = {"name": "hold", "start": START, "goal": GOAL, "robot": {"k": 4.0},
            "simulation": {"closed_loop": True},
            "feedback": {"initial_step": 1.0, "hold_time": hold}}  # fmt: skip
    if faults:
        data["faults"] = faults
    return parse_scenario(data)


@pytest.fixture(scope="module")
def held_run():
    return run_pipeline(_scenario())


@pytest.mark.slow
def test_the_pipeline_holds_and_the_row_has_the_holds_columns(held_run):
    run = held_run
    cl = run.closed_loop
    assert run.passed and cl.hold_time == pytest.approx(HOLD, abs=1e-9), run.cause
    rec = run.to_dict()
    assert rec["closed_loop"]["hold_max_error"] == cl.hold_max_error
    row = outcome_columns(rec, run.plan.plan, {})
    assert row["closed_loop_hold_max_error"] == pytest.approx(cl.hold_max_error)
    assert row["closed_loop_hold_headroom"] == pytest.approx(cl.hold_headroom)
    names = arrow_schema().names
    assert {"closed_loop_hold_max_error", "closed_loop_hold_headroom"} <= set(names)


@pytest.mark.slow
def test_a_push_during_the_hold_fails_the_run_naming_the_hold(held_run):
    """The same run pushed half a second into the hold (the loop itself is not touched: the
    push falls after it converged)."""
    t = held_run.closed_loop.duration - HOLD + 0.5
    run = run_pipeline(_scenario({"push_impulse": 2.0, "push_time": t}))
    cl = run.closed_loop
    assert cl.converged and max(cl.errors) <= cl.tolerance  # the loop as before
    assert not run.passed and cl.hold_max_error > cl.tolerance
    assert "hold: error to the goal" in run.cause, run.cause
    assert cl.playback.push_force.size and np.abs(cl.playback.push_force).max() > 0


@pytest.mark.slow
def test_the_realtime_loop_is_held_the_same_way():
    """The hold follows either loop: the real-time loop's result keeps its own figures."""
    data = {"name": "rt_hold", "start": START, "goal": GOAL, "robot": {"k": 4.0},
            "simulation": {"closed_loop": True, "planner_k_scale": 1.3},
            "feedback": {"loop": "realtime", "hold_time": HOLD},
            "faults": {"com_offset_y": 1e-4}}  # fmt: skip
    cl = run_pipeline(parse_scenario(data)).closed_loop
    assert cl.loop == "realtime" and cl.replans, cl.message
    assert cl.hold_time == pytest.approx(HOLD, abs=1e-9)
    assert cl.hold_max_error <= cl.tolerance and cl.passed, cl.reasons
    assert cl.trace.segment_part[cl.trace.segment[-1]] == HOLD_PART
    # The real-time figures are the motion's: the hold is left out of them.
    assert cl.motion_duration == pytest.approx(cl.duration - HOLD, abs=1e-9)
    assert cl.time_ratio == pytest.approx(cl.motion_duration / cl.open_loop_time)
