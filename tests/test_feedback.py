"""Feedback within a segment: the chart-free linearisation against the nonlinear model, the pose
error against scipy, and LQR tracking against the open loop in MuJoCo."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sphere_rotors.planning.feedback import (
    FeedbackOptions,
    error_dynamics,
    pose_error,
    tracking_gains,
)
from sphere_rotors.planning.model import pose_derivative
from sphere_rotors.planning.params import ParameterError, RobotParams
from sphere_rotors.planning.planner import plan_motion
from sphere_rotors.planning.planner_options import PlannerOptions
from sphere_rotors.planning.state import wrapped_difference
from sphere_rotors.planning.timing.time_plan import time_plan
from sphere_rotors.simulation.faults import Faults
from sphere_rotors.simulation.plant import PlantRun
from sphere_rotors.simulation.robot import build_robot
from sphere_rotors.simulation.tracking import track_plan

#: Relative agreement of the linearisation with central differences of the nonlinear model.
LINEARISATION_TOL = 1e-6


def _error_rate(rot, qd, rot_m, qd_m, params):
    """(η̇, δṗ) of the measured pose against the reference, from the nonlinear model: with
    R_m = exp([η]) R, d/dt (R_m Rᵀ) = Ṙ_m Rᵀ + R_m Ṙᵀ is [η̇] to first order in η."""
    rd, xyd = pose_derivative(rot, qd, params)
    rd_m, xyd_m = pose_derivative(rot_m, qd_m, params)
    m = rd_m @ rot.T + rot_m @ rd.T
    return np.r_[(m[2, 1] - m[1, 2]) / 2, (m[0, 2] - m[2, 0]) / 2, (m[1, 0] - m[0, 1]) / 2,
                 xyd_m - xyd]  # fmt: skip


@pytest.mark.parametrize("seed", range(5))
def test_the_linearisation_is_the_derivative_of_the_nonlinear_model(seed):
    """ė = A e + B δq against central differences of pose_derivative at random poses (through
    the singular line as well: the chart-free form has none)."""
    rng = np.random.default_rng(seed)
    params = RobotParams(R=rng.uniform(0.5, 2), k=rng.uniform(2.5, 10), c=rng.uniform(0.01, 0.1))
    rot = Rotation.random(random_state=seed).as_matrix()
    qd = rng.uniform(-100, 100, 2)
    a, b = error_dynamics(rot[None], qd[None], params)
    h = 1e-6
    num = np.zeros((5, 7))
    for j in range(5):
        e = np.zeros(5)
        e[j] = h
        for sgn in (1, -1):
            rot_m = Rotation.from_rotvec(sgn * e[:3]).as_matrix() @ rot
            # A position offset does not change the rates (the model is invariant in (x, y)).
            num[:, j] += sgn * _error_rate(rot, qd, rot_m, qd, params) / (2 * h)
    for j in range(2):
        d = np.zeros(2)
        d[j] = h * 100
        num[:, 5 + j] = (_error_rate(rot, qd, rot, qd + d, params)
                         - _error_rate(rot, qd, rot, qd - d, params)) / (2 * d[j])  # fmt: skip
    ab = np.concatenate([a[0], b[0]], axis=1)
    assert np.abs(ab - num).max() <= LINEARISATION_TOL * max(1.0, np.abs(ab).max())


def test_pose_error_is_the_rotation_vector_and_the_offset():
    rng = np.random.default_rng(1)
    for _ in range(20):
        ref = Rotation.random(random_state=rng)
        v = rng.normal(size=3) * rng.uniform(1e-9, 3.0)
        meas = Rotation.from_rotvec(v) * ref
        qm, qr = meas.as_quat()[[3, 0, 1, 2]], ref.as_quat()[[3, 0, 1, 2]]
        e = pose_error(qm, 1.5, -2.0, -qr, 1.0, -1.0)  # the sign of a quaternion is irrelevant
        expected = (meas * ref.inv()).as_rotvec()
        assert np.allclose(e[:3], expected, atol=1e-12)
        assert e[3:] == pytest.approx((0.5, -1.0))


def test_options_are_validated_with_the_field_named():
    with pytest.raises(ParameterError, match=r"control_period: 0\.5 is outside"):
        FeedbackOptions(control_period=0.5)
    with pytest.raises(ParameterError, match="feedback must be true or false"):
        FeedbackOptions(feedback=1)  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="max_replans must be an integer"):
        FeedbackOptions(max_replans=2.5)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def wrong_k():
    """A robot whose planner has k 10 % too large, and the time plan of a short motion."""
    robot = build_robot(k=4.0, planner_k_scale=1.1)
    start, goal = (0.0, 0.0, 1.0, 0.6, 0.4), (0.0, 0.0, 0.0, 0.0, 0.0)
    res = plan_motion(start, goal, robot.planner_params, PlannerOptions())
    assert res.converged
    return robot, time_plan(res.plan, robot.time_limits()).plan, np.asarray(goal)


def _run(robot, plan, feedback, options=None):
    run = PlantRun(robot, Faults(), 0, plan.start, plan.final_state)
    run.reset(plan.start)
    return track_plan(plan, robot, run, options or FeedbackOptions(), feedback=feedback)


@pytest.mark.slow
def test_feedback_beats_the_open_loop_on_a_k_error(wrong_k):
    """The plan made with k × 1.1 misses its own end by ~0.1 open loop; tracked with LQR at the
    control rate, the miss and the largest error to the plan on the way shrink (measured: the
    position's end miss 0.058 → 0.009 m, the largest error 0.103 → 0.084; the default weights
    leave the heading, which the steering re-plans best, loosely held)."""
    robot, plan, _ = wrong_k
    end = np.asarray(plan.final_state)
    runs = [_run(robot, plan, fb).playback.trace for fb in (False, True)]
    miss = [np.abs(wrapped_difference(tr.state[-1], end)) for tr in runs]
    worst = [np.abs(wrapped_difference(tr.state, tr.planned)).max() for tr in runs]
    assert miss[0].max() > 0.05
    assert miss[1][3:].max() < miss[0][3:].max() / 4
    assert miss[1].max() < miss[0].max() / 2
    assert worst[1] < worst[0]
    stronger = _run(robot, plan, True, FeedbackOptions(heading_scale=0.1)).playback.trace
    assert np.abs(wrapped_difference(stronger.state[-1], end)).max() < miss[0].max() / 10


@pytest.mark.slow
def test_the_correction_respects_its_bounds(wrong_k):
    robot, plan, _ = wrong_k
    o = FeedbackOptions(max_correction=2.0, correction_rate=5.0, angle_scale=0.01,
                        heading_scale=0.01, position_scale=0.01)  # fmt: skip
    tr = _run(robot, plan, True, o)
    dq = tr.correction
    assert np.abs(dq).max() <= 2.0 + 1e-12
    per = round(o.control_period / robot.dt)
    steps = np.abs(np.diff(dq[::per], axis=0))
    assert steps.max() <= 5.0 * o.control_period * (1 + 1e-9)
    assert tr.saturated > 0
    # The command the servos got stays within the ctrlrange.
    assert np.abs(tr.playback.trace.command).max() <= robot.ctrl_limit + 1e-9


def test_the_gains_vanish_without_a_cost_and_grow_with_it(wrong_k):
    _, plan, _ = wrong_k
    weak = tracking_gains(plan, FeedbackOptions(angle_scale=10, heading_scale=1e3,
                                                position_scale=1e3), plan.duration)  # fmt: skip
    strong = tracking_gains(plan, FeedbackOptions(angle_scale=0.01, position_scale=0.01), 2.0)
    assert np.abs(weak.K[:, :, :5]).max() < np.abs(strong.K[:, :, :5]).max() / 100


def test_the_one_quaternion_product_is_the_rotations_composition_for_floats_arrays_and_symbols():
    """``quaternion_product`` (floats), ``qmul`` (arrays) and the NLP's CasADi product are one
    product, the composition of the rotations (scipy's, w first)."""
    import casadi as ca

    from sphere_rotors.planning.optimal.rotor_path import qmul
    from sphere_rotors.planning.optimal.transcription import _quat_product
    from sphere_rotors.planning.orientation import quaternion_product

    ra, rb = Rotation.random(2, random_state=3)
    a, b = ra.as_quat(scalar_first=True), rb.as_quat(scalar_first=True)
    composed = (ra * rb).as_quat(scalar_first=True)
    plain = np.array(quaternion_product(tuple(map(float, a)), tuple(map(float, b))))
    np.testing.assert_allclose(plain, composed, atol=1e-15)
    batched = qmul(np.stack([a, b]), np.stack([b, a]))
    assert np.array_equal(batched[0], plain)
    sym = ca.DM(_quat_product(ca, ca.DM(a), ca.DM(b))).full().ravel()
    assert np.array_equal(sym, plain)
