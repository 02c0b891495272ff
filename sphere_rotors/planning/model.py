"""The reduced model of Section II: Montana kinematics (4)-(5), the momentum integral (6), the
control system (7)-(8), the input transform (11) and the triangular system (12)-(13).

State order everywhere: x = (ϑ, ϕ, ψ, x, y). Angular velocities ω are in base-frame axes.
All functions broadcast over leading axes: a state array has shape (..., 5), inputs (..., 2).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .orientation import orientation_matrix
from .params import RobotParams


def _split(state: ArrayLike) -> tuple[NDArray[np.float64], ...]:
    s = np.asarray(state, dtype=float)
    if s.shape[-1:] != (5,):
        raise ValueError(
            f"state must have shape (..., 5) in the order (ϑ, ϕ, ψ, x, y), got {s.shape}"
        )
    return tuple(s[..., i] for i in range(5))


def montana_matrix(state: ArrayLike, R: float) -> NDArray[np.float64]:
    """The matrix A(x) of (4)-(5), ``ẋ = A(x) ω``, shape (..., 5, 3).

    Rows: ϑ̇ = −(sin ψ ωx + cos ψ ωy)/cos ϕ, ϕ̇ = −cos ψ ωx + sin ψ ωy,
    ψ̇ = −tan ϕ (sin ψ ωx + cos ψ ωy) − ωz, ẋ = R ωy, ẏ = −R ωx.
    """
    _, phi, psi, _, _ = _split(state)
    sps, cps = np.sin(psi), np.cos(psi)
    cph, tph = np.cos(phi), np.tan(phi)
    z = np.zeros_like(psi)
    rows = [
        [-sps / cph, -cps / cph, z],
        [-cps, sps, z],
        [-sps * tph, -cps * tph, z - 1.0],
        [z, z + R, z],
        [z - R, z, z],
    ]
    return np.stack([np.stack(r, -1) for r in rows], -2)


def angular_velocity(rot: ArrayLike, qdot: ArrayLike, params: RobotParams) -> NDArray[np.float64]:
    """Angular velocity of the shell from the momentum integral (6).

    .. math:: ω = −J_r J^{-1} (\\dot q_1 n_1 + \\dot q_2 n_2) = −c\\,\\mathrm{diag}(1, 1, k)
              (\\dot q_1 n_1 + \\dot q_2 n_2)

    using ``J = diag(Jxx, Jxx, Jzz)`` about the contact point, ``c = Jr/Jxx`` and ``k = Jxx/Jzz``.

    Parameters
    ----------
    rot : array_like, shape (..., 3, 3)
        Orientation ``[n1 | n2 | n3]``.
    qdot : array_like, shape (..., 2)
        Rotor pair speeds relative to the shell [rad/s].
    """
    rot = np.asarray(rot, dtype=float)
    qdot = np.asarray(qdot, dtype=float)
    h = qdot[..., 0, None] * rot[..., :, 0] + qdot[..., 1, None] * rot[..., :, 1]
    return -params.c * h * np.array([1.0, 1.0, params.k])


def rotor_momentum_residual(rot: ArrayLike, omega: ArrayLike, params: RobotParams) -> NDArray:
    """Dynamic realisability residual ``n3 · J ω / Jxx`` (Section II): zero on every feasible motion."""
    rot = np.asarray(rot, dtype=float)
    jw = np.asarray(omega, dtype=float) * np.array([1.0, 1.0, 1.0 / params.k if params.k else 0.0])
    return np.einsum("...i,...i->...", rot[..., :, 2], jw)


def control_matrix_H(state: ArrayLike, params: RobotParams) -> NDArray[np.float64]:
    """``H(x) = −Jr A(x) J⁻¹ [n1 | n2]`` of (7)-(8), shape (..., 5, 2): ``ẋ = H(x) q̇``.

    Columns (derived, see tests): h1 = c (sin ϑ tan ϕ, cos ϑ, sin ϑ (sin²ϕ + k cos²ϕ)/cos ϕ,
    −R n1y, R n1x), h2 = c (1, 0, (1 − k) sin ϕ, −R n2y, R n2x).
    """
    th, ph, ps, _, _ = _split(state)
    k, c, R = params.k, params.c, params.R
    rot = orientation_matrix(th, ph, ps)
    n1, n2 = rot[..., :, 0], rot[..., :, 1]
    st, ct, sp, cp = np.sin(th), np.cos(th), np.sin(ph), np.cos(ph)
    h1 = np.stack(
        [st * sp / cp, ct, st * (sp * sp + k * cp * cp) / cp, -R * n1[..., 1], R * n1[..., 0]], -1
    )
    one = np.ones_like(th)
    h2 = np.stack([one, 0 * one, (1 - k) * sp, -R * n2[..., 1], R * n2[..., 0]], -1)
    return c * np.stack([h1, h2], -1)


def rotor_speeds_from_inputs(state: ArrayLike, u: ArrayLike, c: float) -> NDArray[np.float64]:
    """Input transform (11): rotor pair speeds ``q̇`` that give ``ϑ̇ = u1``, ``ϕ̇ = u2``.

    .. math:: \\dot q_1 = \\frac{\\sec ϑ}{c} u_2, \\qquad
              \\dot q_2 = \\frac{1}{c} (u_1 − \\tan ϑ \\tan ϕ\\, u_2)

    Singular on the line ϑ = ±π/2, where ϕ̇ cannot be produced.
    """
    th, ph = np.asarray(state, dtype=float)[..., 0], np.asarray(state, dtype=float)[..., 1]
    u = np.asarray(u, dtype=float)
    q1 = u[..., 1] / (c * np.cos(th))
    q2 = (u[..., 0] - np.tan(th) * np.tan(ph) * u[..., 1]) / c
    return np.stack([q1, q2], -1)


def inputs_from_rotor_speeds(state: ArrayLike, qdot: ArrayLike, c: float) -> NDArray[np.float64]:
    """Inverse of (11): ``u = (ϑ̇, ϕ̇)`` produced by rotor speeds ``q̇`` (first two rows of H)."""
    s = np.asarray(state, dtype=float)
    th, ph = s[..., 0], s[..., 1]
    q = np.asarray(qdot, dtype=float)
    u1 = c * (np.sin(th) * np.tan(ph) * q[..., 0] + q[..., 1])
    u2 = c * np.cos(th) * q[..., 0]
    return np.stack([u1, u2], -1)


def control_fields_G(state: ArrayLike, params: RobotParams) -> NDArray[np.float64]:
    """The fields g1, g2 of the triangular system (12)-(13), shape (..., 5, 2).

    g1 = (1, 0, (1 − k) sin ϕ, −R cos ϕ cos ψ, R cos ϕ sin ψ),
    g2 = (0, 1, k sec ϕ tan ϑ, R sin ψ, R cos ψ).
    """
    th, ph, ps, _, _ = _split(state)
    k, R = params.k, params.R
    one = np.ones_like(th)
    sps, cps, cph = np.sin(ps), np.cos(ps), np.cos(ph)
    g1 = np.stack([one, 0 * one, (1 - k) * np.sin(ph), -R * cph * cps, R * cph * sps], -1)
    g2 = np.stack([0 * one, one, k * np.tan(th) / cph, R * sps, R * cps], -1)
    return np.stack([g1, g2], -1)


def state_derivative(state: ArrayLike, u: ArrayLike, params: RobotParams) -> NDArray[np.float64]:
    """Right-hand side of (12): ``ẋ = g1(x) u1 + g2(x) u2``, shape (..., 5)."""
    return np.einsum("...ij,...j->...i", control_fields_G(state, params), np.asarray(u, float))


def pose_derivative(
    rot: ArrayLike, qdot: ArrayLike, params: RobotParams
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Chart-free form of the reduced model: ``Ṙ = Ω(ω) R`` and centre velocity ``R(ωy, −ωx)``.

    Regular everywhere (also on the singular line and at ϕ = ±π/2), so it is the reference for
    integrating rotor-speed commands through any orientation.

    Returns
    -------
    rot_dot : ndarray, shape (..., 3, 3)
    xy_dot : ndarray, shape (..., 2)
    """
    rot = np.asarray(rot, dtype=float)
    w = angular_velocity(rot, qdot, params)
    wx, wy, wz = w[..., 0], w[..., 1], w[..., 2]
    z = np.zeros_like(wx)
    skew = np.stack(
        [np.stack([z, -wz, wy], -1), np.stack([wz, z, -wx], -1), np.stack([-wy, wx, z], -1)], -2
    )
    return skew @ rot, params.R * np.stack([wy, -wx], -1)
