"""The heading through a hold (issue 34): where the shell's yaw at the goal comes from (the
centre-of-mass offset's moving-contact-point torque) and the loop's rest test that ends a loop
with a hold to follow only where ψ's drift over the hold stays within the tolerance."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from sphere_rotors.io.scenario_files import parse_scenario
from sphere_rotors.planning.feedback import FeedbackOptions
from sphere_rotors.planning.methods import planner_for
from sphere_rotors.planning.plan import Plan
from sphere_rotors.planning.planner_options import PlannerOptions
from sphere_rotors.planning.state import wrapped_difference
from sphere_rotors.simulation.closed_loop import YAW_REST, steer_receding
from sphere_rotors.simulation.faults import Faults
from sphere_rotors.simulation.hold import HOLD_PART, hold_goal
from sphere_rotors.simulation.measures import momentum_about_contact
from sphere_rotors.simulation.plant import PlantRun, plant_for
from sphere_rotors.simulation.robot import build_robot
from sphere_rotors.simulation.tracking import track_plan

GOAL = np.zeros(5)
HOLD = 2.0
#: Robustness case 0's yaw rate at the end of its loop [rad/s] (its shell's L_z / Jzz).
YAW = 7e-4


def _rolling_and_turning(com_offset_x: float, seconds: float = 0.2):
    """A plant with the offset, set rolling along x while it turns (ω = (0, 0.4, 0.5) rad/s,
    the centre's velocity ω × R e3 for rolling), rotors idle, stepped ``seconds``: L_z about the
    contact point at the start and end, and ∫ −m [v × (ω × d)]_z dt along the way."""
    robot = build_robot(k=4.0)
    sc = parse_scenario({"name": "y", "start": [0, 0, 0, 0, 0], "goal": [0, 0, 0, 1, 0],
                         "faults": {"com_offset_x": com_offset_x}})  # fmt: skip
    plant = plant_for(sc, robot)
    run = PlantRun(plant, Faults(), 0, GOAL, GOAL)
    run.reset(GOAL)
    model, data = plant.model, run.data
    mujoco.mj_forward(model, data)  # the orientation matrices of the reset state
    fd, sh = plant.free_dof, plant.shell_body
    w = np.array([0.0, 0.4, 0.5])
    data.qvel[fd : fd + 3] = np.cross(w, [0.0, 0.0, plant.planner_params.R])
    data.qvel[fd + 3 : fd + 6] = data.xmat[sh].reshape(3, 3).T @ w  # body axes
    mujoco.mj_forward(model, data)
    mass = float(model.body_subtreemass[sh])
    n = round(seconds / model.opt.timestep)
    qpos, qvel, tau = np.empty((n + 1, model.nq)), np.empty((n + 1, model.nv)), np.empty(n + 1)
    for i in range(n + 1):
        mujoco.mj_subtreeVel(model, data)
        d = data.subtree_com[sh] - data.xpos[sh]
        wi = data.xmat[sh].reshape(3, 3) @ data.qvel[fd + 3 : fd + 6]
        tau[i] = -mass * np.cross(data.qvel[fd : fd + 3], np.cross(wi, d))[2]
        qpos[i], qvel[i] = data.qpos, data.qvel
        if i < n:
            mujoco.mj_step(model, data)
    lz = momentum_about_contact(plant, qpos[[0, -1]], qvel[[0, -1]])[:, 2]
    return lz, float(np.sum(0.5 * (tau[1:] + tau[:-1])) * model.opt.timestep)


def test_a_centre_of_mass_offset_changes_the_momentum_about_the_vertical_as_it_rolls_and_turns():
    """dL_z/dt about the moving contact point is −m [v × (ω × d)]_z = −m ω_z (v · d): the only
    vertical torque on the shell (condim 3, gravity's torque is horizontal)."""
    lz, predicted = _rolling_and_turning(2e-3)
    change = lz[1] - lz[0]
    assert abs(change) > 1e-5  # 7 kg, 0.4 m/s, 0.5 rad/s, 2 mm: about 5e-4 N m s/s for 0.2 s
    # 1 % (the trapezoid on 1 ms samples and the soft contact's penetration, not the formula:
    # along robustness case 0's whole loop the same sum matched its 1.57e-3 to 0.3 %).
    assert change == pytest.approx(predicted, rel=1e-2)
    centred, none = _rolling_and_turning(0.0)
    assert abs(centred[1] - centred[0]) < 1e-3 * abs(change) and abs(none) < 1e-3 * abs(change)


def _yawing_at_the_goal(robot, hold_time: float):
    """The plant at rest at the goal but yawing at :data:`YAW` (its momentum about the vertical
    the loop cannot hold), the loop resumed from there with ``hold_time`` to follow, then held."""
    run = PlantRun(plant_for(parse_scenario({"name": "y", "start": [0, 0, 0, 0.1, 0],
                                             "goal": [0, 0, 0, 0, 0]}), robot),
                   Faults(), 0, GOAL, GOAL)  # fmt: skip
    run.reset(GOAL)
    mujoco.mj_forward(run.model, run.data)  # the orientation matrices of the reset state
    fd, sh = run.plant.free_dof, run.plant.shell_body
    run.data.qvel[fd + 3 : fd + 6] = run.data.xmat[sh].reshape(3, 3).T @ [0.0, 0.0, YAW]
    o = FeedbackOptions(initial_step=1.0, hold_time=hold_time)
    rest = track_plan(Plan(robot.planner_params, tuple(GOAL), ()), robot, run, o, tail_time=0.1)
    planner = planner_for(PlannerOptions(), robot.planner_params)
    res = steer_receding(GOAL, GOAL, planner, robot, run, o, resume=rest.playback)
    return res, hold_goal(res, GOAL, robot, run, FeedbackOptions(initial_step=1.0, hold_time=HOLD))


@pytest.mark.slow
def test_a_loop_with_a_hold_to_follow_ends_at_the_centre_of_the_heading_drift():
    """ψ drifts at the yaw rate through a hold (1.4e-3 in 2 s at 7e-4 rad/s: beyond the 1e-3
    tolerance). A loop told of no hold stops at once and the hold loses ψ; told of the hold, it
    measures the rate at rest, ends ψ half a drift short of the goal, and the hold keeps it."""
    robot = build_robot(k=4.0)
    blind, lost = _yawing_at_the_goal(robot, 0.0)
    assert blind.converged and blind.iterations["plans"] == 0
    assert lost.converged and not lost.passed
    assert lost.hold_error[2] == pytest.approx(YAW * (HOLD + 0.1), rel=0.05)  # + the rest
    res, held = _yawing_at_the_goal(robot, HOLD)
    assert res.converged and res.iterations["plans"] >= 1  # the heading corrected
    assert held.passed and held.hold_error[2] <= held.tolerance, held.reasons
    # The hold starts about half its drift before the goal (the loop's estimate there is
    # within its bound of the centre) and ends about as far past it.
    tr = held.trace
    hold = np.flatnonzero(tr.segment == tr.segment[-1])  # the hold: the last segment
    assert tr.segment_part[tr.segment[-1]] == HOLD_PART
    e = wrapped_difference(tr.state[[hold[0], hold[-1]]], GOAL)[:, 2]
    sign = np.sign(e[1] - e[0])  # ψ's drift (its sign: the contact angles' convention)
    assert sign * e[0] < 0.0 < sign * e[1]
    assert abs(e[0] + sign * YAW * HOLD / 2) < 0.5 * held.tolerance
    assert abs(e[1] - e[0]) == pytest.approx(YAW * HOLD, rel=0.05)
    # The rest test is part of the loop's run (two rests before the hold).
    assert res.duration >= blind.duration + 2 * YAW_REST
