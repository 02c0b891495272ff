"""Re-plans from a moving state (sphere_rotors.planning.optimal.replan): a plan that starts at the
measured state and rotor speeds and ends at rest on the goal, checked by integrating the original
model (``model.pose_derivative``) with scipy, independently of the NLP's collocation and of the
exact integrator of ``rotor_path``; warm starts that reach the cold optimum in fewer iterations;
a compute budget that ends in a status, not an exception."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sphere_rotors.io.scenario_files import load_scenario
from sphere_rotors.planning.model import pose_derivative
from sphere_rotors.planning.optimal.motion import MotionOptions, _excess
from sphere_rotors.planning.optimal.replan import (
    NODE,
    ReplanError,
    ReplanOptions,
    cold_guess,
    plan_of,
    replan,
    shifted_guess,
    unpack,
)
from sphere_rotors.planning.orientation import orientation_matrix
from sphere_rotors.planning.status import Status
from sphere_rotors.simulation.pipeline import robot_for

PAPER_START = (0.0, 0.0, 3 * math.pi / 4, 2.0, 2.0)
ORIGIN = (0.0, 0.0, 0.0, 0.0, 0.0)
#: The default planner's tolerance on the final error per coordinate.
TOL = MotionOptions().tol
#: A small estimate error added to the state reached (rad, m) and the rotor speeds (rad/s).
STATE_ERROR = np.array([2e-3, -1.5e-3, 3e-3, 2e-3, -1e-3])
SPEED_ERROR = np.array([0.5, -0.4])


def integrate(state, knots, speeds, params):
    """Rotor speeds linear between ``knots`` integrated from ``state`` by DOP853 on the pose ODE
    of ``model.pose_derivative`` (restarted at every knot): the end orientation and centre."""
    y = np.concatenate([orientation_matrix(*np.asarray(state)[:3]).ravel(), state[3:5]])
    for i in range(len(knots) - 1):
        a, b, qa, qb = knots[i], knots[i + 1], speeds[i], speeds[i + 1]

        def rhs(t, yy, a=a, b=b, qa=qa, qb=qb):
            q = qa + (qb - qa) * (t - a) / (b - a)
            d_rot, d_xy = pose_derivative(yy[:9].reshape(3, 3), q, params)
            return np.concatenate([d_rot.ravel(), d_xy])

        y = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=1e-12, atol=1e-13).y[:, -1]
    return y[:9].reshape(3, 3), y[9:]


def end_error(state, knots, speeds, params, goal) -> float:
    """Largest difference of the integrated end to ``goal`` (orientation matrix entries, centre)."""
    rot, xy = integrate(state, knots, speeds, params)
    g = np.asarray(goal)
    return max(float(np.abs(rot - orientation_matrix(*g[:3])).max()),
               float(np.abs(xy - g[3:5]).max()))  # fmt: skip


@pytest.fixture(scope="module")
def robot():
    return robot_for(load_scenario("paper_k2.5"))


@pytest.fixture(scope="module")
def chain(robot):
    """A re-plan from rest on the paper case and its plan; the moving states 0.4 s and 0.5 s
    into it (with a small estimate error), and the re-plan from the first."""
    p, lim = robot.planner_params, robot.time_limits()
    first = replan(PAPER_START, (0.0, 0.0), ORIGIN, p, lim)
    assert first.converged, first.message
    plan, why = plan_of(first, p, lim)
    assert plan is not None, why
    piece = plan.segments[0].pieces[0]

    def moving(t):
        x = piece.state(np.array([t]))[0] + STATE_ERROR
        q = piece.rotor_speeds(np.array([t]), p.c)[0] + SPEED_ERROR
        return x, q

    x4, q4 = moving(0.4)
    previous = replan(x4, q4, ORIGIN, p, lim)
    assert previous.converged, previous.message
    return first, plan, moving(0.5), previous


def test_a_plan_from_a_moving_state_starts_there_and_rests_on_the_goal(robot, chain):
    p, lim = robot.planner_params, robot.time_limits()
    _, _, (x, q), _ = chain
    assert float(np.abs(q).max()) > 0.3 * lim.speed.bound  # really moving
    res = replan(x, q, ORIGIN, p, lim)
    assert res.converged, res.message
    nodes, _, _, T = unpack(res.guess.w, res.intervals)
    knots = np.linspace(0.0, T, res.intervals + 1)
    speeds = nodes[:, 7:9] * res.qmax
    # The NLP's own rotor speeds start at the measured ones and end at rest ...
    np.testing.assert_allclose(speeds[0], q, atol=1e-8 * res.qmax)
    np.testing.assert_allclose(speeds[-1], 0.0, atol=1e-8 * res.qmax)
    # ... and reach the goal within the planner's tolerance when scipy integrates the model.
    assert end_error(x, knots, speeds, p, ORIGIN) <= TOL
    # The exact plan (its interior polished onto the goal) keeps both ends and lands on the goal.
    plan, why = plan_of(res, p, lim)
    assert plan is not None, why
    piece = plan.segments[0].pieces[0]
    np.testing.assert_allclose(piece.speeds[0], q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(piece.speeds[-1], 0.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(plan.start, x, rtol=0, atol=1e-12)
    assert end_error(x, piece.knots, piece.speeds, p, ORIGIN) <= 1e-8
    # Within the default planner's limits (friction, rotor speed) between the knots too.
    assert _excess(plan, lim) == ""
    # A moving start is not a start at rest: the remaining time is shorter than from rest there.
    rest = replan(x, (0.0, 0.0), ORIGIN, p, lim)
    assert rest.converged and res.duration < rest.duration - 0.05


@pytest.mark.parametrize("solver", ["ipopt", "fatrop"])
def test_a_warm_start_reaches_the_cold_optimum_in_fewer_iterations(robot, chain, solver):
    p, lim = robot.planner_params, robot.time_limits()
    _, _, (x, q), previous = chain
    opts = ReplanOptions(solver=solver)
    cold = replan(x, q, ORIGIN, p, lim, opts)
    warm = replan(x, q, ORIGIN, p, lim, opts, guess=shifted_guess(previous, 0.1, x, q))
    assert cold.converged and warm.converged, (cold.message, warm.message)
    assert warm.warm and not cold.warm
    assert abs(warm.duration - cold.duration) <= 1e-6 * cold.duration
    nc, _, _, _ = unpack(cold.guess.w, cold.intervals)
    nw, _, _, _ = unpack(warm.guess.w, warm.intervals)
    np.testing.assert_allclose(nw[:, 5:9], nc[:, 5:9], atol=1e-4)  # centre, rotor speeds
    assert warm.iterations < cold.iterations


def test_the_shift_by_nothing_is_the_previous_solution(chain):
    """shifted_guess(·, 0) gives back the solution (but the previous acceleration of stage 0, a
    free variable): the packing, the interpolation and the spin's re-basing are consistent."""
    _, _, _, previous = chain
    again = shifted_guess(previous, 0.0)
    keep = np.ones(again.w.size, bool)
    keep[NODE + 1 : NODE + 3] = False
    np.testing.assert_allclose(again.w[keep], previous.guess.w[keep], rtol=0, atol=1e-12)
    np.testing.assert_allclose(again.lam_g, previous.guess.lam_g, rtol=0, atol=1e-12)


def test_a_budget_ends_in_a_status_not_an_exception(robot):
    p, lim = robot.planner_params, robot.time_limits()
    res = replan(PAPER_START, (0.0, 0.0), ORIGIN, p, lim, ReplanOptions(budget=1e-3))
    assert res.status is Status.OVER_BUDGET, res.message
    assert "budget" in res.message and not res.converged
    assert res.iterations < ReplanOptions().max_iterations


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [({"budget": 0.0}, "budget"), ({"budget": math.nan}, "budget"), ({"budget": "1"}, "budget"),
     ({"solver": "snopt"}, "solver"), ({"intervals": 2}, "intervals"),
     ({"max_iterations": 0}, "max_iterations")],
)  # fmt: skip
def test_bad_options_name_the_field(kwargs, field):
    with pytest.raises(ReplanError, match=field):
        ReplanOptions(**kwargs)


def test_bad_moving_starts_are_refused(robot):
    p, lim = robot.planner_params, robot.time_limits()
    with pytest.raises(ReplanError, match="speed limit"):
        replan(PAPER_START, (2 * lim.speed.bound, 0.0), ORIGIN, p, lim)
    with pytest.raises(ReplanError, match="speeds"):
        replan(PAPER_START, (math.nan, 0.0), ORIGIN, p, lim)
    with pytest.raises(ValueError, match="start"):
        cold_guess((0.0, 0.0), (0.0, 0.0), ORIGIN, p, lim)
    res = replan(PAPER_START, (0.0, 0.0), ORIGIN, p, lim, ReplanOptions(max_iterations=3))
    with pytest.raises(ReplanError, match="elapsed"):
        shifted_guess(res, res.duration + 1.0)
