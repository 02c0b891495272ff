"""The Chebyshev quadrature of the triangular original model (12) against Runge-Kutta, and the
chart-free pose ODE against H (7)-(8) and the momentum integral (6)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.polynomial import chebyshev as C

from sphere_rotors.planning.model import (
    angular_velocity,
    control_matrix_H,
    montana_matrix,
    pose_derivative,
)
from sphere_rotors.planning.orientation import orientation_matrix
from sphere_rotors.planning.params import RobotParams
from sphere_rotors.planning.quadrature import ChebyshevPath, clenshaw_at, integrate_triangular
from sphere_rotors.planning.steering import Circle

from .support import rk_states

#: Agreement of the Chebyshev quadrature with the reference, end and interior points.
QUAD_TOL = 1e-10
#: Landing accuracy of the rolls (integrated with rtol 1e-12).
ROLL_TOL = 1e-9
SEED = 1402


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
# The one-point evaluation


def test_one_point_evaluation_is_numpys_to_the_last_bit():
    """clenshaw_at repeats chebval's operations on Python floats: equal bits for random series
    (3 to 4098 coefficients, decaying or not) at random points and both ends; a ChebyshevPath
    evaluated at one time gives the row of an evaluation at many."""
    rng = np.random.default_rng(SEED)
    for n in (3, 4, 34, 257, 4098):
        series = rng.normal(size=(5, n)) * np.exp(-rng.uniform(0, 40) * np.arange(n) / n)
        for x in (-1.0, 1.0, *rng.uniform(-1, 1, 5)):
            want = C.chebval(x, series.T)
            assert np.array_equal(clenshaw_at(float(x), series.tolist()), want)
        path = ChebyshevPath(2.7, series)
        t = rng.uniform(0, 2.7, 9)
        many = path(t)
        assert many.shape == (9, 5)
        for i, ti in enumerate(t):
            assert np.array_equal(path(ti), many[i]) and path(ti).shape == (5,)
            assert np.array_equal(path(np.array([ti])), many[i : i + 1])
