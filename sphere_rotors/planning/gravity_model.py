"""The reduced model with a displaced centre of mass: the pose and the angular momentum about the
contact point, a state-space model with drift (issue 34).

With the centre of mass at the centre, the momentum about the contact point P is conserved and
zero from rest, which is the paper's momentum integral (6): ``ω = −c D h``, ``D = diag(1, 1, k)``,
``h = q̇1 n1 + q̇2 n2`` (:func:`~sphere_rotors.planning.model.angular_velocity`). With the centre
of mass at ``d`` (shell frame), ``r = R_s d`` in world axes (``R_s = [n1 | n2 | n3]``, eqs.
(1)-(3)), the momentum is a state of its own. Rolling puts every point's velocity at
``ω × ρ`` (ρ from P), so with ``a = R e3`` the centre seen from P,

.. math:: L = I_P(R_s)\\, ω + J_r h, \\qquad
          I_P = \\frac{J_r}{c} D^{-1} + m \\left(2 (a · r) I − a r^T − r a^T\\right),

``J_r / c = J_{xx}`` and ``J_{xx}/k = J_{zz}`` (eqs. (9)-(10): the composite inertia about the
centre is isotropic, ``J_zz``, and the parallel-axis term of the centre's height is ``m R²``
horizontally); the second term is the parallel-axis change by the offset (exact, for an inertia
about the centre that the offset leaves isotropic, as :mod:`~sphere_rotors.simulation.mass_offset`
builds it). With ``L = 0`` and ``d = 0`` it is ``ω = −c D h``, the existing model. P moves with
the centre, ``v_P = v_C = R ω × e3``, so about it

.. math:: \\dot L = m g\\, e_3 × r − m\\, v_P × v_G, \\qquad v_G = v_C + ω × r,

the gravity torque (:func:`~sphere_rotors.planning.gravity.gravity_torque`, ``(R_s d) × (−m g
e3)``) and the moving reference point's term (the contact force passes through P, the shell
rolls). With the pose equations ``Ṙ_s = [ω]× R_s``, ``ṗ = R (ω_y, −ω_x)`` this is the model
(:meth:`GravityModel.derivative`); it assumes rolling without slip on a point contact at the
distance R and no torsional or rolling friction (MuJoCo's ``condim = 3``), nothing else.

Sizes on the shipped robot (m = 7 kg, R = 1 m, J_xx = 9.06, J_zz = 2.06 kg m²) for ``|d| ≤
0.005 R``: the offset's term of ``I_P`` is ``2 m R r_z`` on the horizontal diagonal (0.8 % of
J_xx) and ``−m R r_h`` coupling the vertical with the horizontal (0.035 kg m², 1.7 % of J_zz);
the moving-point term is up to ``R |ω|²/g`` times the torque (0.7-1.4 on the measured motions,
|ω| ≤ 3.7 rad/s). Driven by MuJoCo's rotor speeds over 4 s, leaving out either costs 3e-3 to
3e-2 rad of pose (docs/guide/gravity.md); both are kept (``offset_inertia`` and
``moving_contact`` switch them off to measure that).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicHermiteSpline

from .gravity import G, _offset
from .params import ParameterError, RobotParams, check_positive

_E3 = np.array([0.0, 0.0, 1.0])


def _skew(w: NDArray[np.float64]) -> NDArray[np.float64]:
    z = np.zeros_like(w[..., 0])
    return np.stack([np.stack([z, -w[..., 2], w[..., 1]], -1),
                     np.stack([w[..., 2], z, -w[..., 0]], -1),
                     np.stack([-w[..., 1], w[..., 0], z], -1)], -2)  # fmt: skip


@dataclass(frozen=True)
class GravityModel:
    """The reduced model with a centre-of-mass offset (module docstring).

    Attributes
    ----------
    params : RobotParams
        R, k, c and the rotor pair's inertia Jr (required: the momentum has physical units);
        the mass is ``params.M`` or, when not given, ``J_xx (1 − 1/k) / R²`` (eq. (9)).
    offset : tuple of 3 float
        The centre of mass from the sphere's centre, shell frame [m] (``[robot] com_offset``).
    g : float
        Gravity [m/s²].
    moving_contact : bool
        Keep the moving contact point's term ``−m v_P × v_G`` of ``L̇``.
    offset_inertia : bool
        Keep the offset's parallel-axis term of ``I_P``.
    """

    params: RobotParams
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    g: float = G
    moving_contact: bool = True
    offset_inertia: bool = True

    def __post_init__(self) -> None:
        d = _offset(self.offset)
        if self.params.Jr is None:
            raise ParameterError("the gravity model needs the rotor pair's inertia Jr (params.Jr)")
        if float(np.linalg.norm(d)) >= self.params.R:
            raise ParameterError(f"com_offset: |d| = {np.linalg.norm(d):g} m is not inside the "
                                 f"shell (R = {self.params.R:g} m)")  # fmt: skip
        check_positive("g", self.g)
        object.__setattr__(self, "offset", tuple(float(v) for v in d))

    @property
    def Jxx(self) -> float:
        """``Jr / c``, the inertia about a horizontal axis through the contact point [kg m²]."""
        return float(self.params.Jr) / self.params.c

    @property
    def mass(self) -> float:
        """m [kg]: ``params.M``, or ``J_xx (1 − 1/k) / R²`` (``J_xx − J_zz = m R²``)."""
        p = self.params
        return float(p.M) if p.M is not None else self.Jxx * (1.0 - 1.0 / p.k) / p.R**2

    def arm(self, rot: ArrayLike) -> NDArray[np.float64]:
        """``r = R_s d``: the centre of mass from the centre, world axes, shape (..., 3)."""
        return np.asarray(rot, dtype=float) @ np.asarray(self.offset)

    def inertia(self, rot: ArrayLike) -> NDArray[np.float64]:
        """``I_P(R_s)``, the locked robot's inertia about the contact point, world axes, (..., 3, 3)."""
        r = self.arm(rot)
        base = self.Jxx * np.diag([1.0, 1.0, 1.0 / self.params.k])
        if not self.offset_inertia:
            return np.broadcast_to(base, (*r.shape[:-1], 3, 3)).copy()
        a = self.params.R * _E3
        ar = (r @ a)[..., None, None]
        outer = a[:, None] * r[..., None, :] + r[..., :, None] * a[None, :]
        return base + self.mass * (2.0 * ar * np.eye(3) - outer)

    def rotor_momentum(self, rot: ArrayLike, qdot: ArrayLike) -> NDArray[np.float64]:
        """``Jr h = Jr (q̇1 n1 + q̇2 n2)``, world axes, shape (..., 3)."""
        rot, q = np.asarray(rot, dtype=float), np.asarray(qdot, dtype=float)
        h = q[..., 0, None] * rot[..., :, 0] + q[..., 1, None] * rot[..., :, 1]
        return float(self.params.Jr) * h

    def momentum(self, rot: ArrayLike, omega: ArrayLike, qdot: ArrayLike) -> NDArray[np.float64]:
        """``L = I_P ω + Jr h`` about the contact point, world axes [kg m²/s]."""
        iw = np.einsum("...ij,...j->...i", self.inertia(rot), np.asarray(omega, dtype=float))
        return iw + self.rotor_momentum(rot, qdot)

    def angular_velocity(self, rot: ArrayLike, L: ArrayLike, qdot: ArrayLike) -> NDArray:
        """``ω = I_P⁻¹ (L − Jr h)``, world axes; ``−c D h`` at ``L = 0`` without an offset."""
        rhs = np.asarray(L, dtype=float) - self.rotor_momentum(rot, qdot)
        return np.linalg.solve(self.inertia(rot), rhs[..., None])[..., 0]

    def torque(self, rot: ArrayLike) -> NDArray[np.float64]:
        """The gravity torque about the contact point ``m g e3 × r`` (= ``(R_s d) × (−m g e3)``)."""
        return self.mass * self.g * np.cross(_E3, self.arm(rot))

    def derivative(self, rot: ArrayLike, L: ArrayLike, qdot: ArrayLike) -> tuple[NDArray, ...]:
        """``(Ṙ_s, ṗ, L̇)``: shapes (..., 3, 3), (..., 2), (..., 3) (module docstring)."""
        rot = np.asarray(rot, dtype=float)
        w, lin, ldot = self.rates(rot, L, qdot)
        return _skew(w) @ rot, lin, ldot

    def rates(self, rot: NDArray[np.float64], L: ArrayLike, qdot: ArrayLike) -> tuple[NDArray, ...]:
        """``(ω, ṗ, L̇)``: the shell's angular velocity, the centre's and the momentum's rates."""
        w = self.angular_velocity(rot, L, qdot)
        R = self.params.R
        lin = R * np.stack([w[..., 1], -w[..., 0]], -1)
        return w, lin, self.momentum_rate(rot, w)

    def momentum_rate(
        self, rot: ArrayLike, omega: ArrayLike, contact_velocity: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """``L̇ = m g e3 × r − m v_P × v_G`` (``v_G = v_P + ω × r``) at the poses ``rot`` and shell
        rates ``omega`` (world axes), shape (..., 3); ``v_P`` is the rolling ``R ω × e3`` or
        ``contact_velocity`` (..., 3), e.g. MuJoCo's (check (d) of a run on an unbalanced plant,
        :func:`~sphere_rotors.simulation.measures.realisability_series`)."""
        rot, w = np.asarray(rot, dtype=float), np.asarray(omega, dtype=float)
        ldot = self.torque(rot)
        if self.moving_contact:
            vp = (self.params.R * np.cross(w, _E3) if contact_velocity is None
                  else np.asarray(contact_velocity, dtype=float))  # fmt: skip
            # v_P × v_G = v_P × (ω × r): the v_P × v_P part is zero.
            ldot = ldot - self.mass * np.cross(vp, np.cross(w, self.arm(rot)))
        return ldot


def error_dynamics(
    model: GravityModel, rot: ArrayLike, L: ArrayLike, qdot: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``A`` (N, 8, 8) and ``B`` (N, 8, 2) of ``ė = A e + B δq`` about the poses ``rot`` (N, 3, 3)
    with momenta ``L`` (N, 3) and rotor speeds ``qdot`` (N, 2): the error ``e = (η, δp, δL)``,
    ``R_s = exp([η]×) R_p`` (η a world rotation vector, as in
    :func:`~sphere_rotors.planning.feedback.error_dynamics`, which this is at d = 0, L = 0 in its
    first five rows and columns). To first order ``δh = −[h]× η + N δq``, ``δr = −[r]× η``,
    ``δω = I_P⁻¹ (δL − Jr δh − δI_P ω)`` and

    .. math:: \\dot η = δω + ω × η, \\qquad \\dot{δp} = R S δω, \\qquad
              \\dot{δL} = m g\\, e_3 × δr − m (δv_P × (ω × r) + v_P × (δω × r + ω × δr)),

    ``S = ((0, 1, 0), (−1, 0, 0))``; the columns are that linear map applied to the basis of
    (η, δL, δq) (δp's are zero: nothing depends on where the centre is)."""
    rot = np.asarray(rot, dtype=float)
    L, q = np.asarray(L, dtype=float), np.asarray(qdot, dtype=float)
    n = rot.shape[0]
    inertia = model.inertia(rot)
    w = model.angular_velocity(rot, L, q)
    h = q[:, 0, None] * rot[:, :, 0] + q[:, 1, None] * rot[:, :, 1]
    r = model.arm(rot)
    m, R, jr = model.mass, model.params.R, float(model.params.Jr)
    a_vec = R * _E3

    def tangent(eta: NDArray, dl: NDArray, dq: NDArray) -> NDArray:
        dh = np.cross(eta, h) + dq[:, 0, None] * rot[:, :, 0] + dq[:, 1, None] * rot[:, :, 1]
        dr = np.cross(eta, r)
        rhs = dl - jr * dh
        if model.offset_inertia:
            di_w = m * (2.0 * (dr @ a_vec)[:, None] * w - a_vec * (dr * w).sum(-1, keepdims=True)
                        - dr * (w @ a_vec)[:, None])  # fmt: skip
            rhs = rhs - di_w
        dw = np.linalg.solve(inertia, rhs[..., None])[..., 0]
        deta = dw + np.cross(w, eta)
        dp = R * np.stack([dw[:, 1], -dw[:, 0]], -1)
        dldot = m * model.g * np.cross(_E3, dr)
        if model.moving_contact:
            vp, dvp = R * np.cross(w, _E3), R * np.cross(dw, _E3)
            dldot = dldot - m * (np.cross(dvp, np.cross(w, r))
                                 + np.cross(vp, np.cross(dw, r) + np.cross(w, dr)))  # fmt: skip
        return np.concatenate([deta, dp, dldot], axis=-1)

    a_mat, b_mat = np.zeros((n, 8, 8)), np.zeros((n, 8, 2))
    zero3, zero2 = np.zeros((n, 3)), np.zeros((n, 2))
    for j in range(3):
        unit = np.zeros((n, 3))
        unit[:, j] = 1.0
        a_mat[:, :, j] = tangent(unit, zero3, zero2)
        a_mat[:, :, 5 + j] = tangent(zero3, unit, zero2)
    for j in range(2):
        unit = np.zeros((n, 2))
        unit[:, j] = 1.0
        b_mat[:, :, j] = tangent(zero3, zero3, unit)
    return a_mat, b_mat


def measured_speeds(t: ArrayLike, angle: ArrayLike, speed: ArrayLike) -> Callable[[float], NDArray]:
    """The rotor speeds between samples: the derivative of the cubic Hermite curve through the
    sampled angles and speeds (N, 2) (its increments are the measured ones, as in
    :func:`~sphere_rotors.planning.reduced_rollout.integrate_reduced`)."""
    spline = CubicHermiteSpline(np.asarray(t, float), np.asarray(angle, float),
                                np.asarray(speed, float), axis=0)  # fmt: skip
    return spline.derivative()


def rollout(
    model: GravityModel,
    qdot: Callable[[float], ArrayLike],
    t: ArrayLike,
    quat0: ArrayLike,
    xy0: ArrayLike,
    L0: ArrayLike = (0.0, 0.0, 0.0),
    *,
    rtol: float = 1e-10,
    atol: float = 1e-12,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Integrate the model (scipy's ``solve_ivp``, DOP853) driven by the rotor speeds ``qdot(t)``
    from the pose ``(quat0 (w, x, y, z), xy0)`` and momentum ``L0``, sampled at ``t`` (N,).

    The attitude is integrated as a quaternion, ``q̇ = ½ (0, ω) ⊗ q``, with ω taken from the
    normalised q (chart-free: regular through ϕ = ±π/2 and the singular line).

    Returns
    -------
    quats : (N, 4), xy : (N, 2), L : (N, 3)
    """
    times = np.asarray(t, dtype=float)
    q0 = np.asarray(quat0, dtype=float)
    y0 = np.concatenate([q0 / np.linalg.norm(q0), np.asarray(xy0, float), np.asarray(L0, float)])
    rates = _flat_rates(model)

    def rhs(s: float, y: NDArray[np.float64]) -> list[float]:
        q1, q2 = (float(v) for v in qdot(s))
        return rates(*y.tolist(), q1, q2)

    sol = solve_ivp(rhs, (times[0], times[-1]), y0, method="DOP853", t_eval=times,
                    rtol=rtol, atol=atol)  # fmt: skip
    if not sol.success:
        raise RuntimeError(f"the gravity model's integration failed: {sol.message}")
    y = sol.y.T
    quats = y[:, :4] / np.linalg.norm(y[:, :4], axis=1, keepdims=True)
    return quats, y[:, 4:6], y[:, 6:]


def rollout_sampled(
    model: GravityModel,
    t: ArrayLike,
    angle: ArrayLike,
    speed: ArrayLike,
    quat0: ArrayLike,
    xy0: ArrayLike,
    L0: ArrayLike = (0.0, 0.0, 0.0),
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Integrate the model over sampled rotor angles and speeds (N, 2) at the times ``t`` (N,),
    strictly increasing, by classical Runge-Kutta, one step per sample interval: within it the
    rotor angles are the cubic Hermite curve through the samples (the speeds of
    :func:`measured_speeds`: the sampled ones at the ends, ``1.5 Δq / h − (q̇_a + q̇_b) / 4`` at
    the midpoint), as the driftless check does
    (:func:`~sphere_rotors.planning.reduced_rollout.integrate_reduced`). Four rates per sample,
    against about sixteen for :func:`rollout` at rtol 1e-12 (6-10× the time), which it matches to
    7e-12 on a smooth rotor history sampled at 0.5 ms (tested); at d = 0 and L = 0 it is
    ``integrate_reduced`` to rounding.

    Returns
    -------
    quats : (N, 4), xy : (N, 2), L : (N, 3)
    """
    times = np.asarray(t, dtype=float)
    h_all = np.diff(times)
    if not np.all(h_all > 0):
        raise ValueError("the gravity model's rollout needs strictly increasing sample times")
    q_all, v_all = np.asarray(angle, dtype=float), np.asarray(speed, dtype=float)
    mid = 1.5 * np.diff(q_all, axis=0) / h_all[:, None] - 0.25 * (v_all[:-1] + v_all[1:])
    q0 = np.asarray(quat0, dtype=float)
    y = [*(q0 / np.linalg.norm(q0)).tolist(), *np.asarray(xy0, float).tolist(),
         *np.asarray(L0, float).tolist()]  # fmt: skip
    out = np.empty((times.size, 9))
    out[0] = y
    rates = _flat_rates(model)
    for i, (h, (a1, a2), (m1, m2), (b1, b2)) in enumerate(
        zip(h_all.tolist(), v_all[:-1].tolist(), mid.tolist(), v_all[1:].tolist(), strict=True)
    ):
        y = rk4_step(rates, y, h, (a1, a2), (m1, m2), (b1, b2))
        out[i + 1] = y
    return out[:, :4], out[:, 4:6], out[:, 6:]


def rk4_step(rates: Callable[..., list], y: list, h: float, start: tuple, mid: tuple,
             end: tuple) -> list:  # fmt: skip
    """One classical Runge-Kutta step of :func:`_flat_rates`' ``rates`` from ``y`` (9 plain
    floats, or 9 arrays for a batch) over ``h``, the rotor speeds at the step's start, midpoint
    and end given; the quaternion renormalised."""
    hh = 0.5 * h
    k1 = rates(*y, *start)
    k2 = rates(*[u + hh * k for u, k in zip(y, k1, strict=True)], *mid)
    k3 = rates(*[u + hh * k for u, k in zip(y, k2, strict=True)], *mid)
    k4 = rates(*[u + h * k for u, k in zip(y, k3, strict=True)], *end)
    h6 = h / 6.0
    y = [u + h6 * (p + 2.0 * q + 2.0 * r + s)
         for u, p, q, r, s in zip(y, k1, k2, k3, k4, strict=True)]  # fmt: skip
    nq = (y[0] * y[0] + y[1] * y[1] + y[2] * y[2] + y[3] * y[3]) ** 0.5
    return [y[0] / nq, y[1] / nq, y[2] / nq, y[3] / nq, *y[4:]]


def _flat_rates(model: GravityModel) -> Callable[..., list[float]]:
    """:meth:`GravityModel.rates` and the quaternion's rate for one sample, in plain floats (the
    integration takes thousands of these; the arrays' overhead is 10× the arithmetic). ``I_P``
    has the structure ``[[A, 0, −b_x], [0, A, −b_y], [−b_x, −b_y, C]]`` (``A = J_xx + 2 m R
    r_z``, ``b = m R r``, ``C = J_zz``; the offset's term leaves ``C`` alone), so ``ω`` is solved
    in closed form; tested against the array form."""
    p = model.params
    jxx, jzz, jr, big_r, m, g = model.Jxx, model.Jxx / p.k, float(p.Jr), p.R, model.mass, model.g
    dx, dy, dz = model.offset
    inertia, moving = model.offset_inertia, model.moving_contact

    def rates(w: float, x: float, y: float, z: float, px: float, py: float, lx: float,
              ly: float, lz: float, q1: float, q2: float) -> list[float]:  # fmt: skip
        del px, py
        nq = (w * w + x * x + y * y + z * z) ** 0.5
        w, x, y, z = w / nq, x / nq, y / nq, z / nq
        r00, r01, r02 = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
        r10, r11, r12 = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
        r20, r21, r22 = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
        rx, ry, rz = (r00 * dx + r01 * dy + r02 * dz, r10 * dx + r11 * dy + r12 * dz,
                      r20 * dx + r21 * dy + r22 * dz)  # fmt: skip
        ux = lx - jr * (q1 * r00 + q2 * r01)
        uy = ly - jr * (q1 * r10 + q2 * r11)
        uz = lz - jr * (q1 * r20 + q2 * r21)
        if inertia:
            a, bx, by = jxx + 2 * m * big_r * rz, m * big_r * rx, m * big_r * ry
            wz = (uz + (bx * ux + by * uy) / a) / (jzz - (bx * bx + by * by) / a)
            wx, wy = (ux + bx * wz) / a, (uy + by * wz) / a
        else:
            wx, wy, wz = ux / jxx, uy / jxx, uz / jzz
        tx, ty = -m * g * ry, m * g * rx
        tz = 0.0
        if moving:  # − m v_P × (ω × r), v_P = R (ω_y, −ω_x, 0)
            vx, vy = big_r * wy, -big_r * wx
            cx, cy, cz = wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx
            tx -= m * vy * cz
            ty += m * vx * cz
            tz -= m * (vx * cy - vy * cx)
        return [0.5 * (-wx * x - wy * y - wz * z), 0.5 * (wx * w + wy * z - wz * y),
                0.5 * (-wx * z + wy * w + wz * x), 0.5 * (wx * y - wy * x + wz * w),
                big_r * wy, -big_r * wx, tx, ty, tz]  # fmt: skip

    return rates
