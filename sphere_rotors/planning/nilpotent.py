"""Nilpotent approximation of (12) at a south-pole point x0 = (0, 0, ψ0, x0, y0), Section III-A.

Privileged coordinates z = Γ (x − x0) (14), (21)-(25), with weights (1, 1, 2, 3, 3), and the
approximate fields (31) obtained by keeping the terms of weighted degree −1. In these
coordinates the approximation does not depend on ψ0 (the paper's (23)-(31) write z3 = γ33 ψ,
which only agrees at ψ0 = 0; here z3 is measured from the expansion point).

With a = 1/(1 − 3k) and b = γ33 = 1/(2k − 1) the approximate system is

    ż1 = u1,  ż2 = u2,  ż3 = b ((1 − k) z2 u1 + k z1 u2),
    ż4 = (a/b) z3 u1,   ż5 = (a/2) z2² u1 + (a/b) z3 u2.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .params import RobotParams

WEIGHTS = (1, 1, 2, 3, 3)


def _check_k(k: float) -> None:
    if abs(2 * k - 1) < 1e-12 or abs(3 * k - 1) < 1e-12:
        raise ValueError(
            f"the nilpotent approximation is singular for k = {k} (2k − 1 or 3k − 1 = 0)"
        )


def gamma_matrix(psi0: float, params: RobotParams) -> NDArray[np.float64]:
    """Γ = [g1 g2 g3 g4 g5]⁻¹ at (0, 0, ψ0, ·, ·), eqs. (18)-(20).

    Nonzero entries: γ11 = γ22 = 1, γ33 = 1/(2k − 1), γ42 = 1/(3k − 1), γ51 = −1/(3k − 1)
    (the text shows γ42 = γ51; the inverse has opposite signs), γ44 = −γ55 = sin ψ0 / (R(1 − 3k)),
    γ45 = γ54 = cos ψ0 / (R(1 − 3k)). Brackets use [f, g] = (∂g/∂x) f − (∂f/∂x) g.
    """
    k, R = params.k, params.R
    _check_k(k)
    s, c = math.sin(psi0), math.cos(psi0)
    a = 1.0 / (1.0 - 3.0 * k)
    G = np.zeros((5, 5))
    G[0, 0] = G[1, 1] = 1.0
    G[2, 2] = 1.0 / (2.0 * k - 1.0)
    G[3, 1], G[4, 0] = -a, a
    G[3, 3], G[3, 4] = a * s / R, a * c / R
    G[4, 3], G[4, 4] = a * c / R, -a * s / R
    return G


def privileged_coordinates(state: ArrayLike, x0: ArrayLike, params: RobotParams) -> NDArray:
    """z = Γ(x0) (x − x0), eqs. (14), (21)-(25); exact privileged coordinates at a south-pole x0."""
    x0 = np.asarray(x0, dtype=float)
    G = gamma_matrix(float(x0[2]), params)
    return (np.asarray(state, dtype=float) - x0) @ G.T


def state_from_privileged(z: ArrayLike, x0: ArrayLike, params: RobotParams) -> NDArray:
    """Inverse of :func:`privileged_coordinates`: x = x0 + Γ⁻¹ z."""
    x0 = np.asarray(x0, dtype=float)
    G = gamma_matrix(float(x0[2]), params)
    return x0 + np.linalg.solve(G, np.asarray(z, dtype=float).T).T


def approximate_fields(z: ArrayLike, params: RobotParams) -> NDArray[np.float64]:
    """The nilpotent fields g̃1, g̃2 of (31) in privileged coordinates, shape (..., 5, 2)."""
    k = params.k
    _check_k(k)
    a, b = 1.0 / (1.0 - 3.0 * k), 1.0 / (2.0 * k - 1.0)
    z = np.asarray(z, dtype=float)
    z1, z2, z3 = z[..., 0], z[..., 1], z[..., 2]
    one, zero = np.ones_like(z1), np.zeros_like(z1)
    g1 = np.stack([one, zero, b * (1 - k) * z2, (a / b) * z3, 0.5 * a * z2 * z2], -1)
    g2 = np.stack([zero, one, b * k * z1, zero, (a / b) * z3], -1)
    return np.stack([g1, g2], -1)


def heading_circle_endpoint(r: float, sigma: float, omega: float) -> NDArray[np.float64]:
    r"""Closed-form end of the approximate system under (33)-(34) over one period 2π/ω, eq. (37).

    .. math:: z(2π/ω) = (0,\ 0,\ σ π r^2/ω^2,\ 0,\ π r^3/ω^3)

    The first three entries are (37); the last two (not steered in the first part) are the
    approximation's prediction of the drift of the contact point on the plane.
    """
    rho = r / omega
    return np.array([0.0, 0.0, sigma * math.pi * rho**2, 0.0, math.pi * rho**3])


def figure_eight_endpoint(r: float, theta: float, omega: float) -> NDArray[np.float64]:
    """Closed-form end of the approximate system under (43)-(46), eqs. (51)-(53) re-derived.

    Two circles of radius r/ω (the first counter-clockwise from phase θ, the second clockwise)
    bring z1, z2, z3 back to 0 and move

    .. math:: z_4 = −\\frac{2π r^3}{ω^3} \\sin θ, \\qquad z_5 = \\frac{2π r^3}{ω^3} \\cos θ,

    independently of k (the k-dependence of a and b cancels).
    """
    m = 2.0 * math.pi * r**3 / omega**3
    return np.array([0.0, 0.0, 0.0, -m * math.sin(theta), m * math.cos(theta)])
