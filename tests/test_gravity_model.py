"""The reduced model with a centre-of-mass offset (planning/gravity_model.py, issue 34): it is the
driftless model without an offset and without momentum (to 1e-12), its momentum and torque are
MuJoCo's, and driven by MuJoCo's recorded rotor speeds it follows MuJoCo's unbalanced shell to
MuJoCo's own floor, where the driftless model is 0.03-0.18 rad off (docs/guide/gravity.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sphere_rotors.planning.feedback import error_dynamics as driftless_error_dynamics
from sphere_rotors.planning.gravity import gravity_torque, rest_attitude, unheld_torque
from sphere_rotors.planning.gravity_model import GravityModel, _flat_rates, error_dynamics, rollout
from sphere_rotors.planning.methods import plan_by_method
from sphere_rotors.planning.model import pose_derivative
from sphere_rotors.planning.orientation import (
    contact_angles_from_quaternion,
    matrix_from_quaternion,
    orientation_matrix,
    quaternion_from_matrix,
)
from sphere_rotors.planning.params import ParameterError, RobotParams
from sphere_rotors.planning.planner_options import PlannerOptions
from sphere_rotors.simulation.gravity_fidelity import gravity_fidelity
from sphere_rotors.simulation.measures import momentum_about_contact
from sphere_rotors.simulation.playback import play_plan
from sphere_rotors.simulation.robot import build_robot
from tests.support import integrate_H, wrap

#: The shipped robot's quantities (R = 1 m, M = 7 kg, Jzz = 2.0575 kg m², Jr = 0.245 kg m²).
PARAMS = RobotParams.from_inertia(R=1.0, M=7.0, Jzz=2.0575333333333354, Jr=0.245)
#: The gravity model against MuJoCo over a 4 s planned motion and its rest: measured 3.5e-9 and
#: 2.7e-9 (rad, R) for the two offsets tested, at most 1.1e-8 over the 12 runs of
#: docs/guide/gravity.md; the driftless model's floor on the balanced robot is 3.2e-9, 4.5e-9.
MOTION_BAR = 2e-8
#: The same for a shell falling from rest with its rotors held, 3 s: measured 9.2e-12, 5.3e-12.
FALL_BAR = 5e-11
#: |L_model − L_MuJoCo| [kg m²/s]: MuJoCo's own drift of the conserved momentum on the balanced
#: robot is 3.1e-6 and 3.4e-6 over the same motions; the bar is 3× that.
MOMENTUM_BAR = 1e-5


def _random_poses(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    s = rng.uniform(-3, 3, size=(n, 3))
    return orientation_matrix(s[:, 0], s[:, 1], s[:, 2]), rng.normal(size=(n, 3)), \
        rng.uniform(-200, 200, size=(n, 2))  # fmt: skip


def test_without_offset_and_momentum_it_is_the_driftless_model():
    """d = 0, L = 0: ω = −c D h, the same Ṙ and ṗ as model.pose_derivative, L̇ = 0; and I_P is
    diag(Jxx, Jxx, Jzz) of eqs. (9)-(10) (Jr / c = Jxx), the mass M R² = Jxx − Jzz."""
    rot, _, qdot = _random_poses(200, 1)
    for params in (PARAMS, RobotParams(R=0.3, k=10.0, c=0.05, Jr=0.01)):
        model = GravityModel(params)
        want = pose_derivative(rot, qdot, params)
        got = model.derivative(rot, np.zeros((200, 3)), qdot)
        scale = np.abs(want[0]).max()
        np.testing.assert_allclose(got[0], want[0], rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(got[1], want[1], rtol=0, atol=1e-12 * scale * params.R)
        assert not np.any(got[2])
        jxx = params.Jr / params.c
        np.testing.assert_allclose(model.inertia(rot), np.broadcast_to(
            np.diag([jxx, jxx, jxx / params.k]), (200, 3, 3)), rtol=1e-14)  # fmt: skip
    assert GravityModel(PARAMS).mass == pytest.approx(7.0, rel=1e-14)
    assert GravityModel(RobotParams(R=0.3, k=10.0, c=0.05, Jr=0.01)).mass == pytest.approx(
        0.01 / 0.05 * 0.9 / 0.09, rel=1e-14)  # fmt: skip


def test_without_offset_the_rollout_is_the_contact_coordinates_model():
    """The chart-free rollout (quaternion, d = 0, L(0) = 0) against ẋ = H(x) q̇ integrated in
    (ϑ, ϕ, ψ, x, y) (another formulation, tests/support.py) over a smooth 3 s rotor history."""
    qdot = lambda t: np.array([40 * math.sin(1.3 * t), 30 * math.cos(0.7 * t) - 10])  # noqa: E731
    start = np.array([0.2, -0.3, 0.5, 0.1, -0.2])
    t = np.linspace(0.0, 3.0, 61)
    ref = integrate_H(qdot, start, 3.0, PARAMS, t_eval=t)
    quat0 = quaternion_from_matrix(orientation_matrix(*start[:3]))
    quats, xy, L = rollout(GravityModel(PARAMS), qdot, t, quat0, start[3:], rtol=1e-12)
    ang = contact_angles_from_quaternion(quats)
    assert np.abs(wrap(ang - ref[:, :3])).max() < 1e-9
    assert np.abs(xy - ref[:, 3:]).max() < 1e-9
    assert np.abs(L).max() == 0.0


def test_the_flat_rates_are_the_array_rates():
    """The integration's plain-float rates (closed-form ω) equal the array form (a 3×3 solve)
    with each term on and off, at 5 mm offsets and rotor speeds up to 200 rad/s."""
    rot, L, qdot = _random_poses(50, 2)
    quats = quaternion_from_matrix(rot)
    for flags in ({}, {"moving_contact": False}, {"offset_inertia": False}):
        model = GravityModel(PARAMS, (0.003, -0.002, 0.0035), **flags)
        rates = _flat_rates(model)
        for q, rr, ll, qd in zip(quats, rot, L, qdot, strict=True):
            w, lin, ldot = model.rates(rr, ll, qd)
            flat = np.array(rates(*q, 0.0, 0.0, *ll, *qd))
            np.testing.assert_allclose(flat[4:6], lin, rtol=0, atol=1e-12)
            np.testing.assert_allclose(flat[6:], ldot, rtol=0, atol=1e-12)
            # the quaternion's rate is ½ (0, ω) ⊗ q: recover ω from it
            qm = np.array([[-q[1], -q[2], -q[3]], [q[0], q[3], -q[2]],
                           [-q[3], q[0], q[1]], [q[2], -q[1], q[0]]])  # fmt: skip
            np.testing.assert_allclose(2 * qm.T @ flat[:4], w, rtol=0, atol=1e-12)


def test_momentum_and_inertia_are_mujocos():
    """L = I_P ω + Jr h against MuJoCo's momentum about the contact point from its bodies
    (measures.momentum_about_contact) for an unbalanced robot at random rolling velocities, to
    rounding: the offset's parallel-axis term of I_P included (without it, 2.3e-3 off)."""
    d = np.array([0.004, -0.003, 0.003])
    robot = build_robot(com_offset=d)
    model = GravityModel(robot.params, tuple(d), g=robot.gravity)
    plain = GravityModel(robot.params, tuple(d), g=robot.gravity, offset_inertia=False)
    m = robot.model
    rng = np.random.default_rng(3)
    a, v = robot.free_qpos, robot.free_dof
    qpos, qvel = np.tile(m.qpos0, (20, 1)), np.zeros((20, m.nv))
    rot, _, qdot = _random_poses(20, 4)
    omega = rng.normal(size=(20, 3))
    qpos[:, a + 2] = robot.contact_lever
    qpos[:, a + 3 : a + 7] = quaternion_from_matrix(rot)
    qvel[:, v : v + 3] = np.cross(omega, [0.0, 0.0, robot.contact_lever])  # rolling
    qvel[:, v + 3 : v + 6] = np.einsum("nji,nj->ni", rot, omega)  # body axes
    for pair in range(2):
        qvel[:, robot.rotor_dof[pair]] = qdot[:, pair, None]
    measured = momentum_about_contact(robot, qpos, qvel)
    scale = np.abs(measured).max()
    # measured: 7.4e-16 relative with the offset's term, 2.3e-3 without it
    assert np.abs(model.momentum(rot, omega, qdot) - measured).max() < 1e-14 * scale
    assert np.abs(plain.momentum(rot, omega, qdot) - measured).max() > 1e-3 * scale
    back = model.angular_velocity(rot, model.momentum(rot, omega, qdot), qdot)
    np.testing.assert_allclose(back, omega, rtol=0, atol=1e-12)


def test_the_torque_is_gravitys_and_mujocos():
    """m g e3 × (R_s d) is gravity.gravity_torque, and it is the rate MuJoCo's momentum starts
    with from rest (ω = 0: the moving-point term is zero). A flipped sign fails both."""
    d = np.array([0.005, -0.002, 0.001])
    for state in ((0.0, 0.0, 0.0), (0.4, -0.3, 1.1)):
        model = GravityModel(PARAMS, tuple(d))
        np.testing.assert_allclose(model.torque(orientation_matrix(*state)),
                                   gravity_torque(state, d, 7.0), rtol=1e-14, atol=1e-16)  # fmt: skip
    robot = build_robot(com_offset=d)
    start = (0.4, -0.3, 1.1, 0.0, 0.0)
    empty = plan_by_method(start, start, robot.planner_params, PlannerOptions(),
                           robot.time_limits()).plan  # fmt: skip
    pb = play_plan(empty, robot, tail_time=0.05)
    L = momentum_about_contact(robot, pb.qpos[[0, -1]], pb.qvel[[0, -1]])
    rate = (L[1] - L[0]) / (pb.trace.t[-1] - pb.trace.t[0])
    tau = GravityModel(robot.params, tuple(d), g=robot.gravity).torque(
        matrix_from_quaternion(pb.trace.quat[0]))  # fmt: skip
    # measured 6.5e-6 relative (over the 0.05 s the shell starts to tilt and the torque to turn)
    assert np.linalg.norm(rate - tau) < 3e-5 * np.linalg.norm(tau)


def test_a_falling_shell_follows_mujoco_and_not_when_the_sign_is_flipped():
    """Rotors held, the shell released upright (off the rest set) rolls under gravity for 3 s;
    the model follows it within FALL_BAR, the driftless model stays put (0.17 rad off), a model
    with the torque's sign flipped (the offset negated) falls the other way."""
    d = (0.005, 0.0, 0.0)
    robot = build_robot(com_offset=d)
    start = (0.0, 0.0, 0.7, 0.0, 0.0)
    empty = plan_by_method(start, start, robot.planner_params, PlannerOptions(),
                           robot.time_limits()).plan  # fmt: skip
    pb = play_plan(empty, robot, tail_time=3.0)
    f = gravity_fidelity(pb, robot, terms=False)
    assert f.worst < FALL_BAR, f
    assert f.driftless_worst > 1e-1
    assert f.momentum_error < MOMENTUM_BAR and f.momentum_max > 0.5
    flipped = gravity_fidelity(pb, robot, offset=-np.array(d), terms=False, rtol=1e-10)
    assert flipped.worst > 1e-1


def test_at_the_rest_attitude_nothing_moves():
    """At rest_attitude(d), rotors at rest: ω = 0 and L̇ = 0, the model stays put for 3 s, and
    MuJoCo too (planning/gravity.py's rest set); 0.01 rad off it, L̇ is not zero."""
    d = (0.004, -0.002, 0.002)
    theta, phi = rest_attitude(d)
    model = GravityModel(PARAMS, d)
    rot = orientation_matrix(theta, phi, 0.7)
    w, lin, ldot = model.rates(rot, np.zeros(3), np.zeros(2))
    assert np.abs(np.concatenate([w, lin, ldot])).max() < 1e-15
    quat0 = quaternion_from_matrix(rot)
    quats, xy, L = rollout(model, lambda t: np.zeros(2), np.linspace(0, 3, 4), quat0, (0.0, 0.0))
    assert np.abs(quats - quat0).max() < 1e-14 and np.abs(xy).max() < 1e-14
    assert np.abs(L).max() < 1e-14
    off = model.rates(orientation_matrix(theta + 0.01, phi, 0.7), np.zeros(3), np.zeros(2))[2]
    # a turn of 0.01 rad tilts the centre of mass by at most 0.01 rad off the vertical
    assert 0.5 < np.linalg.norm(off) / (7.0 * 9.81 * np.linalg.norm(d) * 0.01) <= 1.0
    robot = build_robot(com_offset=d)
    start = (theta, phi, 0.7, 0.0, 0.0)
    empty = plan_by_method(start, start, robot.planner_params, PlannerOptions(),
                           robot.time_limits()).plan  # fmt: skip
    pb = play_plan(empty, robot, tail_time=3.0)
    assert np.abs(pb.trace.state - pb.trace.state[0]).max() < 1e-12
    assert gravity_fidelity(pb, robot, terms=False).worst < 1e-12


def _error_rates(model, rot, L, qdot, e, dq):
    """The model's rates at the error e = (η, δp, δL) and δq less the plan's, η̇ to first order
    (ω − exp([η]×) ω_p; the left Jacobian's correction is second order)."""
    w0, lin0, ld0 = model.rates(rot, L, qdot)
    turn = Rotation.from_rotvec(e[:3]).as_matrix()
    w, lin, ld = model.rates(turn @ rot, L + e[5:], qdot + dq)
    return np.concatenate([w - turn @ w0, lin - lin0, ld - ld0])


def test_the_error_dynamics_are_the_models_derivative():
    """A, B of error_dynamics against central differences of the model's rates in the error
    e = (η, δp, δL) (R = exp([η]×) R_p), at 5 mm with each term on and off (measured: within
    3.1e-10 of the largest entry, steps of 3e-5); at d = 0, L = 0 their first five rows and columns are
    feedback.error_dynamics'."""
    rot, L, qdot = _random_poses(6, 5)
    eps, worst = 3e-5, 0.0
    for flags in ({}, {"moving_contact": False}, {"offset_inertia": False}):
        model = GravityModel(PARAMS, (0.003, -0.002, 0.0035), **flags)
        a, b = error_dynamics(model, rot, L, qdot)
        for i in range(6):
            args = (model, rot[i], L[i], qdot[i])
            fd_a = np.stack([_error_rates(*args, eps * u, np.zeros(2))
                             - _error_rates(*args, -eps * u, np.zeros(2)) for u in np.eye(8)],
                            axis=1) / (2 * eps)  # fmt: skip
            fd_b = np.stack([_error_rates(*args, np.zeros(8), eps * u)
                             - _error_rates(*args, np.zeros(8), -eps * u) for u in np.eye(2)],
                            axis=1) / (2 * eps)  # fmt: skip
            worst = max(worst, np.abs(a[i] - fd_a).max() / np.abs(fd_a).max(),
                        np.abs(b[i] - fd_b).max() / np.abs(fd_b).max())  # fmt: skip
    assert worst < 1e-9, worst
    a, b = error_dynamics(GravityModel(PARAMS), rot, np.zeros((6, 3)), qdot)
    a0, b0 = driftless_error_dynamics(rot, qdot, PARAMS)
    np.testing.assert_allclose(a[:, :5, :5], a0, rtol=0, atol=1e-12 * np.abs(a0).max())
    np.testing.assert_allclose(b[:, :5], b0, rtol=0, atol=1e-12 * np.abs(b0).max())


@pytest.mark.parametrize(("state", "d", "held"), [
    ((0.0, 0.0, 1.0), (0.005, 0.0, 0.0), True),  # level: n3 vertical, the torque horizontal
    ((0.4, -0.3, 1.2), (0.0, 0.0, -0.005), True),  # an offset along n3
    ((0.4, -0.3, 1.2), (0.005, 0.0, 0.0), False),
])  # fmt: skip
def test_the_rotors_hold_a_pose_only_where_the_unheld_torque_is_zero(state, d, held):
    """From rest, the rotors ramping at q̈ = Nᵀτ / Jr (N = [n1 | n2]: the in-plane part of the
    torque) keep the shell at rest where n3 · τ = 0 (L = Jr h all along, so ω = 0); elsewhere
    n3 · τ (gravity.unheld_torque) is left over and the shell turns whatever the rotors do."""
    model = GravityModel(PARAMS, d)
    rot = orientation_matrix(*state)
    tau = model.torque(rot)
    n = rot[:, :2]
    unheld = unheld_torque(state, d, 7.0)
    assert abs(unheld) == pytest.approx(np.linalg.norm(tau - n @ (n.T @ tau)), abs=1e-15)
    ramp = n.T @ tau / PARAMS.Jr
    t = np.linspace(0.0, 2.0, 5)
    quats, xy, _ = rollout(model, lambda s: ramp * s, t, quaternion_from_matrix(rot), (0.0, 0.0),
                           rtol=1e-12)  # fmt: skip
    moved = max(np.abs(contact_angles_from_quaternion(quats) - state).max(), np.abs(xy).max())
    if held:
        assert abs(unheld) < 1e-15 and moved < 1e-12
    else:
        assert abs(unheld) > 0.09 and moved > 1e-3  # n3 · τ = −0.101 of |τ| = 0.319 N m


@pytest.mark.slow
@pytest.mark.parametrize("d", [(0.001, 0.0, 0.0), (0.002, -0.002, 0.003)])
def test_a_planned_motion_on_an_unbalanced_robot_follows_mujoco(d):
    """A 1.2 m motion with ψ 1.2 planned for the balanced robot, played on one with the offset
    d (4 s with a 1.5 s rest): driven by MuJoCo's rotor speeds, the gravity model is within
    MOTION_BAR of MuJoCo, the driftless model 0.03-0.13 off, and each of the model's two small
    terms is worth more than 100 × the bar."""
    nominal, robot = build_robot(), build_robot(com_offset=d)
    result = plan_by_method((0.0,) * 5, (0.4, -0.3, 1.2, 1.0, 0.6), nominal.planner_params,
                            PlannerOptions(), nominal.time_limits())  # fmt: skip
    pb = play_plan(result.plan, robot, tail_time=1.5)
    assert pb.ok, pb.message
    f = gravity_fidelity(pb, robot)
    assert f.worst < MOTION_BAR, f
    assert f.momentum_error < MOMENTUM_BAR
    assert f.driftless_worst > 1e-2
    for other in (f.without_moving_contact, f.without_offset_inertia):
        assert f.largest(other) > 100 * MOTION_BAR


def test_bad_models_name_the_problem():
    with pytest.raises(ParameterError, match="Jr"):
        GravityModel(RobotParams(R=1.0, k=4.0, c=0.03), (0.0, 0.0, 0.001))
    with pytest.raises(ParameterError, match=r"com_offset: .* inside the shell"):
        GravityModel(PARAMS, (0.0, 0.0, 1.0))
    with pytest.raises(ParameterError, match="com_offset must be 3 finite numbers"):
        GravityModel(PARAMS, (0.0, math.nan, 0.0))
    with pytest.raises(ParameterError, match="g must be positive"):
        GravityModel(PARAMS, (0.0, 0.0, 0.001), g=-9.81)
