"""What the timing promises holds in MuJoCo from the first step: the servo set-point is pre-loaded,
the measured actuator force stays within the force margin, a saturated run fails its status and
its gate, the floor's friction leaves the actuators' force range alone, and the fidelity check's
integrator is accurate enough for fast runs."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from sphere_rotors.io.scenario_files import load_scenario
from sphere_rotors.planning.optimal.motion import plan_fastest
from sphere_rotors.planning.optimal.rotor_path import chain
from sphere_rotors.planning.orientation import (
    matrix_from_quaternion,
    orientation_matrix,
    quaternion_from_matrix,
)
from sphere_rotors.planning.params import RobotParams
from sphere_rotors.planning.reduced_rollout import integrate_reduced
from sphere_rotors.planning.status import Status
from sphere_rotors.planning.timing import FORCE_MARGIN, time_plan
from sphere_rotors.simulation.checks import check_run, gate_run
from sphere_rotors.simulation.commands import PlanGrid, servo_preload, shape_commands, with_setpoint
from sphere_rotors.simulation.mjcf import compile_model, robot_spec
from sphere_rotors.simulation.pipeline import robot_for, run_pipeline
from sphere_rotors.simulation.playback import initial_physics_state, play_plan, simulate
from sphere_rotors.simulation.robot import SimRobot, build_robot
from sphere_rotors.simulation.settings import GateOptions

PAPER_START = (0.0, 0.0, 3 * math.pi / 4, 2.0, 2.0)
ORIGIN = (0.0, 0.0, 0.0, 0.0, 0.0)
#: The bar: measured peak actuator force within the force margin plus 1 %.
PEAK = FORCE_MARGIN * 1.01


@pytest.fixture(scope="module")
def robot():
    return robot_for(load_scenario("paper_k2.5"))


@pytest.fixture(scope="module")
def optimal(robot):
    return plan_fastest(PAPER_START, ORIGIN, robot.planner_params, robot.time_limits()).plan


@pytest.fixture(scope="module")
def run(optimal, robot):
    return play_plan(optimal, robot)


@pytest.mark.slow
def test_startup_force_is_the_planned_one_and_within_the_margin(run, robot):
    """The steering plan's time plan asks for full torque from rest; with the set-point
    pre-loaded the first step applies it, and no step exceeds the margin (before: 0.954 of
    forcerange at step 0 in this scenario). The optimal plan's run stays within it too."""
    steering = run_pipeline(load_scenario("paper_k2.5"), robot=robot)
    pb = steering.playback
    assert pb.ok and steering.passed, steering.cause
    assert pb.actuator_peak <= PEAK
    assert np.abs(pb.actuator_force[0]).max() >= 0.95 * FORCE_MARGIN * robot.force_limit
    assert run.ok, run.message
    assert run.actuator_peak <= PEAK
    report = check_run(run, robot)
    assert report.passed, report.reasons
    assert report.gates.actuator_force_max == pytest.approx(run.actuator_peak)


def test_actuator_forces_are_mujocos(run, robot):
    """``Playback.actuator_force`` equals ``data.actuator_force`` of mj_forward at the same full
    physics state and control."""
    model = robot.model
    data = mujoco.MjData(model)
    ids = list(robot.actuator_ids)
    plan = run.time_plan.plan
    grid = PlanGrid.of(plan, robot.dt, 1.0)
    cmd = grid.commands()
    rates = grid.shell_rates(robot)
    ctrl = shape_commands(robot, cmd, rates, preload=True)
    state0, warm = initial_physics_state(robot, plan.start)
    state0 = with_setpoint(robot, state0, servo_preload(robot, cmd, rates))
    states, _, _ = simulate(robot, state0, ctrl, initial_warmstart=warm)
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    for i in range(0, ctrl.shape[0], 97):
        mujoco.mj_setState(model, data, states[i], full)
        data.ctrl[:] = 0.0
        data.ctrl[ids] = ctrl[i]
        mujoco.mj_forward(model, data)
        assert np.allclose(data.actuator_force[ids], run.actuator_force[i], rtol=1e-9, atol=1e-9)


@pytest.mark.slow
def test_a_saturated_run_is_not_ok_and_fails_its_gate(optimal, robot):
    """The optimal timing of the normal robot played on one whose actuators have a quarter of
    the force range: the actuators clamp, the playback says so, and the gate fails."""
    spec = robot_spec(k=robot.params.k)
    for act in spec.actuators:
        act.forcerange = 0.25 * robot.model.actuator_forcerange[0]
    weak = SimRobot.from_model(compile_model(spec))
    timed = time_plan(optimal, robot.time_limits())  # timed for the strong actuators
    pb = play_plan(timed.plan, weak, time_scale=1.0)
    assert pb.status is Status.SATURATED, pb.message
    assert "saturated" in pb.message and pb.actuator_demand > 1.0
    gates = gate_run(pb, weak)
    assert not gates.passed and any("actuator force" in r for r in gates.reasons), gates.reasons
    assert gates.actuator_force_max == pytest.approx(1.0)
    assert not check_run(pb, weak).passed
    # A gate below a healthy run's peak fails it on that alone.
    healthy = play_plan(optimal, robot)
    g = gate_run(healthy, robot, GateOptions(force_gate=0.5 * healthy.actuator_peak))
    assert len(g.reasons) == 1 and "actuator force" in g.reasons[0]
    assert gate_run(healthy, robot).passed and GateOptions().force_gate < 1.0


def test_floor_friction_leaves_the_force_range():
    default, slick = build_robot(), build_robot(mu=0.3)
    assert slick.mu == pytest.approx(0.3)
    assert slick.force_limit == pytest.approx(default.force_limit)


def test_fidelity_integrator_is_fourth_order():
    """The fidelity check integrates the model over MuJoCo's rotor angle increments; with the
    rotor speeds (cubic Hermite, classical Runge-Kutta) it is ~1000× more accurate than the
    midpoint rule on a fast 5 s roll, and its error falls 16-fold when the step halves."""
    p = RobotParams(k=4.4, c=0.027, R=1.0)
    s0 = np.array([0.3, -0.2, 1.0, 0.0, 0.0])
    piece = chain(s0, [("x", np.array([0.0, 5.0]), np.array([[0.0, 0.0], [150.0, -150.0]]))],
                  p)[0]  # fmt: skip
    rot_end, xy_end = piece.pose(piece.duration)
    q0 = quaternion_from_matrix(orientation_matrix(*s0[:3]))
    errors = {}
    for dt in (2e-3, 1e-3):
        t = np.arange(0.0, 5.0 + 1e-12, dt)
        mid = 0.5 * (t[1:] + t[:-1])
        dq = (dt / 6) * (piece.rotor_speeds(t[:-1], p.c) + 4 * piece.rotor_speeds(mid, p.c)
                         + piece.rotor_speeds(t[1:], p.c))  # fmt: skip
        for name, kw in (("mid", {}), ("rk4", {"speeds": piece.rotor_speeds(t, p.c),
                                               "dt": np.diff(t)})):  # fmt: skip
            quats, xy = integrate_reduced(q0, s0[3:5], dq, p, **kw)
            errors[name, dt] = max(float(np.abs(matrix_from_quaternion(quats[-1]) - rot_end).max()),
                                   float(np.abs(xy[-1] - xy_end).max()))  # fmt: skip
    assert errors["rk4", 1e-3] < 1e-8
    assert errors["mid", 1e-3] > 1000 * errors["rk4", 1e-3]
    assert errors["rk4", 2e-3] / errors["rk4", 1e-3] > 10
