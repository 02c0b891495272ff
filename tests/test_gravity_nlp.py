"""The minimum-time problem with the momentum as a state (issue 34,
planning/optimal/transcription_gravity.py): its model against the gravity model's, its plans
near the driftless minimum time and exact under DOP853, a cruise collocated, and the default NLP
untouched."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sphere_rotors.io.scenario_files import parse_scenario
from sphere_rotors.planning.gravity import rest_attitude
from sphere_rotors.planning.gravity_model import GravityModel
from sphere_rotors.planning.methods import plan_by_method
from sphere_rotors.planning.optimal import transcription_gravity as tg
from sphere_rotors.planning.optimal.gravity_path import GravityPath, _state_of, dop853_end
from sphere_rotors.planning.optimal.gravity_plan import _end_residual, nlp_legs, plan_with_gravity
from sphere_rotors.planning.optimal.posing import scaled_pose, scaling_of
from sphere_rotors.planning.orientation import matrix_from_quaternion
from sphere_rotors.planning.state import wrapped_difference
from sphere_rotors.simulation.pipeline import plan_scenario, robot_for

DIRECTION = np.array([1.0, -1.0, -3.0]) / math.sqrt(11.0)
#: The driftless minimum-time plan's duration times this bounds the gravity plan's: measured
#: 1.51-1.54 on these motions (the driftless plan polished, slowed uniformly: 2.8-3.6).
RATIO = 1.6


def _offset(size: float) -> tuple[float, float, float]:
    return tuple(float(v) for v in size * DIRECTION)


def _case(size: float, goal_from_rest):
    d = _offset(size)
    theta, phi = rest_attitude(d)
    start, goal = [theta, phi, 0.0, 0.0, 0.0], [theta, phi, *goal_from_rest]
    sc = parse_scenario({"name": "o", "start": start, "goal": goal,
                         "robot": {"com_offset": list(d)}})  # fmt: skip
    robot = robot_for(sc)
    return sc, robot, GravityModel(robot.planner_params, d), start, goal


def test_the_transcriptions_rates_are_the_gravity_models():
    """ω and ℓ̇ of the CasADi model (scaled) against GravityModel.rates at random states with a
    momentum: to rounding (the same equations, the offset's inertia and the moving contact)."""
    _, robot, model, _, _ = _case(0.004, [0.5, 0.3, 0.2])
    limits = robot.time_limits()
    sc = scaling_of(model.params, limits, 0.1)
    qmax = limits.speed.bound
    P = np.concatenate([sc.vector(), tg.gravity_scaling(model, sc.rate).vector()])
    _, _, _, W = tg.gravity_functions()
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        L, v = rng.normal(scale=2.0, size=3), rng.uniform(-1.0, 1.0, size=2)
        w, ldot = (np.asarray(x).ravel() for x in W(q, L / (model.params.Jr * qmax), v, P))
        w_ref, _, ldot_ref = model.rates(matrix_from_quaternion(q[None])[0], L, v * qmax)
        np.testing.assert_allclose(w, w_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(ldot * model.params.Jr * qmax, ldot_ref, rtol=1e-10,
                                   atol=1e-12)  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize(("size", "goal"), [(0.001, [1.0, 0.8 * math.cos(0.5), 0.8 * math.sin(0.5)]),
                                            (0.0025, [0.6, 0.3, 0.15])])  # fmt: skip
def test_the_nlp_plans_near_the_minimum_time_exactly(size, goal):
    """The NLP's speeds integrated on the gravity model end within 1e-2 of the goal at rest
    before the polish (its collocation is the gravity model); the plan takes at most RATIO
    times the driftless minimum time, and DOP853 puts its end on the goal with L(T) = 0 to
    1e-6."""
    sc, robot, model, start, goal = _case(size, goal)
    limits = robot.time_limits()
    drift = plan_by_method(start, goal, robot.planner_params, sc.planner, limits)
    legs, how = nlp_legs(drift.plan, goal, model, limits)
    assert legs is not None, how
    y, ref = _state_of(start), np.asarray(start[:3])
    for kind, knots, speeds in legs:
        piece = GravityPath(kind, knots, speeds, model, y, ref)
        y, ref = piece.end, piece.end_angles
    q_goal, p_goal = scaled_pose(np.asarray(goal), 1.0)
    assert np.abs(_end_residual(y[None], q_goal, p_goal, model)).max() <= 1e-2
    out = plan_with_gravity(drift, model, limits, sc.optimal)
    assert out.converged and "; gravity NLP: " in out.message, out.message
    assert out.plan.duration <= RATIO * drift.plan.duration
    end, L = dop853_end(out.plan, model)
    assert np.abs(wrapped_difference(end, goal)).max() <= 1e-6
    assert np.linalg.norm(L) / model.Jxx <= 1e-6


@pytest.mark.slow
def test_a_cruise_is_collocated():
    """A 20 m motion's driftless plan cruises, which is exact only without a torque: the NLP
    collocates it (launch, cruise and landing as two phases), and its plan is two segments,
    near the driftless minimum time (measured 1.05×) and exact under DOP853."""
    sc, robot, model, start, goal = _case(
        0.001, [0.5, 20.0 * math.cos(0.15), 20.0 * math.sin(0.15)]
    )
    limits = robot.time_limits()
    drift = plan_by_method(start, goal, robot.planner_params, sc.planner, limits)
    assert [seg.part for seg in drift.plan.segments][1] == "cruise"
    out = plan_with_gravity(drift, model, limits, sc.optimal)
    assert out.converged and "; gravity NLP: " in out.message, out.message
    assert len(out.plan.segments) == 2 and [p.name for p in out.parts] == ["launch", "landing"]
    assert out.plan.duration <= RATIO * drift.plan.duration
    end, L = dop853_end(out.plan, model)
    assert np.abs(wrapped_difference(end, goal)).max() <= 1e-6
    assert np.linalg.norm(L) / model.Jxx <= 1e-6


def test_a_plan_without_an_offset_never_builds_the_gravity_nlp():
    """The default NLP is the driftless one: planning without an offset leaves the gravity
    transcription unbuilt (its plans are bit for bit the driftless planner's,
    test_gravity_plan.py)."""
    tg._built.cache_clear()
    sc = parse_scenario({"start": [0, 0, 0, 0, 0], "goal": [0, 0, 0.5, 0.4, 0.1]})
    robot = robot_for(sc)
    assert plan_scenario(sc, robot.planner_params, robot.time_limits()).converged
    assert tg._built.cache_info().currsize == 0
