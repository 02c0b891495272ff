"""Numerical integration checks of the original model: the Chebyshev quadrature of the triangular
system against Runge-Kutta, the trivial manoeuvres (geodesic rolls) against the rotor-speed
dynamics ẋ = H(x) q̇ and the chart-free pose ODE, and the rolling constraints along the rolls."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sphere_rotors.model import (
    angular_velocity,
    control_matrix_H,
    montana_matrix,
    pose_derivative,
    rotor_momentum_residual,
    state_derivative,
)
from sphere_rotors.orientation import contact_angles_from_matrix, orientation_matrix
from sphere_rotors.params import RobotParams
from sphere_rotors.quadrature import integrate_triangular
from sphere_rotors.steering import Circle
from sphere_rotors.trivial import roll_from_south_pole, roll_to_south_pole, south_pole_image

#: Reference Runge-Kutta tolerances (DOP853).
RK_RTOL, RK_ATOL = 1e-13, 1e-14
#: Agreement of the Chebyshev quadrature with the reference, end and interior points.
QUAD_TOL = 1e-10
#: Landing accuracy of the rolls (integrated with rtol 1e-12).
ROLL_TOL = 1e-9
SEED = 1402


def wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def rk_states(controls, start, duration, params, t_eval):
    sol = solve_ivp(
        lambda t, x: state_derivative(x, controls(t), params), (0.0, duration), start,
        method="DOP853", rtol=RK_RTOL, atol=RK_ATOL, t_eval=t_eval,
    )  # fmt: skip
    assert sol.success
    return sol.y.T


def integrate_H(qdot, start, duration, params, t_eval=None, rtol=1e-12):
    """ẋ = H(x) q̇(t) in the contact coordinates."""
    sol = solve_ivp(
        lambda t, x: control_matrix_H(x, params) @ qdot(t), (0.0, duration), start,
        method="DOP853", rtol=rtol, atol=1e-13, t_eval=t_eval,
    )  # fmt: skip
    assert sol.success
    return sol.y.T


def integrate_pose(qdot, rot0, xy0, duration, params, t_eval=None, rtol=1e-12):
    """Chart-free Ṙ = Ω(ω) R, centre velocity R (ωy, −ωx); returns rotations and positions."""

    def rhs(t, y):
        rd, xyd = pose_derivative(y[:9].reshape(3, 3), qdot(t), params)
        return np.concatenate([rd.ravel(), xyd])

    sol = solve_ivp(rhs, (0.0, duration), np.concatenate([np.ravel(rot0), xy0]),
                    method="DOP853", rtol=rtol, atol=1e-13, t_eval=t_eval)  # fmt: skip
    assert sol.success
    return sol.y[:9].T.reshape(-1, 3, 3), sol.y[9:].T


# ------------------------------------------------------------------------------------------------
# Chebyshev quadrature of the triangular model versus Runge-Kutta


def _random_starts(rng, n):
    return np.column_stack([rng.uniform(-0.6, 0.6, (n, 2)), rng.uniform(-math.pi, math.pi, n),
                            rng.uniform(-3, 3, (n, 2))])  # fmt: skip


@pytest.mark.parametrize("k", [0.0, 2.5, 10.0])
def test_quadrature_matches_runge_kutta_heading_circle(k):
    p = RobotParams(R=1.0, k=k)
    rng = np.random.default_rng(SEED)
    worst = 0.0
    for start in _random_starts(rng, 3):
        sigma = rng.choice([-1.0, 1.0])
        c = Circle(r=rng.uniform(0.3, 0.8) * 2 * math.pi, theta=0.0, sigma=sigma, omega=2 * math.pi)
        path = integrate_triangular(c.inputs, start, c.duration, p)
        t = np.linspace(0.0, c.duration, 13)
        ref = rk_states(c.inputs, start, c.duration, p, t)
        worst = max(worst, np.abs(path(t) - ref).max())
        np.testing.assert_allclose(path(t), ref, atol=QUAD_TOL)
        np.testing.assert_allclose(path.end, ref[-1], atol=QUAD_TOL)
        np.testing.assert_allclose(path.start, start, atol=1e-14)
    print(f"\nheading circle k={k}: max |quadrature − DOP853| = {worst:.1e}")


@pytest.mark.parametrize("k", [0.0, 2.5, 10.0])
def test_quadrature_matches_runge_kutta_figure_eight(k):
    p = RobotParams(R=0.9, k=k)
    rng = np.random.default_rng(SEED + 1)
    worst = 0.0
    for start in _random_starts(rng, 3):
        theta = rng.uniform(-math.pi, math.pi)
        w = 2 * math.pi / 0.8
        r = rng.uniform(0.2, 0.5) * w
        x = start
        for sigma in (1.0, -1.0):
            c = Circle(r=r, theta=theta, sigma=sigma, omega=w)
            path = integrate_triangular(c.inputs, x, c.duration, p)
            t = np.linspace(0.0, c.duration, 11)
            ref = rk_states(c.inputs, x, c.duration, p, t)
            worst = max(worst, np.abs(path(t) - ref).max())
            np.testing.assert_allclose(path(t), ref, atol=QUAD_TOL)
            x = ref[-1]
        np.testing.assert_allclose(x[:2], start[:2], atol=1e-12)  # closed circles
    print(f"\nfigure eight k={k}: max |quadrature − DOP853| = {worst:.1e}")


@pytest.mark.parametrize("k", [2.5, 10.0])
def test_figure_eight_returns_heading_on_original_model(k):
    """From the south pole the second circle of the figure eight undoes the first's ψ change on
    the original model (not only on the approximation), so the position part keeps ψ."""
    p = RobotParams(R=1.0, k=k)
    for theta, rho in [(0.3, 0.3), (-2.0, 0.5), (1.4, 0.2)]:
        w = 2 * math.pi
        x = np.array([0.0, 0.0, 0.7, 1.0, -1.0])
        for sigma in (1.0, -1.0):
            c = Circle(r=rho * w, theta=theta, sigma=sigma, omega=w)
            x = rk_states(c.inputs, x, c.duration, p, None)[-1]
        assert abs(x[2] - 0.7) < 1e-11, x


# ------------------------------------------------------------------------------------------------
# Model consistency: the chart-free pose ODE versus H, and the momentum integral


def test_pose_derivative_consistent_with_H_and_momentum():
    p = RobotParams.from_inertia(R=0.5, M=2.0, Jzz=0.1, Jr=0.01)
    rng = np.random.default_rng(SEED + 2)
    for _ in range(10):
        s = np.r_[rng.uniform(-1.4, 1.4, 2), rng.uniform(-3, 3, 3)]
        q = rng.normal(size=2)
        rot = orientation_matrix(*s[:3])
        rd, xyd = pose_derivative(rot, q, p)
        skew = rd @ rot.T
        np.testing.assert_allclose(skew, -skew.T, atol=1e-14)
        w = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
        np.testing.assert_allclose(w, angular_velocity(rot, q, p), atol=1e-14)
        # momentum about the contact point: J ω + Jr (q̇1 n1 + q̇2 n2) = 0, J = diag(Jxx, Jxx, Jzz)
        J = np.diag([p.Jxx, p.Jxx, p.Jzz])
        np.testing.assert_allclose(J @ w + p.Jr * (q[0] * rot[:, 0] + q[1] * rot[:, 1]), 0,
                                   atol=1e-14)  # fmt: skip
        xdot = control_matrix_H(s, p) @ q
        np.testing.assert_allclose(montana_matrix(s, p.R) @ w, xdot, atol=1e-12)
        np.testing.assert_allclose(xyd, xdot[3:], atol=1e-14)


# ------------------------------------------------------------------------------------------------
# Trivial manoeuvres


STARTS = [
    (0.7, -0.4, 1.2, 0.5, -1.0),
    (-0.3, 0.9, -2.5, -2.0, 1.5),
    (0.05, 0.02, 0.0, 0.0, 0.0),
]


@pytest.mark.parametrize("start", STARTS)
@pytest.mark.parametrize("k", [0.0, 2.5, 10.0])
def test_roll_to_south_pole_under_H(start, k):
    p = RobotParams(R=1.3, k=k, c=0.2)
    roll = roll_to_south_pole(start, p, rate=0.5)
    q = roll.rotor_speeds(0.0, p.c)
    np.testing.assert_allclose(roll.rotor_speeds(np.linspace(0, roll.duration, 5), p.c),
                               np.tile(q, (5, 1)), atol=0)  # fmt: skip
    t = np.linspace(0.0, roll.duration, 9)
    x = integrate_H(lambda _t: q, np.asarray(start, float), roll.duration, p, t)
    np.testing.assert_allclose(x[-1, :2], 0.0, atol=ROLL_TOL)
    np.testing.assert_allclose(x[-1], roll.end, atol=ROLL_TOL)
    np.testing.assert_allclose(x, roll.state(t), atol=ROLL_TOL)
    assert abs(roll.angle - math.acos(math.cos(start[0]) * math.cos(start[1]))) < 1e-14


@pytest.mark.parametrize("start", [(2.3, 0.4, 0.8, 1.0, 2.0), (-2.0, -0.6, -1.0, 0.0, 0.0)])
def test_roll_across_singular_line_chart_free(start):
    """|ϑ| > π/2: the roll crosses ϑ = ±π/2; the chart-free pose ODE driven by the roll's rotor
    speeds lands on the south pole, and ẋ = H q̇ (regular on that line) agrees."""
    p = RobotParams(R=1.0, k=2.5, c=0.1)
    roll = roll_to_south_pole(start, p, rate=0.5)
    assert roll.angle > math.pi / 2
    q = roll.rotor_speeds(0.0, p.c)
    t = np.linspace(0.0, roll.duration, 17)
    rots, xy = integrate_pose(lambda _t: q, orientation_matrix(*start[:3]), np.array(start[3:]),
                              roll.duration, p, t)  # fmt: skip
    ang = contact_angles_from_matrix(rots[-1])
    np.testing.assert_allclose(wrap(ang[:2]), 0.0, atol=ROLL_TOL)
    end = roll.end
    assert abs(wrap(ang[2] - end[2])) < ROLL_TOL
    np.testing.assert_allclose(xy[-1], end[3:], atol=ROLL_TOL)
    # the closed-form pose along the way
    rot_cf, xy_cf = roll.pose(t)
    np.testing.assert_allclose(rots, rot_cf, atol=ROLL_TOL)
    np.testing.assert_allclose(xy, xy_cf, atol=ROLL_TOL)
    # ϑ passes through ±π/2 on the way
    th = roll.state(t)[:, 0]
    assert th.min() < math.pi / 2 < th.max() or th.min() < -math.pi / 2 < th.max()
    # the contact-coordinate ODE agrees (H is regular on ϑ = ±π/2)
    x = integrate_H(lambda _t: q, np.asarray(start, float), roll.duration, p, t)
    np.testing.assert_allclose(wrap(x[-1, :3] - end[:3]), 0.0, atol=ROLL_TOL)
    np.testing.assert_allclose(x[-1, 3:], end[3:], atol=ROLL_TOL)


GOALS = [
    (0.4, -0.5, -2.0, 1.5, -1.0),
    (-1.0, 0.3, 2.9, -2.0, 0.5),
    (2.2, -0.3, 0.5, 0.0, 1.0),  # |ϑ| > π/2
]


@pytest.mark.parametrize("goal", GOALS)
def test_south_pole_image_then_roll_lands_on_goal(goal):
    p = RobotParams(R=1.1, k=2.5, c=0.3)
    image = south_pole_image(goal, p)
    assert abs(image[0]) < 1e-12 and abs(image[1]) < 1e-12
    roll = roll_from_south_pole(image, goal, p, rate=0.7)
    np.testing.assert_allclose(wrap(roll.end[:3] - np.array(goal[:3])), 0.0, atol=1e-12)
    np.testing.assert_allclose(roll.end[3:], goal[3:], atol=1e-12)
    q = roll.rotor_speeds(0.0, p.c)
    rots, xy = integrate_pose(lambda _t: q, orientation_matrix(*image[:3]), image[3:],
                              roll.duration, p)  # fmt: skip
    np.testing.assert_allclose(rots[-1], orientation_matrix(*goal[:3]), atol=ROLL_TOL)
    np.testing.assert_allclose(xy[-1], goal[3:], atol=ROLL_TOL)


def test_roll_from_offset_south_pole_state_carries_offset():
    """A heading error δψ and position error δp at the south pole become exactly a heading error
    δψ at the goal (ϑ, ϕ exact) and a position error ≤ |δp| + R α |δψ| (the roll's displacement
    of length R α is turned by δψ). This bounds what the final roll adds to the planner error."""
    p = RobotParams(R=1.0, k=2.5)
    goal = np.array([0.9, -0.6, 0.3, 0.2, -0.4])
    image = south_pole_image(goal, p)
    alpha = math.acos(math.cos(goal[0]) * math.cos(goal[1]))
    for dpsi, dxy in [(1e-3, (0.0, 0.0)), (-7e-4, (3e-4, -5e-4)), (0.0, (1e-3, 0.0))]:
        s = image + np.r_[0.0, 0.0, dpsi, dxy]
        end = roll_from_south_pole(s, goal, p, rate=0.5).end
        np.testing.assert_allclose(end[:2], goal[:2], atol=1e-12)
        assert wrap(end[2] - goal[2]) == pytest.approx(dpsi, abs=1e-12)
        err = math.hypot(*(end[3:] - goal[3:]))
        assert err <= math.hypot(*dxy) + p.R * alpha * abs(dpsi) + 1e-12


@pytest.mark.parametrize("k", [2.5, 10.0])
def test_rolls_are_pure_rolling_and_realisable(k):
    """Along a roll ωz = 0, n3 · J ω = 0, and the closed-form motion is the one the rotor speeds
    produce (ω from finite differences of the pose equals the momentum-integral ω)."""
    p = RobotParams(R=0.8, k=k, c=0.15)
    h = 1e-6
    for start in [*STARTS[:2], (2.3, 0.4, 0.8, 1.0, 2.0)]:
        for roll in (roll_to_south_pole(start, p, rate=0.5),
                     roll_from_south_pole(np.r_[0, 0, 0.4, 0, 0], start, p, rate=0.5)):  # fmt: skip
            q = roll.rotor_speeds(0.0, p.c)
            for t in np.linspace(0.1, 0.9, 5) * roll.duration:
                (rp, rm), (xp, xm) = roll.pose(np.array([t + h, t - h]))
                rot, _ = roll.pose(t)
                skew = (rp - rm) / (2 * h) @ rot.T
                w = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
                assert abs(w[2]) < 1e-8  # ωz = 0
                assert abs(rot[:, 2] @ (np.array([1.0, 1.0, 1.0 / k]) * w)) < 1e-8  # n3·Jω/Jxx
                assert abs(rotor_momentum_residual(rot, w, p)) < 1e-8
                np.testing.assert_allclose(w, angular_velocity(rot, q, p), atol=1e-8)
                np.testing.assert_allclose((xp - xm) / (2 * h), p.R * np.array([w[1], -w[0]]),
                                           atol=1e-8)  # fmt: skip
                assert np.linalg.norm(w) == pytest.approx(abs(roll.rate), rel=1e-8)
