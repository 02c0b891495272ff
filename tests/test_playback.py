"""MuJoCo playback, its checks and closed-loop steering on short motions."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from sphere_rotors.planning.methods import planner_for
from sphere_rotors.planning.planner import PlannerOptions, plan_motion
from sphere_rotors.planning.state import wrapped_difference
from sphere_rotors.planning.status import Status
from sphere_rotors.simulation.checks import check_run
from sphere_rotors.simulation.closed_loop import steer_receding
from sphere_rotors.simulation.faults import Faults
from sphere_rotors.simulation.mjcf import ModelError, compile_model, load_spec
from sphere_rotors.simulation.plant import PlantRun
from sphere_rotors.simulation.playback import TAIL_TIME, PlanGrid, play_plan, shape_commands
from sphere_rotors.simulation.robot import build_robot
from sphere_rotors.simulation.settings import GateOptions

TOL = 1e-3
FIDELITY_TOL = 1e-3
BARS = GateOptions(tolerance=TOL, fidelity_tolerance=FIDELITY_TOL)
#: A short manoeuvre (a few heading and position iterations) from the south pole.
START = (0.0, 0.0, 0.5, 0.3, 0.2)
GOAL = (0.0, 0.0, 0.0, 0.0, 0.0)
OPTIONS = PlannerOptions(eta=0.9, dT=1.0, tol=TOL, timing="quintic")
K = 5.0
TIME_SCALE = 2.5


@pytest.fixture(scope="module")
def model():
    """The simulated robot (named ``model`` for the role it plays here: the plant)."""
    return build_robot(k=K)


@pytest.fixture(scope="module")
def params(model):
    return model.params


@pytest.fixture(scope="module")
def short_plan(params):
    res = plan_motion(START, GOAL, params, OPTIONS)
    assert res.converged
    return res.plan


@pytest.fixture(scope="module")
def short_run(short_plan, model):
    return play_plan(short_plan, model, time_scale=TIME_SCALE)


@pytest.mark.slow
def test_playback_follows_the_plan_and_the_reduced_model(short_run, model, short_plan):
    assert short_run.ok, short_run.message
    rep = check_run(short_run, model, BARS)
    assert rep.passed, rep.reasons
    assert max(rep.final_error) <= TOL
    assert max(rep.fidelity_error) <= FIDELITY_TOL
    assert (
        rep.gates.slip_max < 1e-4
        and rep.momentum_drift < 1e-4
        and rep.realisability_residual < 1e-4
    )
    tr = short_run.trace
    tail = round(TAIL_TIME / short_run.dt)
    assert len(tr) == round(short_plan.duration * TIME_SCALE / short_run.dt) + tail + 1
    assert np.allclose(np.diff(tr.t), short_run.dt)
    # Starts at rest on the floor at the plan's start, without a drop.
    assert np.allclose(tr.state[0], START, atol=1e-9)
    assert abs(tr.pos[0, 2] - model.rest_height) < 1e-9
    assert np.abs(np.diff(tr.pos[:, 2])).max() < 1e-6


@pytest.mark.slow
def test_playback_is_reproducible(short_plan, model, short_run):
    again = play_plan(short_plan, model, time_scale=TIME_SCALE)
    assert np.array_equal(again.trace.state, short_run.trace.state)
    assert np.array_equal(again.qvel, short_run.qvel)


def _rotor_lag(run) -> float:
    """Largest |rotor angle − ∫command| of a run [rad]."""
    tr = run.trace
    integral = np.vstack([np.zeros(2), np.cumsum(tr.command[:-1] * run.dt, axis=0)])
    return float(np.abs(tr.rotor_angle - integral).max())


@pytest.mark.slow
def test_feedforward_removes_the_servo_lag(short_run, short_plan, model):
    """The shaped set-point (velocity + acceleration feed-forward) keeps the rotor angles on the
    commanded path, so MuJoCo follows the plan during the run, not only at its end."""
    plain = play_plan(short_plan, model, time_scale=TIME_SCALE, feedforward=False)
    assert plain.ok and short_run.ok
    with_ff = check_run(short_run, model, BARS)
    without = check_run(plain, model, BARS)
    assert max(with_ff.gates.max_error) < 1e-4
    assert max(with_ff.gates.max_error) < 0.05 * max(without.gates.max_error)
    assert _rotor_lag(short_run) < 0.05 * _rotor_lag(plain)
    # Same final rotor angles: the lead telescopes out.
    assert np.allclose(short_run.trace.rotor_angle[-1], plain.trace.rotor_angle[-1], atol=1e-8)
    assert np.array_equal(short_run.trace.command, plain.trace.command)


def test_shape_commands_keeps_the_integral_and_the_range(short_plan, model):
    dt = model.dt
    grid = PlanGrid.of(short_plan, dt, TIME_SCALE)
    cmd = grid.commands()
    rates = grid.shell_rates(model)
    shaped = shape_commands(model, cmd, rates)
    assert shaped.shape == cmd.shape
    assert np.allclose(shaped.sum(axis=0) * dt, cmd.sum(axis=0) * dt, atol=1e-12)
    assert np.abs(shaped).max() <= np.abs(cmd).max() + 5.0  # a small lead, not a spike
    velocity = build_robot(k=K, actuator="velocity")
    assert shape_commands(velocity, cmd, rates) is cmd


@pytest.mark.slow
def test_checks_fail_on_a_wrong_model_and_a_sabotaged_command(short_run, short_plan, model, params):
    wrong = replace(params, k=params.k * 1.3)
    rep = check_run(short_run, model, BARS, params=wrong)
    assert not rep.passed and any("fidelity" in r for r in rep.reasons)
    # Commands for the wrong rotor ratio: MuJoCo ends away from the plan's prediction.
    sabotaged = replace(short_plan, params=replace(params, c=params.c * 0.8))
    run = play_plan(sabotaged, model, time_scale=TIME_SCALE)
    rep = check_run(run, model, BARS)
    assert not rep.passed and any("final error" in r for r in rep.reasons)


def test_rotor_speeds_beyond_the_actuator_range_fail_naming_the_cause(short_plan, model):
    run = play_plan(short_plan, model, time_scale=0.1)
    assert run.status is Status.COMMAND_RANGE
    assert "ctrlrange" in run.message and "rad/s" in run.message
    assert not check_run(run, model).passed


def test_an_unstable_simulation_is_a_failed_status(short_plan):
    unstable = build_robot(k=K)
    unstable.model.opt.timestep = 0.5  # absurd: the contact stiffness needs 1 ms or less
    run = play_plan(short_plan, unstable, time_scale=1.0, tail_time=0.0)
    assert run.status is Status.UNSTABLE, run.message
    assert "unstable" in run.message
    assert not check_run(run, unstable).passed


def test_a_model_that_does_not_compile_raises_model_error(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text('<mujoco><worldbody><geom type="sphere" size="-1"/></worldbody></mujoco>')
    with pytest.raises(ModelError, match=r"bad\.xml"):
        compile_model(load_spec(bad))
    with pytest.raises(ModelError, match="not found"):
        load_spec(tmp_path / "missing.xml")


@pytest.mark.slow
@pytest.mark.parametrize("k_scale", [0.8, 1.2])
def test_closed_loop_reaches_the_goal_with_a_wrong_k_where_open_loop_misses(model, params, k_scale):
    wrong = replace(params, k=params.k * k_scale)
    res = plan_motion(START, GOAL, wrong, OPTIONS)
    open_loop = play_plan(res.plan, model, time_scale=TIME_SCALE)
    open_err = np.abs(wrapped_difference(open_loop.final_state, GOAL)).max()
    # The receding-horizon loop (re-planning on the wrong model, LQR within each stretch).
    run = PlantRun(model, Faults(), 0, START, GOAL)
    closed = steer_receding(
        START, GOAL, planner_for(OPTIONS, wrong), model, run, gates=GateOptions(tolerance=TOL)
    )
    assert closed.converged, closed.message
    assert max(closed.errors) <= TOL and closed.passed, closed.reasons
    assert open_err > 10 * TOL
