"""The nilpotent approximation (31) under the circle controls: closed forms (37), (51)-(53) versus
numerical integration, the inversion done by the steering steps, and the order of approximation
of the original model (12)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sphere_rotors.planning.model import state_derivative
from sphere_rotors.planning.nilpotent import (
    approximate_fields,
    figure_eight_endpoint,
    gamma_matrix,
    heading_circle_endpoint,
    privileged_coordinates,
    state_from_privileged,
)
from sphere_rotors.planning.params import RobotParams
from sphere_rotors.planning.steering import (
    Circle,
    SteeringOptions,
    heading_step,
    position_step,
)

#: Integration tolerances of the reference (solve_ivp DOP853).
RTOL, ATOL = 1e-12, 1e-14
#: Agreement of closed forms with the integrated approximate system.
CLOSED_FORM_TOL = 1e-10
#: Smallest accepted log2 of the error ratio when the circle radius halves: the generic order of
#: a privileged-coordinate approximation is w_j + 1 (4 for z4, z5; 3 for z3). Measured: ≈ 5 for
#: z4, z5 and ≈ 4 for z3 (the closed loops cancel one more order).
MIN_ORDER_W3 = 3.8
MIN_ORDER_W2 = 2.8
SEED = 37


def integrate(circles, rhs, y0):
    """Integrate ``ẏ = rhs(y, u(t))`` through the circles in turn; returns the end value."""
    y = np.asarray(y0, dtype=float)
    for c in circles:
        sol = solve_ivp(
            lambda t, y, c=c: rhs(y, c.inputs(t)),
            (0.0, c.duration), y, method="DOP853", rtol=RTOL, atol=ATOL,
        )  # fmt: skip
        assert sol.success
        y = sol.y[:, -1]
    return y


def nilpotent_rhs(params):
    return lambda z, u: approximate_fields(z, params) @ u


def original_rhs(params):
    return lambda x, u: state_derivative(x, u, params)


@pytest.mark.parametrize("k", [0.0, 2.5, 10.0])
@pytest.mark.parametrize(("sigma", "dT"), [(1.0, 1.0), (-1.0, 0.7)])
def test_heading_circle_lands_on_closed_form_37(k, sigma, dT):
    p = RobotParams(R=1.0, k=k)
    w = 2 * math.pi / dT
    for rho in (0.05, 0.8):
        circle = Circle(r=rho * w, theta=0.0, sigma=sigma, omega=w)
        end = integrate([circle], nilpotent_rhs(p), np.zeros(5))
        np.testing.assert_allclose(end, heading_circle_endpoint(circle.r, sigma, w),
                                   atol=CLOSED_FORM_TOL * max(1.0, rho**3 * 10))  # fmt: skip
        assert math.copysign(1.0, end[2]) == sigma  # z3 = σ π r²/ω²


def test_circle_angles_closed_form_35_36():
    """ϑ, ϕ along a circle are the integrals of the inputs (35)-(36), (47)-(50)."""
    for theta, sigma in [(0.0, 1.0), (0.0, -1.0), (1.1, 1.0), (-2.5, -1.0)]:
        c = Circle(r=1.3, theta=theta, sigma=sigma, omega=2 * math.pi / 0.8)
        t = np.linspace(0, c.duration, 9)
        sol = solve_ivp(lambda s, y, c=c: c.inputs(s), (0, c.duration), [0.0, 0.0], t_eval=t,
                        method="DOP853", rtol=RTOL, atol=ATOL)  # fmt: skip
        np.testing.assert_allclose(c.angles(t), sol.y.T, atol=1e-11)
        np.testing.assert_allclose(c.angles(c.duration), [0, 0], atol=1e-14)


@pytest.mark.parametrize("k", [0.0, 2.5, 10.0])
@pytest.mark.parametrize("theta", [0.0, 0.9, -2.2, math.pi])
def test_figure_eight_lands_on_closed_form_51_53(k, theta):
    p = RobotParams(R=1.0, k=k)
    for dT, rho in [(1.0, 0.1), (0.6, 0.4)]:
        w = 2 * math.pi / dT
        r = rho * w
        circles = [Circle(r, theta, 1.0, w), Circle(r, theta, -1.0, w)]
        end = integrate(circles, nilpotent_rhs(p), np.zeros(5))
        np.testing.assert_allclose(end, figure_eight_endpoint(r, theta, w), atol=CLOSED_FORM_TOL)


@pytest.mark.parametrize("k", [0.0, 2.5, 10.0])
def test_position_step_inverts_figure_eight(k):
    """position_step's circles move the nilpotent system to its target (X, Y) = (z4, z5) of the
    sub-goal, and z → x maps that back to the sub-goal (at ψ0 ≠ 0 too)."""
    p = RobotParams(R=1.2, k=k)
    opts = SteeringOptions(eta=0.5, dT=1.0)
    rng = np.random.default_rng(SEED)
    for _ in range(4):
        psi0 = rng.uniform(-math.pi, math.pi)
        state = np.array([0.0, 0.0, psi0, *rng.uniform(-2, 2, 2)])
        goal = rng.uniform(-2, 2, 2)
        first, second, sub, target = position_step(state, goal, p, opts)
        assert first.sigma == 1.0 and second.sigma == -1.0 and first.theta == second.theta
        np.testing.assert_allclose(sub, state[3:] + 0.5 * (goal - state[3:]), atol=1e-14)
        # the target is the sub-goal's image z = Γ(ψ0)(x_sub − x_i)
        z_sub = privileged_coordinates(np.r_[0, 0, psi0, sub], state, p)
        np.testing.assert_allclose(target, z_sub[3:], atol=1e-14)
        end = integrate([first, second], nilpotent_rhs(p), np.zeros(5))
        np.testing.assert_allclose(end, [0, 0, 0, *target], atol=CLOSED_FORM_TOL)
        np.testing.assert_allclose(state_from_privileged(end, state, p), np.r_[0, 0, psi0, sub],
                                   atol=1e-9)  # fmt: skip


@pytest.mark.parametrize("k", [0.0, 2.5, 10.0])
def test_heading_step_inverts_heading_circle(k):
    """heading_step's circle moves z3 of the nilpotent system to Ψ^d = η(ψf − ψi)/(2k − 1); with
    z3 measured from ψ0 this is the sub-goal ψi + η(ψf − ψi), at any ψ0."""
    p = RobotParams(R=1.0, k=k)
    opts = SteeringOptions(eta=0.6, dT=1.0)
    for psi0, psif in [(3 * math.pi / 4, 0.0), (-1.0, 2.0), (0.4, 0.1), (2.0, 2.0 - 1e-6)]:
        state = np.array([0.0, 0.0, psi0, 0.5, -0.3])
        circle, sub, target = heading_step(state, psif, p, opts)
        assert target == pytest.approx(0.6 * (psif - psi0) / (2 * k - 1), rel=1e-14)
        assert sub == pytest.approx(psi0 + 0.6 * (psif - psi0), rel=1e-14)
        # σ = sign Ψ^d: sign(ψf − ψi) for k > 1/2, reversed for the hypothetical k = 0
        assert circle.sigma == math.copysign(1.0, (psif - psi0) * (2 * k - 1))
        end = integrate([circle], nilpotent_rhs(p), np.zeros(5))
        np.testing.assert_allclose(end[:3], [0, 0, target], atol=CLOSED_FORM_TOL)
        assert state_from_privileged(np.r_[0, 0, end[2], 0, 0], state, p)[2] == pytest.approx(
            sub, abs=1e-10
        )


def _approximation_errors(params, circles_of_rho, x0, rhos):
    errs, sizes = [], []
    for rho in rhos:
        circles = circles_of_rho(rho)
        zn = integrate(circles, nilpotent_rhs(params), np.zeros(5))
        xo = integrate(circles, original_rhs(params), x0)
        zo = privileged_coordinates(xo, x0, params)
        errs.append(np.abs(zo - zn))
        sizes.append(np.abs(zn))
    return np.array(errs), np.array(sizes)


@pytest.mark.parametrize("k", [2.5, 10.0])
@pytest.mark.parametrize("kind", ["heading", "figure_eight"])
def test_nilpotent_error_scales_with_next_order(k, kind):
    """Original model (12) in z = Γ(x − x0) versus the nilpotent system, tiny circles: halving the
    radius divides the z4, z5 errors by at least 2^3.8 (measured ≈ 2^5) and the z3 error by at
    least 2^2.8 (measured ≈ 2^4), while z itself scales as 2^3 (z4, z5) and 2^2 (z3)."""
    p = RobotParams(R=1.0, k=k)
    w = 2 * math.pi
    x0 = np.array([0.0, 0.0, 0.8, 0.3, -0.4])
    if kind == "heading":

        def circles(rho):
            return [Circle(rho * w, 0.0, 1.0, w)]
    else:

        def circles(rho):
            return [Circle(rho * w, 0.3, 1.0, w), Circle(rho * w, 0.3, -1.0, w)]

    rhos = [0.1, 0.05, 0.025]
    errs, sizes = _approximation_errors(p, circles, x0, rhos)
    orders = np.log2(errs[:-1] / errs[1:])
    print(f"\n{kind} k={k}: log2 error ratios (z3, z4, z5) =", np.round(orders[:, 2:], 2).tolist())
    assert (orders[:, 3:] >= MIN_ORDER_W3).all(), orders
    if kind == "heading":
        assert (orders[:, 2] >= MIN_ORDER_W2).all(), orders
        # relative error of the steered coordinate vanishes with the radius
        assert errs[-1, 2] / sizes[-1, 2] < 1e-3
    else:
        assert errs[:, :3].max() < 1e-12  # closed loops: ϑ, ϕ and (by symmetry) ψ come back
        rel = errs[-1, 3:].max() / sizes[-1, 3:].max()
        assert rel < 0.05, rel  # measured 0.4 % (k = 2.5) and 1.7 % (k = 10)


def test_gamma_maps_subgoal_distance_consistently():
    """(41)-(42): the image of a planar displacement is a rotation by ψ0 scaled by 1/(R(1 − 3k))."""
    p = RobotParams(R=0.8, k=2.5)
    for psi0 in (0.0, 0.6, -2.0):
        G = gamma_matrix(psi0, p)[3:, 3:]
        np.testing.assert_allclose(G @ G.T, np.eye(2) / (0.8 * (1 - 7.5)) ** 2, atol=1e-14)
        d = np.array([0.3, -0.7])
        X, Y = G @ d
        s, c = math.sin(psi0), math.cos(psi0)
        assert X == pytest.approx((s * d[0] + c * d[1]) / (0.8 * (1 - 7.5)), abs=1e-14)
        assert Y == pytest.approx((c * d[0] - s * d[1]) / (0.8 * (1 - 7.5)), abs=1e-14)
