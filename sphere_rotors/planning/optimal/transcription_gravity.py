r"""The minimum-time problem with the momentum as a state: the transcription of
:mod:`~sphere_rotors.planning.optimal.transcription` for a centre-of-mass offset (issue 34).

With the centre of mass at ``d`` from the centre, the momentum about the contact point
``L`` is a state (:mod:`~sphere_rotors.planning.gravity_model`). The collocated state of the
driftless transcription (the cascade ``R = Rz(θ) Q``, the centre ``p/ρ``) gains
``ℓ = L / (J_r q̇max)``, 3 numbers per node and per midpoint. In these units the gravity
model's angular velocity is

.. math:: ω = \mathrm{rate}\; Ĩ^{-1} (ℓ − R b / q̇max), \qquad
          Ĩ = I_P / J_{xx} = \mathrm{diag}(1, 1, 1/k) + β (2 r̂_z I − e_3 r̂^T − r̂ e_3^T),

``r̂ = R_s d / R``, ``β = m R² / J_xx`` (at ``d = 0``, ``ℓ = 0``: ``−rate D h``, eq. (6)), and

.. math:: \dot ℓ = γ\, e_3 × r̂ − β\, \mathrm{rate}\, (w̃ × e_3) × (w̃ × r̂), \qquad
          w̃ = ω / \mathrm{rate}, \quad γ = m g R / (J_{xx}\, \mathrm{rate}),

the gravity torque and the moving contact's term ``−m v_P × v_G`` of
:meth:`~sphere_rotors.planning.gravity_model.GravityModel.rates`, scaled. The cascade keeps its
driftless rates and takes the rest, ``e = ω − ω_driftless``, as gravity.md describes: θ̇ gains
``e_z``, Q̇ the world-frame term ``½ (0, Rz(θ)ᵀ e_h) ⊗ Q``, ``ṗ/ρ = (ω_y, −ω_x)``. The friction
and torque limits take ``ω̇`` as the directional derivative of that ω along the state's rates
(the torque is still ``J_r (q̈_i + n_i · ω̇)``).

The motion is rest to rest between two states of the rest set: ``ℓ(0) = 0``, ``v(0) = 0`` and
``ℓ(T) = 0``, ``v(T) = 0`` at the goal (with the rotors stopped, ``L(T) = 0`` is rest there).
No cruise: a roll at constant rotor speeds is exact only without a torque, so the two phases
are collocated end to end (a driftless plan's cruise is split between them,
``gravity_plan._two_phases``). It is built only for an offset (the driftless NLP is not touched),
and seeded from the driftless minimum-time plan integrated on the gravity model
(:func:`seed_of_plan`).
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ...interrupts import solve_interruptibly
from ..orientation import matrix_from_quaternion
from .transcription import (
    IPOPT,
    MAX_ITERATIONS,
    N_BOUNDARY,
    N_ROBOT,
    _columns,
    _quat_product,
    ipopt_run,
)

#: Unknowns per node: Q (4), θ, the centre / ρ (2), ℓ (3), v (2).
NODE = 12
#: The collocated state: Q, θ, p/ρ, ℓ.
NX = NODE - 2
#: The robot's numbers: the driftless transcription's, then d / R (3), β and γ.
N_GRAVITY = N_ROBOT + 5


@dataclass(frozen=True)
class GravityScaling:
    """The offset's numbers in the problem's units (module docstring).

    Attributes
    ----------
    offset : (float, float, float)
        ``d / R``, shell frame.
    beta : float
        ``m R² / J_xx``.
    gamma : float
        ``m g R / (J_xx rate)`` [1/s].
    """

    offset: tuple[float, float, float]
    beta: float
    gamma: float

    def vector(self) -> NDArray[np.float64]:
        return np.array([*self.offset, self.beta, self.gamma])


@dataclass(frozen=True)
class GravitySolution:
    """One IPOPT run of the gravity transcription.

    Attributes
    ----------
    success : bool
    status : str
    iterations : int
    seconds : float
    speeds : (ndarray, ndarray)
        Scaled rotor speeds ``v`` at the knots of phase A and of phase B, shapes (N + 1, 2).
    durations : (float, float)
        T_A, T_B [s].
    end_momentum : float
        ``|ℓ(T)|`` of the solution (0 to IPOPT's tolerance).
    """

    success: bool
    status: str
    iterations: int
    seconds: float
    speeds: tuple[NDArray[np.float64], NDArray[np.float64]] = field(repr=False)
    durations: tuple[float, float]
    end_momentum: float


def _omega(ca, q, ell, v, P):
    """World ω [rad/s] and ``ℓ̇`` of the full orientation ``q``, ``ℓ`` and scaled speeds ``v``."""
    k, rate, beta, gamma = P[0], P[1], P[N_ROBOT + 3], P[N_ROBOT + 4]
    n1, n2 = _columns(ca, q)
    n3 = ca.cross(n1, n2)
    hv = v[0] * n1 + v[1] * n2
    r = P[N_ROBOT] * n1 + P[N_ROBOT + 1] * n2 + P[N_ROBOT + 2] * n3  # r̂ = R_s d / R
    e3 = ca.DM([0.0, 0.0, 1.0])
    inertia = ca.diag(ca.vertcat(1, 1, 1 / k)) + beta * (
        2 * r[2] * ca.DM.eye(3) - e3 @ r.T - r @ e3.T
    )
    wt = ca.solve(inertia, ell - hv)
    ldot = gamma * ca.cross(e3, r) - beta * rate * ca.cross(ca.cross(wt, e3), ca.cross(wt, r))
    return rate * wt, ldot, hv


@functools.lru_cache(maxsize=1)
def gravity_functions():
    """The model's pieces with the momentum, as CasADi functions of ``P`` (:data:`N_GRAVITY`).

    Returns
    -------
    G : Function (q, ℓ, v, a, h, P) -> the limits' ratios (friction, two torques, chart, turn)
    F : Function (Q, θ) -> the whole orientation ``qz(θ) Q``
    D : Function (x0, xm, x1, v0, a, h, P) -> (Hermite-Simpson defects (2 NX), v1)
    W : Function (q, ℓ, v, P) -> (ω, ℓ̇)
    """
    import casadi as ca

    P = ca.SX.sym("P", N_GRAVITY)
    k, rate, accel, fric, inv_tq, _, cos2, turn = (P[i] for i in range(N_ROBOT))
    q, ell, v, a, h = (ca.SX.sym(s, n) for s, n in (("q", 4), ("l", 3), ("v", 2), ("a", 2),
                                                     ("h", 1)))  # fmt: skip
    w, ldot, _ = _omega(ca, q, ell, v, P)
    qdot = 0.5 * _quat_product(ca, ca.vertcat(0, w), q)
    wd = ca.jtimes(w, ca.vertcat(q, ell, v), ca.vertcat(qdot, ldot, accel * a))
    n1, n2 = _columns(ca, q)
    limits = ca.vertcat(
        (wd[0] ** 2 + wd[1] ** 2) / fric**2,
        a[0] + inv_tq * ca.dot(n1, wd),
        a[1] + inv_tq * ca.dot(n2, wd),
        n2[2] ** 2 - cos2,
        ca.sumsqr(w) * h**2 - turn**2,
    )
    G = ca.Function("G", [q, ell, v, a, h, P], [limits])
    W = ca.Function("W", [q, ell, v, P], [w, ldot])
    Q, th = ca.SX.sym("Q", 4), ca.SX.sym("th")
    full = _quat_product(ca, ca.vertcat(ca.cos(th / 2), 0, 0, ca.sin(th / 2)), Q)
    F = ca.Function("F", [Q, th], [full])
    xs = ca.SX.sym("xs", NX)
    Qs, ths, ls = xs[:4], xs[4], xs[7:10]
    qf = _quat_product(ca, ca.vertcat(ca.cos(ths / 2), 0, 0, ca.sin(ths / 2)), Qs)
    wf, lf, hv = _omega(ca, qf, ls, v, P)
    e = wf + rate * ca.vertcat(hv[0], hv[1], k * hv[2])  # ω − ω_driftless
    ct, st = ca.cos(ths), ca.sin(ths)
    eb = ca.vertcat(0, ct * e[0] + st * e[1], -st * e[0] + ct * e[1], 0)  # Rz(θ)ᵀ e_h
    m1, m2 = _columns(ca, Qs)
    qv = v[0] * m1 + v[1] * m2
    f = ca.Function("f", [xs, v, P], [ca.vertcat(
        0.5 * _quat_product(ca, Qs, ca.vertcat(0, -rate * v[0], -rate * v[1], 0))
        + 0.5 * _quat_product(ca, eb, Qs),
        rate * (1 - k) * qv[2] + e[2], wf[1], -wf[0], lf)])  # fmt: skip
    x0, xm, x1 = ca.SX.sym("x0", NX), ca.SX.sym("xm", NX), ca.SX.sym("x1", NX)
    v0 = ca.SX.sym("v0", 2)
    vd = accel * a
    v1, vm = v0 + vd * h, v0 + 0.5 * vd * h
    f0, fm, f1 = f(x0, v0, P), f(xm, vm, P), f(x1, v1, P)
    D = ca.Function("D", [x0, xm, x1, v0, a, h, P],
                    [ca.vertcat(xm - 0.5 * (x0 + x1) - h / 8 * (f0 - f1),
                                x1 - x0 - h / 6 * (f0 + 4 * fm + f1)), v1])  # fmt: skip
    return G, F, D, W


@functools.lru_cache(maxsize=2)
def _built(n: int):
    """The NLP of two phases of ``n`` intervals joined end to end (no cruise), built once per
    size."""
    import casadi as ca

    G, F, D, _ = gravity_functions()
    M = 2 * n
    X = ca.MX.sym("X", NODE, M + 2)
    XM = ca.MX.sym("XM", NX, M)
    U = ca.MX.sym("U", 2, M)
    Z = ca.MX.sym("Z", 2)  # T_A, T_B
    S = ca.MX.sym("S", N_BOUNDARY)
    Pm = ca.MX.sym("Pm", N_GRAVITY)
    Wt = ca.MX.sym("W", M)
    left = list(range(n)) + list(range(n + 1, M + 1))
    right = [i + 1 for i in left]
    hvec = ca.horzcat(Z[0] * Wt[:n].T, Z[1] * Wt[n:].T)
    defects, vnext = D.map(M)(X[:NX, left], XM, X[:NX, right], X[NX:, left], U, hvec, Pm)
    qfull = F.map(M + 2)(X[:4, :], X[4, :])
    Gm = G.map(M)
    gl = Gm(qfull[:, left], X[7:10, left], X[NX:, left], U, hvec, Pm)
    gr = Gm(qfull[:, right], X[7:10, right], X[NX:, right], U, hvec, Pm)
    qg = S[6:10]
    err = _quat_product(ca, ca.vertcat(qg[0], -qg[1], -qg[2], -qg[3]), qfull[:, -1])
    equalities = [
        ca.vec(defects), ca.vec(X[NX:, right] - vnext),
        # the junction: phase B starts at θ = 0 on phase A's whole orientation
        X[:4, n + 1] - qfull[:, n], X[4, n + 1], X[5:, n + 1] - X[5:, n],
        X[:4, 0] - S[0:4], X[4, 0], X[5:7, 0] - S[4:6], X[7:, 0],
        X[7:, -1], err[1:], X[5:7, -1] - S[10:12],
    ]  # fmt: skip
    total = Z[0] + Z[1]
    inequalities = [total, ca.vec(gl), ca.vec(gr)]
    objective = total + Pm[5] * ca.sumsqr(U[:, 1:] - U[:, :-1])
    wvec = ca.vertcat(ca.vec(X), ca.vec(XM), ca.vec(U), Z)
    g = ca.vertcat(*equalities, *inequalities)
    opts: dict = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes", "expand": True,
                  "ipopt.max_iter": 2 * MAX_ITERATIONS,
                  **{f"ipopt.{key}": val for key, val in IPOPT.items()}}  # fmt: skip
    nlp: dict = {"x": wvec, "f": objective, "g": g, "p": ca.vertcat(S, Pm, Wt)}
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as transcription._built, reproducible
    solver = solve_interruptibly(ca.nlpsol, "fastest_gravity", "ipopt", nlp, opts)
    n_eq = sum(int(e.shape[0]) for e in equalities)
    return solver, n_eq, int(g.shape[0]), int(wvec.shape[0])


def solve_gravity(
    n: int,
    boundary: NDArray[np.float64],
    robot: NDArray[np.float64],
    seed: tuple[NDArray, NDArray, NDArray, NDArray],
    grid: NDArray[np.float64],
    *,
    time_cap: float,
    phase_min: float,
) -> GravitySolution:
    """Solve the gravity transcription from ``seed``.

    Parameters
    ----------
    n : int
        Intervals per phase.
    boundary : ndarray, shape (13,)
        As :func:`~sphere_rotors.planning.optimal.transcription.solve` (its turns unused).
    robot : ndarray, shape (N_GRAVITY,)
        ``Scaling.vector()`` then ``GravityScaling.vector()``.
    seed : (nodes (2n+2, NODE), midpoints (2n, NX), accel (2n, 2), z (2,))
        In the cascade's form (:func:`seed_of_plan`).
    grid : ndarray, shape (2n,)
        Interval lengths as fractions of their phase.
    time_cap, phase_min : float
        Bounds on the total time and on each phase's duration [s].
    """
    solver, n_eq, n_g, n_w = _built(int(n))
    M = 2 * n
    nodes, mids, acc, z = seed
    w0 = np.concatenate([nodes.ravel(), mids.ravel(), acc.ravel(), z])
    lbx, ubx = np.full(n_w, -np.inf), np.full(n_w, np.inf)
    nX = NODE * (M + 2)
    for j in (NX, NX + 1):
        lbx[j:nX:NODE], ubx[j:nX:NODE] = -1.0, 1.0
    lbx[-2:], ubx[-2:] = phase_min, time_cap
    w0 = np.clip(w0, lbx, ubx)
    lbg, ubg = np.zeros(n_g), np.zeros(n_g)
    lbg[n_eq], ubg[n_eq] = 0.0, time_cap
    run = ipopt_run(solver, w0, np.concatenate([boundary, robot, grid]), (lbx, ubx), (lbg, ubg),
                    n_eq + 1)  # fmt: skip
    w = run.w
    X = w[:nX].reshape(M + 2, NODE)
    return GravitySolution(
        success=run.success, status=run.status, iterations=run.iterations, seconds=run.seconds,
        speeds=(X[: n + 1, NX:], X[n + 1 :, NX:]), durations=(float(w[-2]), float(w[-1])),
        end_momentum=float(np.linalg.norm(X[-1, 7:10])),
    )  # fmt: skip


def cascade(t: NDArray, quats: NDArray, omega: NDArray, hz: NDArray, rate: float) -> NDArray:
    """(Q (N, 4), θ (N,)) of a phase's whole orientations ``quats`` at the times ``t``: θ is the
    integral (trapezoids) of ``θ̇ = ω_z + rate (R b / q̇max)_z`` from 0 (``hz``, the cascade's
    rate with the driftless part of ω_z taken out), and ``Q = qz(θ)⁻¹ q``."""
    rate_z = omega[:, 2] + rate * hz
    theta = np.concatenate([[0.0], np.cumsum(0.5 * np.diff(t) * (rate_z[1:] + rate_z[:-1]))])
    c, s = np.cos(theta / 2), np.sin(theta / 2)
    w, x, y, z = quats.T  # qz(−θ) ⊗ q
    Q = np.stack([c * w + s * z, c * x + s * y, c * y - s * x, c * z - s * w], -1)
    return np.concatenate([Q, theta[:, None]], axis=1)


def seed_of_plan(phases, rate: float, qmax: float, accel: float, jr: float):
    """The seed of :func:`solve_gravity` from the two phases' gravity-model integrations
    (``GravityPath`` pieces of the driftless speeds: their states, ``angular_velocity`` and
    knots): nodes at the knots, midpoints halfway, accelerations per interval, durations."""
    nodes, mids, acc, z = [], [], [], []
    for piece in phases:
        knots = piece.knots
        t = piece._t
        y = piece._y
        q = piece.rotor_speeds(t, piece.model.params.c) / qmax
        rot = matrix_from_quaternion(y[:, :4] / np.linalg.norm(y[:, :4], axis=1, keepdims=True))
        omega = piece.model.angular_velocity(rot, y[:, 6:], q * qmax)
        hz = q[:, 0] * rot[:, 2, 0] + q[:, 1] * rot[:, 2, 1]
        qt = cascade(t, y[:, :4], omega, hz, rate)
        state = np.concatenate([qt, y[:, 4:6], y[:, 6:] / (jr * qmax), q], axis=1)

        def at(times, state=state, t=t):
            return np.stack([np.interp(times, t, state[:, i]) for i in range(NODE)], -1)

        nodes.append(at(knots))
        mids.append(at(0.5 * (knots[1:] + knots[:-1]))[:, :NX])
        v = piece.speeds / qmax
        acc.append(np.diff(v, axis=0) / (np.diff(knots)[:, None] * accel))
        z.append(float(knots[-1]))
    return np.concatenate(nodes), np.concatenate(mids), np.concatenate(acc), np.array(z)


def gravity_scaling(model, rate: float) -> GravityScaling:
    """The offset's numbers of a ``GravityModel`` (both its terms kept) for the scaled rate
    ``c q̇max``."""
    R, jxx = model.params.R, model.Jxx
    beta = model.mass * R**2 / jxx
    offset = tuple(float(v) / R for v in model.offset)
    return GravityScaling(offset, beta, model.mass * model.g * R / (jxx * rate))
