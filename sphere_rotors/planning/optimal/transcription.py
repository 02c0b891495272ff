r"""The minimum-time problem, transcribed: Hermite-Simpson collocation on the chart-free model.

Unknowns, in scaled units: at every node the orientation as the cascade of
:mod:`~sphere_rotors.planning.optimal.rotor_path` (``R = Rz(θ) Q``: the quaternion Q and the
spin θ, which is 0 where each phase starts), the centre ``p/ρ`` and the rotor pair speeds
``v = q̇ / q̇max``; at every interval midpoint Q, θ and the centre; per interval the rotor
accelerations ``a = q̈ / A0`` (constant, so the speeds are linear in time and exactly those the
plan will command), ``A0 = torque limit / Jr``. Two phases of
``N`` intervals each, with durations ``T_A``, ``T_B``, meet at a *junction*; between them the
robot may *cruise*: a roll at the junction's constant rotor speeds by ``2πn + δ`` (``n`` whole
turns, a parameter; ``δ`` ∈ [−π, π] free), which is exact when the rotors' momentum is
horizontal there (a trivial manoeuvre, Appendix): the orientation turns by δ about the horizontal
roll axis and the centre moves ``ρ (2πn + δ)`` straight on. Whole turns leave the orientation
unchanged, so a long motion costs the same small problem as a short one.

Constraints: the model ``ẋ = f(x, v)`` by Hermite-Simpson defects; start at rest on the start
pose and end at rest on the goal (the quaternion's vector part relative to the goal's vanishes,
so either sign of the goal quaternion is accepted); at both ends of every interval the friction
cone ``R |ω̇_h| ≤ friction_margin μ g`` (as a disc inside TOP-RA's polygon), the rotor torques
``Jr |q̈_i + n_i · ω̇| ≤ force_margin · forcerange`` (every term MuJoCo applies) and the chart
margin ``|sin ϕ| ≤ cos(chart_margin)`` (the contact-coordinate chart, not the singular line:
ϑ = ±π/2 is crossed freely); ``|v_i| ≤ 1`` at the nodes (then everywhere). Objective:
``T_A + T_B + cruise time`` plus a small smoothing term on the accelerations.

The NLP is built once per process per size (CasADi, IPOPT with a quasi-Newton Hessian) with the
robot's numbers as parameters, and solved from a seed (:func:`interpolation_seed`).
"""

from __future__ import annotations

import functools
import math
import os
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ...interrupts import solve_interruptibly
from ..orientation import quaternion_product
from .rotor_path import qmul

#: Sizes of the parameter vectors (see :func:`_problem`).
N_BOUNDARY = 13
#: Unknowns per node: the cascade's quaternion Q (4) and spin θ, the centre / ρ (2), v (2).
NODE = 9
N_ROBOT = 8
#: The smoothing weight on Σ|Δa|² (scaled accelerations), relative to the time objective.
SMOOTHING = 1e-4
#: IPOPT iteration cap of one solve.
MAX_ITERATIONS = 250
#: IPOPT's settings. A quasi-Newton (L-BFGS) Hessian: the exact one is indefinite here, and its
#: inertia corrections refactorise the KKT matrix up to a dozen times an iteration (45 ms an
#: iteration on some guesses, against 5 typically). On the first guesses of 72 benchmark pairs
#: L-BFGS converged on 72 (exact: 67) in 33 s of IPOPT (exact: 57 s); the planned durations of
#: the 72 motions changed by a median of +0.1 % (from −20 % to +41 %: other local optima).
#: Two updates in its memory (IPOPT's default is 6; each costs extra solves an iteration): the
#: same first guesses converge on 73 of 73 in 23 s (6: 72 in 29 s), and the 72 motions are
#: planned in a median 0.35 s (6: 0.45 s), none over 2 s (6: one), with 1.5 % less planned
#: time in total.
IPOPT: dict = {"tol": 1e-6, "acceptable_tol": 1e-4, "constr_viol_tol": 1e-8,
               "hessian_approximation": "limited-memory", "limited_memory_max_history": 2}  # fmt: skip
#: IPOPT's settings added with ``early`` (:class:`~sphere_rotors.planning.motion_options.MotionOptions`
#: ``stall_stop``): stop as soon as three iterations in a row are acceptable (IPOPT's overall
#: error ≤ 1e-2, constraints met to 1e-4, which the end's polish absorbs) with the objective
#: changing by less than 1e-6 (relative) from one to the next. These criteria only decide where
#: the same iterates stop (the barrier, the line search, the quasi-Newton updates are
#: unchanged), so the solution is the same local optimum, less finely converged: they cut the
#: tail where L-BFGS drives the dual infeasibility from 1e-3 to 1e-6 in up to 60 iterations with
#: the time settled to 1e-6. On the 37 pairs of ``bench_motion.py --pairs 3`` (planned one guess
#: after another): IPOPT iterations 0.89× in total (195 → 132 on the slowest), the plans' durations
#: within −1e-6 and +3.2e-4 relative, every plan converged (``scripts/bench_cold_plans.py``).
#: Tighter (the constraints to 1e-8) stops almost nowhere earlier; looser (error 0.1, the
#: objective's change 1e-5, two iterations) takes 0.77× the iterations but lengthens three
#: plans by 1.1-1.5e-3. A guess whose tail never reaches ``tol`` within MAX_ITERATIONS (a failed
#: guess by default) may stop acceptable with it: then another guess's plan is taken (on two
#: 100 m pairs measured, 7 % and 0.2 % shorter; docs/guide/minimum-time.md).
EARLY: dict = {"acceptable_iter": 3, "acceptable_tol": 1e-2, "acceptable_obj_change_tol": 1e-6,
               "acceptable_constr_viol_tol": 1e-4}  # fmt: skip
_EPS = 1e-9


@dataclass(frozen=True)
class Scaling:
    """The robot's numbers in the problem's units (all positive), built by
    :func:`~sphere_rotors.planning.optimal.posing.scaling_of` from the bounds the time planner's
    limit classes give (:mod:`~sphere_rotors.planning.timing.limits`: q̇max, A0, the friction
    disc), so TOPP-RA and the NLP respect the same limits.

    Attributes
    ----------
    k : float
        Inertia ratio (9).
    rate : float
        ``c q̇max``: the shell's angular speed per unit scaled rotor speed [rad/s].
    accel : float
        ``A0 / q̇max``: scaled rotor speed gained per second at unit scaled acceleration [1/s].
    roll_accel : float
        Largest horizontal angular acceleration |ω̇_h| the friction cone allows,
        ``friction_margin μ g / R`` (times the disc factor) [rad/s²]
        (:meth:`~sphere_rotors.planning.timing.limits.FrictionCone.roll_accel`).
    inv_torque : float
        ``1 / A0`` [s²/rad], for ``n_i · ω̇`` in the torque ratio.
    chart_cos2 : float
        ``cos²(chart_margin)``: largest ``sin² ϕ``.
    turn : float
        Largest rotation of the shell over one interval [rad] (|ω| h): the collocation's accuracy.
    """

    k: float
    rate: float
    accel: float
    roll_accel: float
    inv_torque: float
    chart_cos2: float
    turn: float

    def vector(self) -> NDArray[np.float64]:
        return np.array([self.k, self.rate, self.accel, self.roll_accel, self.inv_torque,
                         SMOOTHING, self.chart_cos2, self.turn])  # fmt: skip


@dataclass(frozen=True)
class Solution:
    """One IPOPT run.

    Attributes
    ----------
    success : bool
        IPOPT reported a local optimum (``Solve_Succeeded`` or ``Solved_To_Acceptable_Level``).
    status : str
        IPOPT's return status.
    iterations : int
    seconds : float
        Wall time of the solve.
    nodes : ndarray, shape (2N + 2, 8)
        Node values (quaternion, p/ρ, v) of phase A (N + 1) then phase B (N + 1).
    accel : ndarray, shape (2N, 2)
        Scaled rotor accelerations per interval.
    durations : (float, float)
        T_A, T_B [s].
    delta : float
        The cruise's angle beyond its whole turns [rad].
    objective : float
        Total time including the cruise [s] (and the small smoothing term).
    """

    success: bool
    status: str
    iterations: int
    seconds: float
    nodes: NDArray[np.float64] = field(repr=False)
    accel: NDArray[np.float64] = field(repr=False)
    durations: tuple[float, float]
    delta: float
    objective: float


def _quat_product(ca, a, b):
    """``a ⊗ b`` of two CasADi 4-vectors
    (:func:`~sphere_rotors.planning.orientation.quaternion_product`)."""
    return ca.vertcat(*quaternion_product([a[i] for i in range(4)], [b[i] for i in range(4)]))


def _columns(ca, q):
    """n1, n2 (first two columns of the rotation matrix of q)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    n1 = ca.vertcat(1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y))
    n2 = ca.vertcat(2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x))
    return n1, n2


@functools.lru_cache(maxsize=1)
def model_functions():
    """The model's pieces as CasADi functions of the robot's numbers ``P`` (:meth:`Scaling.vector`),
    shared by every transcription (this one and the stage-wise re-plan,
    :mod:`~sphere_rotors.planning.optimal.replan`).

    Returns
    -------
    f_full : Function (q, v, P) -> centre velocity / ρ
    G : Function (q, v, a, h, P) -> the limits' ratios (friction, two torques, chart, turn)
    F : Function (Q, θ) -> the whole orientation ``qz(θ) Q``
    D : Function (x0, xm, x1, v0, a, h, P) -> (Hermite-Simpson defects (14), v1)
    """
    import casadi as ca

    P = ca.SX.sym("P", N_ROBOT)
    k, rate, accel, fric, inv_tq, _, cos2, turn = (P[i] for i in range(N_ROBOT))
    q, v, a, h = ca.SX.sym("q", 4), ca.SX.sym("v", 2), ca.SX.sym("a", 2), ca.SX.sym("h")
    n1, n2 = _columns(ca, q)
    hv = v[0] * n1 + v[1] * n2  # R b / q̇max
    w = -rate * ca.vertcat(hv[0], hv[1], k * hv[2])
    f_full = ca.Function("f_full", [q, v, P], [ca.vertcat(w[1], -w[0])])  # centre velocity / ρ
    vd = accel * a
    hd = vd[0] * n1 + vd[1] * n2 + v[0] * ca.cross(w, n1) + v[1] * ca.cross(w, n2)
    wd = -rate * ca.vertcat(hd[0], hd[1], k * hd[2])
    limits = ca.vertcat(
        (wd[0] ** 2 + wd[1] ** 2) / fric**2,
        a[0] + inv_tq * ca.dot(n1, wd),
        a[1] + inv_tq * ca.dot(n2, wd),
        n2[2] ** 2 - cos2,
        ca.sumsqr(w) * h**2 - turn**2,  # resolution: the shell turns by ≤ turn per interval
    )
    G = ca.Function("G", [q, v, a, h, P], [limits])
    # The collocated state is the cascade of rotor_path: R = Rz(θ) Q, Q̇ = Q [−rate v]×,
    # θ̇ = rate (1 − k) (Q v)_z, ṗ/ρ = J Rz(θ) (−rate (Q v)_h). Its rates do not depend on the
    # state through k (the direct form's ω does: at k = 10 a tilt of the momentum changes the
    # spin tenfold), so the same grid is far more accurate: Hermite-Simpson's local error at
    # |ω| h ≈ 1, k = 10, was 1e-2 in the quaternion (and the end's polish failed on it).
    Q, th = ca.SX.sym("Q", 4), ca.SX.sym("th")
    full = _quat_product(ca, ca.vertcat(ca.cos(th / 2), 0, 0, ca.sin(th / 2)), Q)
    F = ca.Function("F", [Q, th], [full])
    m1, m2 = _columns(ca, Q)
    qv = v[0] * m1 + v[1] * m2  # Q b / q̇max
    ct, st = ca.cos(th), ca.sin(th)
    u = ca.vertcat(ct * qv[0] - st * qv[1], st * qv[0] + ct * qv[1])  # Rz(θ) (Q b)_h
    xs = ca.vertcat(Q, th)
    f = ca.Function("f", [xs, v, P], [ca.vertcat(
        0.5 * _quat_product(ca, Q, ca.vertcat(0, -rate * v[0], -rate * v[1], 0)),
        rate * (1 - k) * qv[2], -rate * u[1], rate * u[0])])  # fmt: skip
    nx = NODE - 2  # the collocated state: Q, θ, p/ρ
    x0, xm, x1 = ca.SX.sym("x0", nx), ca.SX.sym("xm", nx), ca.SX.sym("x1", nx)
    v0 = ca.SX.sym("v0", 2)
    v1, vm = v0 + vd * h, v0 + 0.5 * vd * h
    f0, fm, f1 = f(x0[:5], v0, P), f(xm[:5], vm, P), f(x1[:5], v1, P)
    D = ca.Function("D", [x0, xm, x1, v0, a, h, P],
                    [ca.vertcat(xm - 0.5 * (x0 + x1) - h / 8 * (f0 - f1),
                                x1 - x0 - h / 6 * (f0 + 4 * fm + f1)), v1])  # fmt: skip
    return f_full, G, F, D


def _problem(n: int, early: bool = False):
    """The NLP of two phases of ``n`` intervals, built once (a few tenths of a second); ``early``
    adds :data:`EARLY` to IPOPT's settings. ``_problem(n)`` and ``_problem(n, False)`` are the
    same solver (its last solve's ``stats()`` are the caller's)."""
    return _built(int(n), bool(early))


@functools.lru_cache(maxsize=4)
def _built(n: int, early: bool):
    import casadi as ca

    f_full, G, F, D = model_functions()
    nx = NODE - 2  # the collocated state: Q, θ, p/ρ
    M = 2 * n
    X = ca.MX.sym("X", NODE, M + 2)  # Q (4), θ, p/ρ (2), v (2)
    XM = ca.MX.sym("XM", nx, M)
    U = ca.MX.sym("U", 2, M)
    Z = ca.MX.sym("Z", 3)  # T_A, T_B, δ
    S = ca.MX.sym("S", N_BOUNDARY)
    Pm = ca.MX.sym("Pm", N_ROBOT)
    W = ca.MX.sym("W", M)  # interval lengths as fractions of their phase (each phase sums to 1)
    left = list(range(n)) + list(range(n + 1, M + 1))
    right = [i + 1 for i in left]
    hvec = ca.horzcat(Z[0] * W[:n].T, Z[1] * W[n:].T)
    defects, vnext = D.map(M)(X[:nx, left], XM, X[:nx, right], X[nx:, left], U, hvec, Pm)
    Gm, Fm = G.map(M), F.map(M + 2)
    qfull = Fm(X[:4, :], X[4, :])  # the orientation at every node
    gl = Gm(qfull[:, left], X[nx:, left], U, hvec, Pm)
    gr = Gm(qfull[:, right], X[nx:, right], U, hvec, Pm)
    # The junction: node n of phase A, node n + 1 = start of phase B (each phase starts at θ = 0).
    qj, vj = qfull[:, n], X[nx:, n]
    w_j = f_full(qj, vj, Pm)  # (ω_y, −ω_x): centre velocity / ρ
    speed = ca.sqrt(ca.sumsqr(w_j) + _EPS**2)
    axis = ca.vertcat(-w_j[1], w_j[0], 0) / speed  # (ω_x, ω_y, 0) / |ω_h|
    angle = 2 * ca.pi * S[12] + Z[2]
    roll = ca.vertcat(ca.cos(Z[2] / 2), ca.sin(Z[2] / 2) * axis)
    n1j, n2j = _columns(ca, qj)
    hz = vj[0] * n1j[2] + vj[1] * n2j[2]
    cruise_time = angle / (Pm[1] * ca.sqrt(ca.sumsqr(vj) + _EPS**2))
    qg = S[6:10]
    err = _quat_product(ca, ca.vertcat(qg[0], -qg[1], -qg[2], -qg[3]), qfull[:, -1])
    equalities = [
        ca.vec(defects), ca.vec(X[nx:, right] - vnext),
        X[:4, n + 1] - _quat_product(ca, roll, qj), X[4, n + 1],
        X[5:7, n + 1] - X[5:7, n] - angle * w_j / speed, X[nx:, n + 1] - vj,
        X[:4, 0] - S[0:4], X[4, 0], X[5:7, 0] - S[4:6], X[nx:, 0], X[nx:, -1], err[1:],
        X[5:7, -1] - S[10:12],
    ]  # fmt: skip
    total = Z[0] + Z[1] + cruise_time
    inequalities = [
        hz,
        vj[0] ** 2 - Pm[6] * ca.sumsqr(vj),  # cruise: horizontal momentum, chart margin
        total,
        ca.vec(gl),
        ca.vec(gr),
    ]
    objective = total + Pm[5] * ca.sumsqr(U[:, 1:] - U[:, :-1])
    wvec = ca.vertcat(ca.vec(X), ca.vec(XM), ca.vec(U), Z)
    g = ca.vertcat(*equalities, *inequalities)
    opts: dict = {
        "ipopt.print_level": 0,
        "print_time": 0,
        "ipopt.sb": "yes",
        "expand": True,
        "ipopt.max_iter": MAX_ITERATIONS,
        **{f"ipopt.{k}": v for k, v in (IPOPT | EARLY if early else IPOPT).items()},
    }
    nlp: dict = {"x": wvec, "f": objective, "g": g, "p": ca.vertcat(S, Pm, W)}
    # IPOPT's MUMPS calls casadi's own OpenBLAS, which reads its thread count once, when this
    # loads it. Two threads sum in another order, and the closed loop amplifies the 1e-11
    # differences: one thread, as in a campaign's Dask worker, so that `play` of a case gives
    # its row. A user's own setting stands.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    # CasADi checks signals while it builds and solves, and swallows what the handler raises.
    solver = solve_interruptibly(ca.nlpsol, "fastest", "ipopt", nlp, opts)
    n_eq = sum(int(e.shape[0]) for e in equalities)
    return solver, n_eq, int(g.shape[0]), int(wvec.shape[0])


def _whole(nodes: NDArray[np.float64]) -> NDArray[np.float64]:
    """Nodes (Q, θ, p/ρ, v) as (q, p/ρ, v), with the orientation ``q = qz(θ) Q``."""
    h = 0.5 * nodes[:, 4]
    spin = np.stack([np.cos(h), np.zeros_like(h), np.zeros_like(h), np.sin(h)], axis=1)
    return np.concatenate([qmul(spin, nodes[:, :4]), nodes[:, 5:]], axis=1)


def solve(
    n: int,
    boundary: NDArray[np.float64],
    scaling: Scaling,
    seed: tuple[NDArray, NDArray, NDArray, NDArray],
    *,
    cruise: bool,
    time_cap: float,
    phase_cap: float,
    phase_min: float = 1e-3,
    grid: NDArray[np.float64] | None = None,
    early: bool = False,
) -> Solution:
    """Solve the transcribed problem from ``seed``.

    Parameters
    ----------
    n : int
        Intervals per phase.
    boundary : ndarray, shape (13,)
        Start quaternion and centre/ρ, goal quaternion and centre/ρ, whole cruise turns.
    scaling : Scaling
    seed : (nodes (2n+2, 8), midpoints (2n, 6), accel (2n, 2), z (3,))
    cruise : bool
        Whether the junction is a cruise (its constraints on, δ free) or a plain joint.
    time_cap : float
        Upper bound on the total time [s]: optima beyond it (long detours) are not wanted.
    phase_cap, phase_min : float
        Upper and lower bounds on each phase's duration [s].
    grid : ndarray, shape (2n,), optional
        Interval lengths as fractions of their phase (each half sums to 1); default uniform.
    early : bool
        Stop IPOPT once the objective stalls at an acceptable point (:data:`EARLY`).
    """
    solver, n_eq, n_g, n_w = _problem(n, early)
    M = 2 * n
    nodes, mids, acc, z = seed
    # The seed's orientations are the whole rotation: Q = q and θ = 0 (consistent at the phases'
    # starts, where θ is 0; elsewhere a guess, like the rest of the seed).
    nodes = np.insert(nodes, 4, 0.0, axis=1)
    mids = np.insert(mids, 4, 0.0, axis=1)
    w0 = np.concatenate([nodes.ravel(), mids.ravel(), acc.ravel(), z])
    lbx, ubx = np.full(n_w, -np.inf), np.full(n_w, np.inf)
    nX = NODE * (M + 2)
    for j in (NODE - 2, NODE - 1):
        lbx[j:nX:NODE], ubx[j:nX:NODE] = -1.0, 1.0
    lbx[-3:-1], ubx[-3:-1] = phase_min, phase_cap
    lbx[-1], ubx[-1] = (-math.pi, math.pi) if cruise else (0.0, 0.0)
    w0 = np.clip(w0, lbx, ubx)
    lbg, ubg = np.zeros(n_g), np.zeros(n_g)
    i = n_eq
    lbg[i : i + 2] = (0.0, -np.inf) if cruise else (-np.inf, -np.inf)
    ubg[i : i + 2] = (0.0, 0.0) if cruise else (np.inf, np.inf)
    lbg[i + 2], ubg[i + 2] = 0.0, time_cap
    weights = np.full(M, 1.0 / n) if grid is None else np.asarray(grid, dtype=float)
    run = ipopt_run(solver, w0, np.concatenate([boundary, scaling.vector(), weights]),
                    (lbx, ubx), (lbg, ubg), i + 3)  # fmt: skip
    w = run.w
    return Solution(
        success=run.success, status=run.status, iterations=run.iterations, seconds=run.seconds,
        nodes=_whole(w[:nX].reshape(M + 2, NODE)),
        accel=w[nX + (NODE - 2) * M : nX + NODE * M].reshape(M, 2),
        durations=(float(w[-3]), float(w[-2])), delta=float(w[-1]),
        objective=run.objective,
    )  # fmt: skip


@dataclass(frozen=True)
class IpoptRun:
    """One IPOPT solve's raw outcome (:func:`ipopt_run`)."""

    w: NDArray[np.float64] = field(repr=False)
    success: bool
    status: str
    iterations: int
    seconds: float
    objective: float


def ipopt_run(solver, w0: NDArray, p: NDArray, xbounds: tuple, gbounds: tuple,
              first_limit: int) -> IpoptRun:  # fmt: skip
    """``solver`` from ``w0`` with the parameters ``p``, the variables' and constraints' bounds,
    the rows from ``first_limit`` on being the limits of :func:`model_functions`' ``G`` (five
    per interval end) bounded as they are; success when IPOPT reports a (possibly acceptable)
    local optimum with finite unknowns."""
    lbg, ubg = gbounds
    count = (lbg.size - first_limit) // 5
    lbg[first_limit:] = np.tile([-np.inf, -1.0, -1.0, -np.inf, -np.inf], count)
    ubg[first_limit:] = np.tile([1.0, 1.0, 1.0, 0.0, 0.0], count)
    wall = time.perf_counter()
    out = solve_interruptibly(solver, x0=w0, p=p, lbx=xbounds[0], ubx=xbounds[1], lbg=lbg,
                              ubg=ubg)  # fmt: skip
    seconds = time.perf_counter() - wall
    stats = solver.stats()
    w = np.asarray(out["x"]).ravel()
    status = str(stats.get("return_status", "unknown"))
    ok = bool(stats.get("success", False)) or status == "Solved_To_Acceptable_Level"
    return IpoptRun(w, ok and bool(np.all(np.isfinite(w))), status,
                    int(stats.get("iter_count", 0)), seconds,
                    float(np.asarray(out["f"]).ravel()[0]))  # fmt: skip
