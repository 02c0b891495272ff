"""The controller layer (sphere_rotors.control): the ``Controller`` interface and the re-planning
controller, driven here on the reduced model itself (``model.pose_derivative`` integrated by
scipy, the command held over each control period), no MuJoCo."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sphere_rotors.control import Controller, Measurement, ReplanController
from sphere_rotors.io.scenario_files import load_scenario
from sphere_rotors.planning.model import pose_derivative
from sphere_rotors.planning.optimal.motion import MotionOptions
from sphere_rotors.planning.optimal.replan import ReplanError
from sphere_rotors.planning.orientation import contact_angles_from_matrix, orientation_matrix
from sphere_rotors.planning.state import wrapped_difference
from sphere_rotors.planning.status import Status
from sphere_rotors.simulation.pipeline import robot_for

PAPER_START = (0.0, 0.0, 3 * math.pi / 4, 2.0, 2.0)
ORIGIN = (0.0, 0.0, 0.0, 0.0, 0.0)
DT = 0.01  # the control period [s]


def hold(rot, xy, q, dt, params):
    """The pose after holding the rotor speeds ``q`` for ``dt`` (DOP853 on the pose ODE)."""

    def rhs(_t, y):
        d_rot, d_xy = pose_derivative(y[:9].reshape(3, 3), q, params)
        return np.concatenate([d_rot.ravel(), d_xy])

    y = solve_ivp(rhs, (0.0, dt), np.concatenate([rot.ravel(), xy]), method="DOP853",
                  rtol=1e-11, atol=1e-12).y[:, -1]  # fmt: skip
    return y[:9].reshape(3, 3), y[9:]


@pytest.fixture(scope="module")
def robot():
    return robot_for(load_scenario("paper_k2.5"))


@pytest.fixture(scope="module")
def run(robot):
    """The paper case from a start measured 2 mm / 2 mrad off, driven at 100 Hz for 3.5 s."""
    p, lim = robot.planner_params, robot.time_limits()
    ctrl = ReplanController(ORIGIN, p, lim)
    offset = np.array([2e-3, -2e-3, 2e-3, 2e-3, -2e-3])
    x = np.asarray(PAPER_START) + offset
    rot, xy = orientation_matrix(*x[:3]), x[3:5].copy()
    q = np.zeros(2)
    states, commands = [], []
    for i in range(350):
        th, ph, ps = contact_angles_from_matrix(rot)
        x = np.array([th, ph, ps, *xy])
        states.append(x)
        q = ctrl.step(Measurement(tuple(x), (float(q[0]), float(q[1]))), i * DT)
        commands.append(q)
        rot, xy = hold(rot, xy, q, DT, p)
    return ctrl, np.array(states), np.array(commands)


def test_the_replanning_controller_is_a_controller(robot):
    assert isinstance(ReplanController(ORIGIN, robot.planner_params, robot.time_limits()),
                      Controller)  # fmt: skip


def test_it_drives_the_model_to_rest_at_the_goal(robot, run):
    ctrl, states, commands = run
    lim = robot.time_limits()
    err = np.abs(wrapped_difference(states[-1], ORIGIN))
    assert float(err.max()) <= MotionOptions().tol, err
    np.testing.assert_array_equal(commands[-1], 0.0)
    assert float(np.abs(commands).max()) <= lim.speed.bound * (1 + 1e-9)
    log = ctrl.log
    assert log[0].time == 0.0 and not log[0].warm and log[0].taken
    # A re-plan every period (also after a failed one) until the plan's last `settle` seconds,
    # warm-started from the last plan taken unless the one before failed.
    times = np.array([r.time for r in log])
    np.testing.assert_allclose(np.diff(times), ctrl.period, atol=DT / 2)
    assert len(log) >= 15
    for before, r in itertools.pairwise(log):
        assert r.warm == before.taken, (before, r)
    assert sum(r.taken for r in log) >= 0.8 * len(log)
    assert all(r.taken == (r.status is Status.CONVERGED) for r in log)


def test_bad_controller_settings_are_refused(robot):
    p, lim = robot.planner_params, robot.time_limits()
    with pytest.raises(ReplanError, match="period"):
        ReplanController(ORIGIN, p, lim, period=0.0)
    with pytest.raises(ReplanError, match="hold"):
        ReplanController(ORIGIN, p, lim, hold=-1.0)
    with pytest.raises(ReplanError, match="settle"):
        ReplanController(ORIGIN, p, lim, settle=math.nan)
    with pytest.raises(ValueError, match="goal"):
        ReplanController((0.0, 0.0), p, lim)
