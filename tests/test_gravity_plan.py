"""Plans for a robot with a centre-of-mass offset (issue 34): the driftless minimum-time plan
polished on the gravity model between states at rest (planning/optimal/gravity_plan.py), checked
by an independent integration (scipy's DOP853) and in MuJoCo, and the refusals that remain."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sphere_rotors.cli import main
from sphere_rotors.io.scenario_files import parse_scenario
from sphere_rotors.planning.gravity import rest_attitude
from sphere_rotors.planning.gravity_model import GravityModel
from sphere_rotors.planning.methods import plan_by_method
from sphere_rotors.planning.optimal import gravity_plan
from sphere_rotors.planning.optimal.gravity_path import GravityPath, dop853_end
from sphere_rotors.planning.optimal.gravity_plan import (
    gravity_excess,
    off_rest_set,
    plan_with_gravity,
)
from sphere_rotors.planning.params import ParameterError
from sphere_rotors.planning.replay import replay_export
from sphere_rotors.planning.state import wrapped_difference
from sphere_rotors.planning.timing.options import TimingOptions
from sphere_rotors.simulation.mjcf import ModelError
from sphere_rotors.simulation.pipeline import plan_scenario, robot_for, run_pipeline

#: 2.5 mm along no body axis; a short motion with a heading change, between states at rest.
OFFSET = tuple(float(v) for v in 0.0025 * np.array([1.0, -1.0, -3.0]) / math.sqrt(11.0))
THETA, PHI = rest_attitude(OFFSET)
START = [THETA, PHI, 0.0, 0.0, 0.0]
GOAL = [THETA, PHI, 0.6, 0.3, 0.15]


def _scenario(**robot):
    return parse_scenario({"name": "offset", "start": START, "goal": GOAL,
                           "robot": {"com_offset": list(OFFSET), **robot}})  # fmt: skip


@pytest.fixture(scope="module")
def run():
    return run_pipeline(_scenario())


@pytest.mark.slow
def test_the_polished_plan_reaches_the_goal_at_rest_on_the_gravity_model(run):
    """The plan's own speeds, integrated by DOP853 (not the polish's Runge-Kutta), end on the
    goal with L(T) = 0 to 1e-6 (the plan's pieces are the gravity model's motion); the driftless
    plan's speeds on the same model miss by more than 1e-3 and end with the shell turning."""
    assert run.plan.converged, run.plan.message
    plan = run.plan.plan
    assert all(isinstance(p, GravityPath) for seg in plan.segments for p in seg.pieces)
    robot = run.robot
    model = GravityModel(robot.planner_params, OFFSET)
    end, L = dop853_end(plan, model)
    assert np.abs(wrapped_difference(end, GOAL)).max() <= 1e-6
    assert np.linalg.norm(L) / model.Jxx <= 1e-6  # the shell's rate left after the end [rad/s]
    assert np.abs(wrapped_difference(plan.final_state, GOAL)).max() <= 1e-9
    drift = plan_by_method(START, GOAL, robot.planner_params, limits=robot.time_limits())
    d_end, d_L = dop853_end(drift.plan, model)
    assert np.abs(wrapped_difference(d_end, GOAL)).max() > 1e-3
    assert np.linalg.norm(d_L) > 1e-2


@pytest.mark.slow
def test_mujoco_plays_the_gravity_plan_open_loop_to_the_goal(run):
    """The robot built with the offset, playing the plan at its own timing, ends within 1e-5 of
    the goal and passes the checks (the error to plan and check (b) against the gravity model).
    Check (d), less the impulse of that model's torque, is at MuJoCo's floor: the momentum is
    not conserved, gravity changes it by 2.4e-3 of the rotors' scale here (measured 1.5e-7)."""
    assert run.playback.time_scale == 1.0
    assert run.passed, run.cause
    assert max(run.goal_error) <= 1e-5
    assert not run.tracked
    assert run.checks.momentum_model == run.checks.fidelity_model
    assert run.checks.momentum_model.startswith("gravity model, offset (")
    assert run.checks.momentum_drift < 1e-6, run.checks.momentum_drift
    # Check (e) against the gravity model's momentum: 4.6e-3 against L = 0 (measured 5.1e-8).
    assert run.checks.realisability_residual < 1e-6, run.checks.realisability_residual


@pytest.mark.slow
def test_the_polished_plan_is_checked_against_the_limits(run):
    """Within the planner's limits (DEMAND_SLACK, as the driftless plan); the same plan under a
    friction margin a tenth of the default is named as exceeding friction."""
    robot = run.robot
    model = GravityModel(robot.planner_params, OFFSET)
    ratio, text = gravity_excess(run.plan.plan, robot.time_limits(), model)
    assert ratio <= 1.0 and text == ""
    tight = robot.time_limits(TimingOptions(friction_margin=0.05))
    ratio, text = gravity_excess(run.plan.plan, tight, model)
    assert ratio > 1.0 and text.startswith("friction ")


def test_a_polished_plan_beyond_the_limits_is_not_converged(monkeypatch):
    """With no slow-down allowed and a friction margin a tenth of the default, the polished
    driftless plan (the gravity NLP's fall-back, forced here: the NLP itself finds a plan within
    these limits) breaks the friction cone: the result is failed, naming the limit, never
    converged."""
    monkeypatch.setattr(gravity_plan, "SLOWDOWNS", 1)
    monkeypatch.setattr(gravity_plan, "nlp_legs", lambda *args: (None, "switched off"))
    robot = robot_for(_scenario())
    tight = robot.time_limits(TimingOptions(friction_margin=0.05))
    result = plan_by_method(START, GOAL, robot.planner_params, limits=tight)
    assert result.converged and result.method == "optimal"
    out = plan_with_gravity(result, GravityModel(robot.planner_params, OFFSET), tight)
    assert not out.converged and out.status.value == "failed"
    assert "exceeds the limits (friction" in out.message
    assert "time scales tried: 1" in out.message
    assert "gravity NLP not used (switched off)" in out.message


@pytest.mark.slow
def test_the_exact_export_names_the_gravity_model(run):
    export = replay_export(run.plan)
    assert export["model"].startswith("the gravity model") and "com_offset" in export["model"]
    pieces = [p for seg in export["segments"] for p in seg["pieces"]]
    assert pieces and all(p["type"] == "rotor_speeds" for p in pieces)
    assert export["final_state"] == pytest.approx(GOAL, abs=1e-9)


def test_a_goal_or_start_off_the_rest_set_is_a_clear_error(tmp_path, capsys):
    """Exit 2 naming the nearest state at rest; the planning function says the same."""
    f = tmp_path / "off.toml"
    off_goal = [0.0, PHI, 0.6, 0.3, 0.15]
    f.write_text(f"start = {START}\ngoal = {off_goal}\n[robot]\ncom_offset = {list(OFFSET)}\n")
    assert main(["plan", str(f)]) == 2
    err = capsys.readouterr().err
    assert "the goal is not at rest" in err and "Traceback" not in err
    named = f"({THETA:.12g}, {PHI:.12g}, 0.6, 0.3, 0.15)"
    assert f"nearest goal at rest is (ϑ, ϕ, ψ, x, y) = {named}" in err
    # The state it names, copied as printed, is at rest.
    assert off_rest_set("goal", [float(v) for v in named.strip("()").split(", ")], OFFSET) == ""
    # An offset in the rotors' plane rests only on the singular line: said so, nothing named.
    why = off_rest_set("goal", GOAL, (0.001, 0.0, 0.0))
    assert "lies in the rotors' plane" in why and "singular line" in why and "nearest" not in why
    with pytest.raises(ModelError, match="the start is not at rest"):
        robot_for(parse_scenario({"start": [0, 0, 0, 0, 0], "goal": GOAL,
                                  "robot": {"com_offset": list(OFFSET)}}))  # fmt: skip
    sc = _scenario()
    params = robot_for(sc).planner_params
    result = plan_by_method([0.0, 0.0, 0.0, 0.0, 0.0], GOAL, params, sc.planner)
    with pytest.raises(ParameterError, match="the start is not at rest"):
        plan_with_gravity(result, GravityModel(params, OFFSET), None)


def test_the_stop_loop_a_large_offset_and_a_time_scale_with_an_offset_are_refused():
    """The closed loop with a known offset is the real-time loop's, up to KNOWN_LOOP_OFFSET R
    (5e-3): the stop loop and a larger offset are refused, naming why; 2.5 mm is accepted."""
    sc = parse_scenario({"start": START, "goal": GOAL, "robot": {"com_offset": list(OFFSET)},
                         "simulation": {"closed_loop": True}})  # fmt: skip
    with pytest.raises(ModelError, match=r'stop-and-replan loop rests.*loop = "realtime"'):
        robot_for(sc)
    realtime = {"closed_loop": True}
    sc = parse_scenario({"start": START, "goal": GOAL, "robot": {"com_offset": list(OFFSET)},
                         "simulation": realtime, "feedback": {"loop": "realtime"}})  # fmt: skip
    assert robot_for(sc).physical.com_offset == pytest.approx(0.0025, rel=1e-6)
    big = tuple(2.4 * v for v in OFFSET)  # 6 mm, the same direction: the same rest set
    sc = parse_scenario({"start": START, "goal": GOAL, "robot": {"com_offset": list(big)},
                         "simulation": realtime, "feedback": {"loop": "realtime"}})  # fmt: skip
    with pytest.raises(ModelError, match=r"beyond 0\.005 R"):
        robot_for(sc)
    sc = parse_scenario({"start": START, "goal": GOAL, "robot": {"com_offset": list(OFFSET)},
                         "simulation": {"time_scale": 2.0}})  # fmt: skip
    with pytest.raises(ModelError, match="time_scale"):
        robot_for(sc)
    with pytest.raises(ModelError, match="time_scale 2; a plan with an offset"):
        run_pipeline(_scenario(), time_scale=2.0)  # play --time-scale: refused before planning


def test_without_an_offset_the_plan_is_the_driftless_one():
    """com_offset zero: plan_scenario is plan_by_method, bit for bit (no polish)."""
    sc = parse_scenario({"start": [0, 0, 0, 0, 0], "goal": [0, 0, 0.5, 0.4, 0.1]})
    robot = robot_for(sc)
    a = plan_scenario(sc, robot.planner_params, robot.time_limits())
    b = plan_by_method(sc.start, sc.goal, robot.planner_params, sc.planner, robot.time_limits(),
                       motion=sc.optimal)  # fmt: skip
    t = np.linspace(0.0, a.plan.duration, 50)
    np.testing.assert_array_equal(a.plan.state(t), b.plan.state(t))
    assert a.message == b.message and a.plan.final_state == b.plan.final_state
