"""The reduced model driven by measured rotor increments: the chart-free rolling of (4)-(8) with
the rotor angles as inputs, integrated on the rotation (quaternion) rather than in (ϑ, ϕ, ψ).

Pure mathematics (no MuJoCo): the checks of a MuJoCo run (:mod:`sphere_rotors.simulation.checks`,
measure (b)) integrate it over the rotor angles MuJoCo measured and compare with MuJoCo's shell.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .orientation import quaternion_product
from .params import RobotParams


def _qmul_rotvec(rx: float, ry: float, rz: float, q: tuple) -> tuple:
    """exp(rotation vector r) ⊗ q for a (w, x, y, z) quaternion q (world-frame rotation)."""
    a = math.sqrt(rx * rx + ry * ry + rz * rz)
    if a < 1e-12:
        cw, s = 1.0, 0.5
    else:
        cw, s = math.cos(0.5 * a), math.sin(0.5 * a) / a
    return quaternion_product((cw, s * rx, s * ry, s * rz), q)


def integrate_reduced(
    quat0: NDArray[np.float64],
    xy0: NDArray[np.float64],
    dq: NDArray[np.float64],
    params: RobotParams,
    *,
    speeds: NDArray[np.float64] | None = None,
    dt: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    r"""Integrate the chart-free reduced model over rotor angle increments ``dq`` (N, 2).

    Without ``speeds``: explicit midpoint on the increments (second order),

    .. math:: R_{n+1} = \exp(Ω(φ_n)) R_n, \quad φ_n = −c\,\mathrm{diag}(1, 1, k)
              (Δq_1 n_1 + Δq_2 n_2)|_{R_{n+1/2}}, \quad Δ(x, y) = R (φ_y, −φ_x)

    with ``R_{n+1/2} = exp(Ω(φ_n^0 / 2)) R_n``. Its error grows with the rotation per step cubed
    times the number of steps (1e-2 m over a 100 m run at 6 m/s in 1 ms steps).

    With the rotor ``speeds`` (N + 1, 2) at the samples and the step lengths ``dt`` (N,): the rotor
    angles within a step are the cubic Hermite curve through the samples' angles and speeds (so
    its increment is ``dq`` exactly), and the model is integrated by classical Runge-Kutta
    (fourth order: ~1e-9 over the same run).

    Returns quaternions (N + 1, 4) in (w, x, y, z) order and centre positions (N + 1, 2).
    """
    c, k, radius = params.c, params.k, params.R
    n = dq.shape[0]
    quats = np.empty((n + 1, 4))
    xy = np.empty((n + 1, 2))
    q = tuple(float(v) for v in quat0 / np.linalg.norm(quat0))
    x, y = float(xy0[0]), float(xy0[1])
    quats[0], xy[0] = q, (x, y)
    d1s, d2s = dq[:, 0].tolist(), dq[:, 1].tolist()
    steps_ok = dt is not None and bool(np.all(np.asarray(dt) > 0) and np.all(np.isfinite(dt)))
    if speeds is not None and dt is not None and steps_ok:  # (a reset clock: the midpoint rule)
        v1s, v2s = speeds[:, 0].tolist(), speeds[:, 1].tolist()
        hs = np.asarray(dt, dtype=float).tolist()
        for i in range(n):
            h = hs[i]
            a1, a2, b1, b2 = v1s[i], v2s[i], v1s[i + 1], v2s[i + 1]
            # Hermite cubic: q̇ at the midpoint from the increment and the end speeds.
            m1 = 1.5 * d1s[i] / h - 0.25 * (a1 + b1)
            m2 = 1.5 * d2s[i] / h - 0.25 * (a2 + b2)
            q, dx, dy = _rk4_step(q, h, (a1, a2), (m1, m2), (b1, b2), c, k)
            x += radius * dx
            y += radius * dy
            quats[i + 1] = q
            xy[i + 1, 0], xy[i + 1, 1] = x, y
        return quats, xy
    for i in range(n):
        d1, d2 = d1s[i], d2s[i]
        phx, phy, phz = _phi(q, d1, d2, c, k)
        qm = _qmul_rotvec(0.5 * phx, 0.5 * phy, 0.5 * phz, q)
        phx, phy, phz = _phi(qm, d1, d2, c, k)
        q = _qmul_rotvec(phx, phy, phz, q)
        nq = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        q = (q[0] / nq, q[1] / nq, q[2] / nq, q[3] / nq)
        x += radius * phy
        y -= radius * phx
        quats[i + 1] = q
        xy[i + 1, 0], xy[i + 1, 1] = x, y
    return quats, xy


def _rate(
    w: float, x: float, y: float, z: float, d1: float, d2: float, c: float, k: float
) -> tuple[float, float, float, float, float, float]:
    """Quaternion derivative ½ (0, ω) q and (ω_y, −ω_x) for rotor speeds ``(d1, d2)`` at
    ``q = (w, x, y, z)`` (ω from the normalised q: a Runge-Kutta stage is off the unit sphere by
    O(h²), and the rotation's formula must not turn that into an error of the same order).
    Flat floats in and out: the checks take four of these per MuJoCo step."""
    nq = math.sqrt(w * w + x * x + y * y + z * z)
    wx, wy, wz = _phi((w / nq, x / nq, y / nq, z / nq), d1, d2, c, k)
    return (
        0.5 * (-wx * x - wy * y - wz * z),
        0.5 * (wx * w + wy * z - wz * y),
        0.5 * (-wx * z + wy * w + wz * x),
        0.5 * (wx * y - wy * x + wz * w),
        wy,
        -wx,
    )


def _rk4_step(q: tuple, h: float, v0: tuple, vm: tuple, v1: tuple, c: float, k: float) -> tuple:
    """One classical Runge-Kutta step of the quaternion and the centre (per unit radius)."""
    w, x, y, z = q
    hh = 0.5 * h
    a0, a1, a2, a3, x1, y1 = _rate(w, x, y, z, v0[0], v0[1], c, k)
    b0, b1, b2, b3, x2, y2 = _rate(w + hh * a0, x + hh * a1, y + hh * a2, z + hh * a3,
                                   vm[0], vm[1], c, k)  # fmt: skip
    e0, e1, e2, e3, x3, y3 = _rate(w + hh * b0, x + hh * b1, y + hh * b2, z + hh * b3,
                                   vm[0], vm[1], c, k)  # fmt: skip
    f0, f1, f2, f3, x4, y4 = _rate(w + h * e0, x + h * e1, y + h * e2, z + h * e3,
                                   v1[0], v1[1], c, k)  # fmt: skip
    h6 = h / 6
    n0 = w + h6 * (a0 + 2 * b0 + 2 * e0 + f0)
    n1 = x + h6 * (a1 + 2 * b1 + 2 * e1 + f1)
    n2 = y + h6 * (a2 + 2 * b2 + 2 * e2 + f2)
    n3 = z + h6 * (a3 + 2 * b3 + 2 * e3 + f3)
    nq = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3)
    return ((n0 / nq, n1 / nq, n2 / nq, n3 / nq), h6 * (x1 + 2 * x2 + 2 * x3 + x4),
            h6 * (y1 + 2 * y2 + 2 * y3 + y4))  # fmt: skip


def _phi(q: tuple, d1: float, d2: float, c: float, k: float) -> tuple[float, float, float]:
    w, x, y, z = q
    # n1 and n2: first two columns of the rotation matrix of q.
    hx = d1 * (1 - 2 * (y * y + z * z)) + d2 * 2 * (x * y - w * z)
    hy = d1 * 2 * (x * y + w * z) + d2 * (1 - 2 * (x * x + z * z))
    hz = d1 * 2 * (x * z - w * y) + d2 * 2 * (y * z + w * x)
    return -c * hx, -c * hy, -c * k * hz


# ----------------------------------------------------------------------------------------------
# (d) angular momentum about the contact point from MuJoCo's bodies
