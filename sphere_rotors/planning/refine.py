r"""Optimal refinement of a plan: a Ritz (Fourier sine) parametrisation of the inputs, solved by SLSQP.

The contact angles are written in a bounded chart, (ϑ, ϕ) = m (sin z1, sin z2) with m the
singular-line margin ``max_theta``, and z is parametrised on normalised time τ = t/T ∈ [0, 1] by

.. math:: \dot z_i(τ) = \sum_{j=1}^{M} b_{ij} \sin(jπτ), \qquad i = 1, 2,

(after Fernandes, Gurvits and Li's Ritz approach to nonholonomic motion planning), so that
u_i = m cos z_i ż_i. The sine basis vanishes at both ends, so the inputs and the rotor speeds (11)
start and end at zero, and |ϑ|, |ϕ| ≤ m hold for *every* coefficient vector: the margin needs no
constraints (a grid of linear ones cost SLSQP 6 ms per iteration and still leaked between its
points). ψ and (x, y) are one and two quadratures of explicit functions of z: the whole problem
(objective, terminal state, Jacobians) is evaluated on one Chebyshev grid with analytic gradients
and handed to scipy's SLSQP (a well-kept SQP solver) with

- the objective: rotor effort ∫|q̇|² dτ (q̇ from (11)), or for ``rolling_distance`` the kinetic energy
  ∫|(ẋ, ẏ)|² dτ of the contact point on the plane (its minimisers are the shortest contact paths
  traversed at even pace, by Cauchy-Schwarz; the length itself is not differentiable at rest), or
  for ``peak_rotor_speed`` the peak of |q̇_i| at the nodes in epigraph form;
- equality constraints: the final state equals the goal (on the branch of ϑ, ψ modulo 2π that the
  steering plan reached).

The landscape has many local optima. The optimiser starts from a least-squares fit of the steering
plan's path (with M modes it cannot carry the steering plan's tens of circles, so it is not
feasible) and fixed-seed perturbations of it on a coarse basis, then takes the best distinct coarse
optima through 8 and 12 modes; the best feasible local optimum wins. A Newton polish on the exact
integrator (:func:`~sphere_rotors.planning.quadrature.integrate_triangular`) then puts the final state on
the goal, and the plan's states *are* that integrator's solution of the original model. The result
is kept only if it beats the steering plan.

The system is driftless: running the same path in time T scales the inputs and rotor speeds by 1/T,
the effort ∫|q̇|²dt by 1/T (effort × T is invariant) and leaves the path alone. The problem is
therefore solved once on τ ∈ [0, 1] and stretched to the requested duration; the minimum duration
under a rotor speed limit L is ``peak(τ) / L`` (the peak of max |q̇_i| over τ ∈ [0, 1]), for the
path that minimises the chosen objective, or, with the objective ``peak_rotor_speed``, for the path
that minimises the peak itself (the minimum-time path in the basis, started from the effort
optimum).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field, replace
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize

from .model import rotor_speeds_from_inputs
from .params import RobotParams
from .plan import Plan, Segment
from .quadrature import ChebyshevPath, QuadratureError, integrate_triangular, unit_integration
from .quality import PlanQuality, plan_quality
from .refine_options import RefineOptions
from .results import Ended, Figure, figures_dict
from .state import in_radii
from .status import Status


def _score(q: PlanQuality, objective: str) -> float:
    """The pace-invariant measure an objective improves (peak × duration for the peak)."""
    if objective == "peak_rotor_speed":
        return q.peak_rotor_speed * q.duration
    return q.rolling_distance if objective == "rolling_distance" else q.rotor_effort


#: Final state residual after the Newton polish on the exact integrator (state units).
POLISH_TOL = 1e-12
#: Grid on τ of the peak rotor speed.
CHECK_GRID = 4097
#: SLSQP iteration cap of a coarse run (a run still wandering after this is rarely the best).
COARSE_ITERATIONS = 120
MARGIN_SAFETY = 1e-9


@dataclass(frozen=True)
class RefinedPiece:
    """The refined motion on [0, duration]: the Ritz inputs and their exact state path.

    Attributes
    ----------
    coef : ndarray, shape (2, M)
        Coefficients b_ij of ż_i(τ) = Σ_j b_ij sin(jπτ), τ = t/duration.
    z0 : ndarray, shape (2,)
        z_i(0) = asin(x_i(0)/m): the start in the bounded chart (ϑ, ϕ) = m sin z.
    bound : float
        m, the bound of the chart (the singular-line margin).
    path : ChebyshevPath
        The original model (12) integrated exactly under these inputs.
    """

    kind: str
    coef: NDArray[np.float64] = field(repr=False)
    z0: NDArray[np.float64] = field(repr=False)
    bound: float
    path: ChebyshevPath = field(repr=False)

    @property
    def duration(self) -> float:
        return self.path.duration

    def inputs(self, t: ArrayLike) -> NDArray[np.float64]:
        """u = (ϑ̇, ϕ̇) = m cos z ż / T at local times t."""
        t = np.asarray(t, dtype=float)
        tau = np.clip(t / self.duration, 0.0, 1.0).reshape(-1)
        j = np.arange(1, self.coef.shape[1] + 1)
        B = (1.0 - np.cos(np.pi * np.outer(tau, j))) / (np.pi * j)
        D = np.sin(np.pi * np.outer(tau, j))
        u = self.bound * np.cos(self.z0 + B @ self.coef.T) * (D @ self.coef.T) / self.duration
        return u.reshape(*t.shape, 2)

    def state(self, t: ArrayLike) -> NDArray[np.float64]:
        return self.path(t)

    def rotor_speeds(self, t: ArrayLike, c: float) -> NDArray[np.float64]:
        """Rotor pair speeds from the input transform (11) on the exact states."""
        return rotor_speeds_from_inputs(self.state(t), self.inputs(t), c)


@dataclass(frozen=True)
class RefineResult(Ended):
    """Outcome of :func:`refine_plan`.

    ``plan`` is the refined plan when ``status`` is converged, else the plan given (unchanged).
    """

    plan: Plan = field(repr=False)
    quality: PlanQuality
    initial_quality: PlanQuality
    objective: str
    final_error: float
    seconds: float
    starts_tried: int
    iterations: int
    best_start: int = -1  # the guess that won: 0 is the fit of the steering plan

    FIGURES: ClassVar[tuple[Figure, ...]] = (
        Figure("status", help="converged: the refined plan is taken"),
        Figure("message", help="why, in a sentence"),
        Figure("objective", help="the measure minimised"),
        Figure("final_error", "rad, m", "largest error per coordinate of the refined end"),
        Figure("seconds", "s", "wall time of the refinement", clock=True),
        Figure("starts_tried", help="guesses tried"),
        Figure("iterations", "iterations", "solver iterations over all guesses"),
        Figure("best_start", help="the guess that won (0: the fit of the steering plan)"),
        Figure("initial_quality", help="the steering plan's quality measures"),
    )

    def to_dict(self) -> dict:
        """JSON-ready summary (:data:`FIGURES`)."""
        return figures_dict(self)


class _Ritz:
    """The discretised problem on τ ∈ [0, 1]: objective, terminal map and their derivatives."""

    def __init__(self, start, target, params: RobotParams, opts: RefineOptions) -> None:
        self.x0 = np.asarray(start, dtype=float)
        self.target = np.asarray(target, dtype=float)
        self.k, self.R, self.c = params.k, params.R, params.c
        self.M = opts.modes
        self.objective = opts.objective
        self.tau, self.S = unit_integration(opts.nodes)
        self.w = self.S[-1]
        j = np.arange(1, self.M + 1)
        self.D = np.sin(np.pi * np.outer(self.tau, j))  # u basis
        self.B = (1.0 - np.cos(np.pi * np.outer(self.tau, j))) / (np.pi * j)  # its integral
        # A hair inside the user's margin, for the rounding of the exact integrator.
        self.max_theta = opts.max_theta - MARGIN_SAFETY
        self.z0 = np.arcsin(self.x0[:2] / self.max_theta)
        # Scale of the objective for the solver (the effort is ~1/c² large).
        self.scale = self.c**2 if self.objective != "rolling_distance" else 1.0 / self.R**2
        self._cache_key: bytes | None = None

    # -- evaluation -------------------------------------------------------------------------
    def evaluate(self, a: NDArray[np.float64]) -> None:
        key = a.tobytes()
        if key == self._cache_key:
            return
        self._cache_key = key
        M, k, R, m = self.M, self.k, self.R, self.max_theta
        # Bounded chart: ϑ = m sin z1, ϕ = m sin z2 with z a cosine series whose derivative is
        # the sine series; |ϑ|, |ϕ| ≤ m hold for every coefficient vector.
        z1, z2 = self.z0[0] + self.B @ a[:M], self.z0[1] + self.B @ a[M:]
        zd1, zd2 = self.D @ a[:M], self.D @ a[M:]
        s1, c1, s2, c2 = np.sin(z1), np.cos(z1), np.sin(z2), np.cos(z2)
        th, ph = m * s1, m * s2
        u1, u2 = m * c1 * zd1, m * c2 * zd2
        # d(ϑ, u1)/d z1 = (m cos z1, −m sin z1 ż1) on B and (0, m cos z1) on D; same for ϕ.
        self.chain = (m * c1, -m * s1 * zd1, m * c2, -m * s2 * zd2)
        ct, tt = np.cos(th), np.tan(th)
        sp, cp, tp = np.sin(ph), np.cos(ph), np.tan(ph)
        sec_t, sec_p = 1.0 / ct, 1.0 / cp
        # ψ̇ = (1 − k) sin ϕ u1 + k tan ϑ sec ϕ u2 (12) and its partials.
        f = (1 - k) * sp * u1 + k * tt * sec_p * u2
        f_th = k * sec_t**2 * sec_p * u2
        f_ph = (1 - k) * cp * u1 + k * tt * sec_p * tp * u2
        ps = self.x0[2] + self.S @ f
        self.dps = self.S @ self._full(f_th, f_ph, (1 - k) * sp, k * tt * sec_p)
        sps, cps = np.sin(ps), np.cos(ps)
        gx = R * (-cp * cps * u1 + sps * u2)
        gy = R * (cp * sps * u1 + cps * u2)
        w = self.w
        self.final = np.array([th[-1], ph[-1], ps[-1], self.x0[3] + w @ gx, self.x0[4] + w @ gy])
        jac = np.zeros((5, 2 * M))
        jac[0, :M] = m * c1[-1] * self.B[-1]
        jac[1, M:] = m * c2[-1] * self.B[-1]
        jac[2] = self.dps[-1]
        jac[3] = (
            self._contract(w, 0.0, R * sp * cps * u1, -R * cp * cps, R * sps) + (w * gy) @ self.dps
        )
        jac[4] = (self._contract(w, 0.0, -R * sp * sps * u1, R * cp * sps, R * cps)
                  - (w * gx) @ self.dps)  # fmt: skip
        self.jac = jac
        self.th, self.ph, self.u1, self.u2 = th, ph, u1, u2
        self.sec_t, self.tt, self.tp, self.sec_p = sec_t, tt, tp, sec_p

    def residual(self, a: NDArray[np.float64]) -> NDArray[np.float64]:
        """Final state minus target (the equality constraints)."""
        self.evaluate(a)
        return self.final - self.target

    def _coef(self, h_th, h_ph, h_u1, h_u2) -> tuple[NDArray, ...]:
        """Node weights of B and D in d h / d a for a node function h(ϑ, ϕ, u1, u2)."""
        ct1, cu1, ct2, cu2 = self.chain
        return (h_th * ct1 + h_u1 * cu1, h_u1 * ct1, h_ph * ct2 + h_u2 * cu2, h_u2 * ct2)

    def _full(self, h_th, h_ph, h_u1, h_u2) -> NDArray[np.float64]:
        """d h / d a at the nodes, shape (N, 2M)."""
        b1, d1, b2, d2 = (np.reshape(v, (-1, 1)) for v in self._coef(h_th, h_ph, h_u1, h_u2))
        return np.hstack([b1 * self.B + d1 * self.D, b2 * self.B + d2 * self.D])

    def _contract(self, v, h_th, h_ph, h_u1, h_u2) -> NDArray[np.float64]:
        """v @ (d h / d a) without forming the (N, 2M) matrix: shape (2M,)."""
        b1, d1, b2, d2 = (v * x for x in self._coef(h_th, h_ph, h_u1, h_u2))
        return np.concatenate([b1 @ self.B + d1 @ self.D, b2 @ self.B + d2 @ self.D])

    def rotor_partials(self) -> tuple[NDArray, NDArray, tuple, tuple]:
        """q̇ (11) at the nodes and the partials of q̇1, q̇2 in (ϑ, ϕ, u1, u2)."""
        c, u1, u2 = self.c, self.u1, self.u2
        q1 = u2 * self.sec_t / c
        q2 = (u1 - self.tt * self.tp * u2) / c
        p1 = (u2 * self.sec_t * self.tt / c, 0.0, 0.0, self.sec_t / c)
        p2 = (-(self.sec_t**2) * self.tp * u2 / c, -self.tt * self.sec_p**2 * u2 / c, 1.0 / c,
              -self.tt * self.tp / c)  # fmt: skip
        return q1, q2, p1, p2

    def rotor(self) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """q̇ (11) at the nodes and d q̇ / d a (N, 2M)."""
        q1, q2, p1, p2 = self.rotor_partials()
        return q1, q2, self._full(*p1), self._full(*p2)

    def cost(self, a: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
        self.evaluate(a)
        w = self.w
        if self.objective == "rolling_distance":
            R2, cp2 = self.R**2, np.cos(self.ph) ** 2
            h = R2 * (cp2 * self.u1**2 + self.u2**2)
            grad = self._contract(w, 0.0, -R2 * np.sin(2 * self.ph) * self.u1**2,
                                  2 * R2 * cp2 * self.u1, 2 * R2 * self.u2)  # fmt: skip
        else:
            q1, q2, p1, p2 = self.rotor_partials()
            h = q1 * q1 + q2 * q2
            grad = self._contract(
                w, *(2 * q1 * x + 2 * q2 * y for x, y in zip(p1, p2, strict=True))
            )
        return float(w @ h) * self.scale, grad * self.scale

    def angles(self, a: NDArray[np.float64], tau: NDArray[np.float64]) -> NDArray[np.float64]:
        """(ϑ, ϕ) at the times ``tau``, shape (len(tau), 2)."""
        j = np.arange(1, self.M + 1)
        Bg = (1.0 - np.cos(np.pi * np.outer(tau, j))) / (np.pi * j)
        z = self.z0 + np.stack([Bg @ a[: self.M], Bg @ a[self.M :]], -1)
        return self.max_theta * np.sin(z)

    def inputs(self, a: NDArray[np.float64], tau: NDArray[np.float64]) -> NDArray[np.float64]:
        """u = (ϑ̇, ϕ̇) per unit τ at the times ``tau``, shape (len(tau), 2)."""
        j = np.arange(1, self.M + 1)
        Bg = (1.0 - np.cos(np.pi * np.outer(tau, j))) / (np.pi * j)
        Dg = np.sin(np.pi * np.outer(tau, j))
        z = self.z0 + np.stack([Bg @ a[: self.M], Bg @ a[self.M :]], -1)
        zd = np.stack([Dg @ a[: self.M], Dg @ a[self.M :]], -1)
        return self.max_theta * np.cos(z) * zd

    def peak_constraints(self, a: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
        """s − (±q̇_i) ≥ 0 at every node, for the epigraph form of the peak objective."""
        self.evaluate(a[:-1])
        q1, q2, dq1, dq2 = self.rotor()
        s = a[-1]
        val = np.concatenate([s - q1, s + q1, s - q2, s + q2]) * self.c
        one = np.ones((q1.shape[0], 1))
        jac = np.vstack([np.hstack([-dq1, one / self.c]), np.hstack([dq1, one / self.c]),
                         np.hstack([-dq2, one / self.c]), np.hstack([dq2, one / self.c])])  # fmt: skip
        return val, jac * self.c


def _fit_guess(plan: Plan, ritz: _Ritz) -> NDArray[np.float64]:
    """Least-squares fit of the plan's path in the bounded chart, z(τ) = asin(ϑ/m), on τ."""
    tau = np.linspace(0.0, 1.0, 801)
    x = plan.state(tau * plan.duration)
    j = np.arange(1, ritz.M + 1)
    Bg = (1.0 - np.cos(np.pi * np.outer(tau, j))) / (np.pi * j)
    z = np.arcsin(np.clip(x[:, :2] / ritz.max_theta, -1.0, 1.0))
    a, *_ = np.linalg.lstsq(Bg, z - ritz.z0, rcond=None)
    return np.concatenate([a[:, 0], a[:, 1]])


def _branch(goal: NDArray[np.float64], reached: NDArray[np.float64]) -> NDArray[np.float64]:
    """The goal with ϑ and ψ shifted by multiples of 2π to the branch the plan reached."""
    g = goal.copy()
    for j in (0, 2):
        g[j] += 2 * math.pi * round((reached[j] - g[j]) / (2 * math.pi))
    return g


def _solve(ritz: _Ritz, a0: NDArray[np.float64], opts: RefineOptions):
    """One SLSQP run from ``a0``; returns (a, success, iterations)."""
    cons = [
        {"type": "eq", "fun": lambda a: ritz.residual(a[: 2 * ritz.M]),
         "jac": lambda a: _pad(ritz.jac, a.shape[0])},
    ]  # fmt: skip
    if ritz.objective == "peak_rotor_speed":
        ritz.evaluate(a0)
        q1, q2, _, _ = ritz.rotor()
        x0 = np.concatenate([a0, [max(np.abs(q1).max(), np.abs(q2).max())]])
        cons.append({"type": "ineq", "fun": lambda a: ritz.peak_constraints(a)[0],
                     "jac": lambda a: ritz.peak_constraints(a)[1]})  # fmt: skip

        def fun(a):
            g = np.zeros_like(a)
            g[-1] = ritz.c
            return float(a[-1]) * ritz.c, g
    else:
        x0 = a0
        fun = ritz.cost
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = minimize(fun, x0, jac=True, method="SLSQP", constraints=cons,
                       options={"maxiter": opts.max_iterations, "ftol": 1e-10})  # fmt: skip
    return res.x[: 2 * ritz.M], int(res.nit)


def _pad(J: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    return J if J.shape[1] == n else np.hstack([J, np.zeros((J.shape[0], n - J.shape[1]))])


def _controls(ritz: _Ritz, a: NDArray[np.float64], T: float):
    """u(t) on [0, T] of the coefficients ``a`` (the path of τ = t/T run in time T)."""
    return lambda t: ritz.inputs(a, np.asarray(t, dtype=float) / T) / T


def _levels(m: int, M: int) -> list[int]:
    """Basis sizes from the coarse m to the full M, doubling (4, 8, 12 for m = 4, M = 12)."""
    out, level = [], m
    while level < M:
        level = min(2 * level, M)
        out.append(level)
    return out or [M]


def _pad_modes(a: NDArray[np.float64], m: int, M: int) -> NDArray[np.float64]:
    """Coefficients of an m-mode basis in the M-mode one (higher modes zero: the same motion)."""
    return np.concatenate([a[:m], np.zeros(M - m), a[m:], np.zeros(M - m)])


def _polish(ritz: _Ritz, a: NDArray[np.float64], params: RobotParams):
    """Newton steps (minimum norm) on the exact integrator's final state."""
    for _ in range(8):
        path = integrate_triangular(_controls(ritz, a, 1.0), ritz.x0, 1.0, params)
        r = path.end - ritz.target
        if np.abs(r).max() < POLISH_TOL:
            break
        ritz.evaluate(a)
        a = a - np.linalg.lstsq(ritz.jac, r, rcond=None)[0]
    return a


def _peak(ritz: _Ritz, a: NDArray[np.float64], params: RobotParams) -> float:
    """max |q̇_i| over τ ∈ [0, 1] for c = params.c (duration 1), on a fine grid."""
    tau = np.linspace(0.0, 1.0, CHECK_GRID)
    path = integrate_triangular(_controls(ritz, a, 1.0), ritz.x0, 1.0, params)
    q = rotor_speeds_from_inputs(path(tau), _controls(ritz, a, 1.0)(tau), params.c)
    return float(np.abs(q).max())


def refine_plan(plan: Plan, goal: ArrayLike, options: RefineOptions | None = None) -> RefineResult:
    """Refine a converged plan into a locally optimal one between the same states.

    Parameters
    ----------
    plan : Plan
        The steering plan (its start, its parameters, and its path as the warm start).
    goal : array_like, shape (5,)
        Goal (ϑ, ϕ, ψ, x, y); ϑ and ψ are matched on the branch (modulo 2π) the plan reached.
    options : RefineOptions, optional

    Returns
    -------
    RefineResult
        Always returned; on failure the status says why and ``plan`` is the plan given.
    """
    wall = time.perf_counter()
    opts = options or RefineOptions()
    params = plan.params
    start = np.asarray(plan.start, dtype=float)
    target = _branch(np.asarray(goal, dtype=float), np.asarray(plan.final_state))
    initial = plan_quality(plan)

    def fail(status: Status, message: str, starts: int = 0, its: int = 0) -> RefineResult:
        err = float(np.abs(np.asarray(plan.final_state) - target).max())
        return RefineResult(status, message, plan, initial, initial, opts.objective, err,
                            time.perf_counter() - wall, starts, its)  # fmt: skip

    for name, s in (("start", start), ("goal", target)):
        if max(abs(s[0]), abs(s[1])) >= opts.max_theta - MARGIN_SAFETY:
            return fail(Status.SINGULAR, f"the {name} is beyond the margin |ϑ|, |ϕ| ≤ "
                        f"{opts.max_theta:g}; kept the steering plan")  # fmt: skip
    # The peak objective (epigraph form, many constraints) starts from the effort optimum: the
    # multistart search runs on the effort, one local peak solve follows.
    peak = opts.objective == "peak_rotor_speed"
    search = replace(opts, objective="rotor_effort") if peak else opts
    coarse = _Ritz(start, target, params, replace(search, modes=opts.coarse_modes, nodes=32))
    fit = _fit_guess(plan, coarse)
    rng = np.random.default_rng(opts.seed)
    scale = max(np.abs(fit).max(), 1.0)
    guesses = [fit] + [fit + 0.5 * scale * rng.standard_normal(fit.shape)
                       for _ in range(opts.starts - 1)]  # fmt: skip
    # Stage 1: every guess on the coarse basis (few local optima, cheap iterations).
    found = []
    iterations = 0
    for index, g in enumerate(guesses):
        a, nit = _solve(coarse, g, replace(opts, max_iterations=COARSE_ITERATIONS))
        iterations += nit
        coarse.evaluate(a)
        infeas = float(np.abs(coarse.final - coarse.target).max())
        value = coarse.cost(a)[0]
        if not (np.isfinite(infeas) and np.isfinite(value) and np.all(np.isfinite(a))):
            continue
        found.append((infeas > 1e-6, value if infeas <= 1e-6 else infeas, index, a))
    found.sort(key=lambda z: (z[0], z[1]))
    # Stage 2: the best coarse optima, padded with zero higher modes (the same motion, so a
    # feasible point of the full basis too), on the full basis; the padded points stay candidates.
    ritz = _Ritz(start, target, params, search)
    best: tuple[float, NDArray[np.float64], int] | None = None
    m, M = opts.coarse_modes, opts.modes

    def consider(a: NDArray[np.float64], index: int) -> None:
        nonlocal best
        # A run stopped by the iteration cap near the constraint manifold: Newton back onto it.
        for _ in range(6):
            ritz.evaluate(a)
            r = ritz.final - ritz.target
            if not np.all(np.isfinite(r)) or np.abs(r).max() <= 1e-10 or np.abs(r).max() > 0.1:
                break
            a = a - np.linalg.lstsq(ritz.jac, r, rcond=None)[0]
        if not np.all(np.isfinite(a)) or not np.abs(ritz.final - ritz.target).max() <= 1e-6:
            return
        value = ritz.cost(a)[0] if ritz.objective != "peak_rotor_speed" else _peak(ritz, a, params)
        if np.isfinite(value) and (best is None or value < best[0]):
            best = (value, a, index)

    kept: list[float] = []
    for infeasible, value, index, ac in found:
        # The best distinct coarse optima (runs that ended in the same optimum are solved once).
        if len(kept) == opts.keep:
            break
        if not infeasible and any(abs(value - v) <= 1e-6 * abs(v) for v in kept):
            continue
        kept.append(value)
        a = ac
        for level in _levels(m, M):  # through intermediate bases: each run starts near its optimum
            sub = ritz if level == M else _Ritz(start, target, params, replace(search, modes=level))
            a = _pad_modes(a, len(a) // 2, level)
            a, nit = _solve(sub, a, opts)
            iterations += nit
        consider(_pad_modes(ac, m, M), index)
        consider(a, index)
    if best is None:
        return fail(Status.DIVERGED, "no start of the optimiser reached a feasible optimum; "
                    "kept the steering plan", len(guesses), iterations)  # fmt: skip
    if peak:
        a_effort, index = best[1], best[2]
        ritz = _Ritz(start, target, params, opts)
        best = None
        consider(a_effort, index)
        a, nit = _solve(ritz, a_effort, opts)
        iterations += nit
        consider(a, index)
        if best is None:
            return fail(Status.DIVERGED, "the peak solve lost the constraints; kept the steering "
                        "plan", len(guesses), iterations)  # fmt: skip
    try:
        a = _polish(ritz, best[1], params)
    except QuadratureError as e:
        return fail(Status.SINGULAR, f"refined path not integrable: {e}", len(guesses), iterations)

    # Duration: the steering plan's, the user's, or the minimum under the rotor speed limit.
    def build(T: float) -> Plan:
        path = integrate_triangular(_controls(ritz, a, T), start, T, params)
        piece = RefinedPiece(kind="refined", coef=np.stack([a[: ritz.M], a[ritz.M :]]),
                             z0=ritz.z0.copy(), bound=ritz.max_theta, path=path)  # fmt: skip
        return Plan(params=params, start=plan.start,
                    segments=(Segment(part="refined", iteration=0, t0=0.0, pieces=(piece,)),),
                    timing="linear")  # fmt: skip

    if opts.max_rotor_speed is not None:  # the peak scales as 1/T: measure it once at T = 1
        T = plan_quality(build(1.0)).peak_rotor_speed / opts.max_rotor_speed
    else:
        T = plan.duration if opts.duration is None else opts.duration
    refined = build(T)
    err = max(in_radii(np.abs(np.asarray(refined.final_state) - target), params.R))
    quality = plan_quality(refined)
    angles = max(quality.max_abs_theta, quality.max_abs_phi)
    if err > opts.tol:
        return fail(Status.DIVERGED, f"refined final error {err:.2e} above tol; kept the steering "
                    "plan", len(guesses), iterations)  # fmt: skip
    if angles > opts.max_theta:
        return fail(Status.SINGULAR, f"refined path reaches |ϑ| or |ϕ| = {angles:.4f} beyond the "
                    "margin; kept the steering plan", len(guesses), iterations)  # fmt: skip
    if _score(quality, opts.objective) >= _score(initial, opts.objective):
        return fail(Status.DIVERGED, f"refined plan no better than the steering plan for "
                    f"{opts.objective}; kept the steering plan", len(guesses), iterations)  # fmt: skip
    return RefineResult(
        status=Status.CONVERGED,
        message=f"refined for {opts.objective} ({len(guesses)} starts, {iterations} SLSQP "
        "iterations)",
        plan=refined, quality=quality, initial_quality=initial, objective=opts.objective,
        final_error=err, seconds=time.perf_counter() - wall, starts_tried=len(guesses),
        iterations=iterations, best_start=best[2],
    )  # fmt: skip
