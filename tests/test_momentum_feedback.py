"""The stop loop's momentum feedback (issue 34): the measured momentum about the contact point,
gyro and encoders paired over the gyro's own interval, and the rotors holding it at every update
(``[feedback] momentum_gain``), so that a centre-of-mass offset the planner is not told about
no longer rolls the shell off its plan."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from sphere_rotors.io.scenario_files import parse_scenario
from sphere_rotors.planning.feedback import FeedbackOptions
from sphere_rotors.simulation.faults import Faults
from sphere_rotors.simulation.measures import momentum_about_contact
from sphere_rotors.simulation.pipeline import robot_for, run_pipeline
from sphere_rotors.simulation.plant import PlantRun

START = (0.0, 0.0, 0.3, 0.0, 0.0)
#: The measured setting of ``[feedback] momentum_gain`` (docs/guide/closed-loop.md).
GAIN = 0.1
#: The filter with exact sensors apart from their sampling: the gyro's 200 Hz interval mean, so
#: that what is left of the momentum error is the pairing of the gyro with the encoders.
TIMED = Faults(estimator="eskf", sensor_settle=0.5, attitude_noise=1e-6, gyro_noise=0.0,
               gyro_bias=0.0, xy_noise=1e-6)  # fmt: skip


@pytest.fixture(scope="module")
def nominal():
    return robot_for(parse_scenario({"name": "m", "start": list(START), "goal": [0, 0, 0, 1, 0]}))


def _accelerating(nominal, faults, seconds=0.4, accel=40.0):
    """Both rotor pairs ramped at ``accel`` rad/s² from rest: per 5 ms, the controller's momentum
    (``PlantRun.momentum``), the one from the encoders' speeds at that instant, and MuJoCo's."""
    run = PlantRun(nominal, faults, 3, START, START)
    run.reset(START)
    model, data, p = run.model, run.data, nominal.physical
    ids = nominal.actuator_ids
    per = round(0.005 / model.opt.timestep)
    measured, instant, qpos, qvel = [], [], [], []
    for i in range(round(seconds / model.opt.timestep)):
        t = data.time
        data.ctrl[ids[0]] = data.ctrl[ids[1]] = accel * t
        mujoco.mj_step(model, data)
        run.observe()
        if i % per == per - 1:
            rot, w = run.filter.shell_rate()
            q = data.qvel[nominal.rotor_dof].mean(axis=1)
            instant.append(np.array([p.Jxx, p.Jxx, p.Jzz]) * w
                           + p.Jr * (q[0] * rot[:, 0] + q[1] * rot[:, 1]))  # fmt: skip
            measured.append(run.momentum(nominal))
            qpos.append(data.qpos.copy())
            qvel.append(data.qvel.copy())
    truth = momentum_about_contact(nominal, np.array(qpos), np.array(qvel))
    return np.array(measured), np.array(instant), truth


def test_the_momentum_pairs_the_gyro_with_the_encoders_over_one_interval(nominal):
    measured, instant, truth = _accelerating(nominal, TIMED)
    # While the rotors accelerate, Jxx ω and Jr h are each ~Jr q̇ and cancel in L (zero here, no
    # torque acts): a gyro reading that is the mean over its last 5 ms, against the encoders'
    # speed now, is 2.5 ms of Jr q̈ off; paired over the same interval, the error is the filter's
    # rotation and the soft contact's.
    scale = float(nominal.physical.Jr) * 40.0 * 0.4  # the rotors' momentum at the end
    err_paired = np.abs(measured - truth).max()
    err_instant = np.abs(instant - truth).max()
    assert err_instant > 5.0 * err_paired
    assert err_paired < 0.01 * scale


def test_momentum_gain_is_an_option_with_bounds():
    assert FeedbackOptions().momentum_gain == 0.0  # opt-in: it loses a 20 ms lag case
    with pytest.raises(ValueError, match="momentum_gain"):
        FeedbackOptions(momentum_gain=1.5)
    with pytest.raises(ValueError, match="momentum_gain"):
        FeedbackOptions(momentum_gain=float("nan"))


def _offset_run(gain: float):
    data = {"name": "c", "start": list(START), "goal": [0, 0, 0, 0.6, 0.5],
            "simulation": {"closed_loop": True},
            "feedback": {"hold_time": 2.0, "max_replans": 60, "momentum_gain": gain},
            "faults": {"com_offset_x": 0.001}}  # fmt: skip
    return run_pipeline(parse_scenario(data))


@pytest.mark.slow
def test_an_unknown_com_offset_is_held_by_the_momentum_feedback():
    """A 1 mm offset (0.1 % of R) the planner does not know: its torque m g d = 0.069 N m about
    the contact point rolls the shell about 1e-3 in every 0.4 s stretch of the final approach, so
    the loop without the feedback stalls just above 1e-3 off, the stall rule's floor (the goal
    tolerance), and the rule ends it where it would spend its 60 plans; with it the rotors take the
    momentum up (about 0.28 rad/s per second at rest), the loop converges and the hold keeps
    the four coordinates the rotors act on. The heading is not among them: the offset's
    moving-contact torque leaves a yaw momentum that no rotor in the level n1-n2 plane can take
    (docs/guide/closed-loop.md), and ψ drifts through the hold (1.5e-3 here)."""
    on, off = _offset_run(GAIN), _offset_run(0.0)
    cl = on.closed_loop
    assert cl.converged, cl.message
    tol = cl.verdict_tolerance
    theta, phi, _psi, x, y = cl.hold_error
    assert max(theta, phi, x, y) <= tol, cl.hold_error
    assert on.closed_loop.gates.passed
    assert not off.closed_loop.converged
    assert "no progress in 10 plans" in off.closed_loop.message


@pytest.mark.slow
def test_a_plan_found_empty_at_the_drift_centre_rests_instead_of_failing():
    """Robustness case 32 with the momentum feedback: at plan 26 the state is within the
    planner's tol of the drift-centred target (ψ ahead by the stretch's yaw drift), the plan is
    empty, and the loop used to fail "no motion"; the robot now rests that stretch and the
    drift takes ψ to the centre."""
    from sphere_rotors.batch.spec import CAMPAIGN_DIR, load_spec

    case = dict(load_spec(CAMPAIGN_DIR / "robustness.toml").case(32))
    case["feedback"] = dict(case.get("feedback", {}), momentum_gain=GAIN)
    run = run_pipeline(parse_scenario(case, name=case["name"]))
    assert run.closed_loop.converged, run.closed_loop.message
    assert run.passed, run.cause
