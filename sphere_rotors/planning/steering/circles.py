"""Circle controls of the steering and the exact integration of the original model under them.

A circle of inputs (33)-(34), (43)-(46) traces a circle in the (ϑ, ϕ) plane; applied to the
original model (12) it produces a piece of path, integrated exactly by the Chebyshev quadrature of
:mod:`sphere_rotors.planning.quadrature` with what is known in closed form along a circle.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..model import rotor_speeds_from_inputs
from ..params import RobotParams
from ..quadrature import (
    MIN_DEGREE,
    ChebyshevPath,
    chebyshev_matrices,
    integrate_triangular,
    next_degree,
    tail_limit,
    tail_verdict,
)

#: Largest degree of the precomputed-matrix path of :func:`integrate_circle`.
FAST_MAX_DEGREE = 256


@dataclass(frozen=True)
class Circle:
    """Inputs ``u(t) = r (cos(θ + σ ω t), sin(θ + σ ω t))`` on ``t ∈ [0, 2π/ω]``, (33)-(34), (43)-(46).

    In the (ϑ, ϕ) plane this traces a circle of radius r/ω through the start point,
    counter-clockwise for σ = +1.
    """

    r: float
    theta: float
    sigma: float
    omega: float

    @property
    def duration(self) -> float:
        return 2.0 * math.pi / self.omega

    def inputs(self, t: ArrayLike) -> NDArray[np.float64]:
        a = self.theta + self.sigma * self.omega * np.asarray(t, dtype=float)
        return self.r * np.stack([np.cos(a), np.sin(a)], -1)

    def angles(self, t: ArrayLike) -> NDArray[np.float64]:
        """Closed-form (ϑ − ϑ0, ϕ − ϕ0) along the circle, (35)-(36), (47)-(50)."""
        a = self.theta + self.sigma * self.omega * np.asarray(t, dtype=float)
        rho = self.r / (self.sigma * self.omega)
        return np.stack(
            [rho * (np.sin(a) - math.sin(self.theta)), rho * (math.cos(self.theta) - np.cos(a))], -1
        )

    @property
    def excursion(self) -> tuple[float, float]:
        """Largest |ϑ − ϑ0| and |ϕ − ϕ0| along the circle (the text's (39), (56) use r/ω for both)."""
        rho = abs(self.r / self.omega)
        return rho * (1 + abs(math.sin(self.theta))), rho * (1 + abs(math.cos(self.theta)))


@dataclass(frozen=True)
class CirclePiece:
    """One circle of inputs applied to the original model, with the exact path it produces."""

    kind: str  # "heading", "position_a" (43)-(44) or "position_b" (45)-(46)
    circle: Circle
    path: ChebyshevPath

    @property
    def duration(self) -> float:
        return self.circle.duration

    def state(self, t: ArrayLike) -> NDArray[np.float64]:
        return self.path(t)

    def inputs(self, t: ArrayLike) -> NDArray[np.float64]:
        return self.circle.inputs(t)

    def rotor_speeds(self, t: ArrayLike, c: float) -> NDArray[np.float64]:
        return rotor_speeds_from_inputs(self.path(t), self.circle.inputs(t), c)


@functools.lru_cache(maxsize=16)
def _circle_matrices(n: int) -> tuple[NDArray[np.float64], ...]:
    """The quadrature's matrices at degree ``n`` (:func:`~sphere_rotors.planning.quadrature.
    chebyshev_matrices`) as the circle integrators apply them: the nodes + 1, one stacked matrix
    giving the antiderivative's coefficients (rows 0 … n + 1) and, in its last six rows, the
    coefficients the stopping rule looks at (m = n − 2 … n, and m = n/2 − 3 … n/2 − 1, the tail a
    series of half the degree would have), and the evaluation at the nodes."""
    m = chebyshev_matrices(n)
    h = n // 2
    tails = m.coefficients[[n - 2, n - 1, n, h - 3, h - 2, h - 1]]
    return m.nodes + 1.0, np.ascontiguousarray(np.vstack([m.antiderivative, tails])), m.evaluation


def _integrate_circle(
    circle: Circle, x0: NDArray[np.float64], params: RobotParams, degree: int
) -> tuple[ChebyshevPath, int]:
    """:func:`integrate_circle` and the degree to start the next (similar) circle with: half
    the resolved degree when the half-degree tail already met the stopping rule."""
    k, R = params.k, params.R
    T = circle.duration
    half = 0.5 * T
    n = degree
    limit = tail_limit(x0, half)
    r, th0, w = circle.r, circle.theta, circle.sigma * circle.omega
    rho = r / w
    s0, c0 = math.sin(th0), math.cos(th0)
    while n <= FAST_MAX_DEGREE:
        xp1, PD, E = _circle_matrices(n)
        a = th0 + (w * half) * xp1
        ca, sa = np.cos(a), np.sin(a)
        ph = x0[1] + rho * (c0 - ca)  # (35)-(36): ϑ, ϕ along the circle in closed form
        cph = np.cos(ph)
        m1 = np.empty((n + 1, 3))
        m1[:, 0] = u1 = r * ca
        m1[:, 1] = u2 = r * sa
        m1[:, 2] = (1.0 - k) * np.sin(ph) * u1 + k * np.tan(x0[0] + rho * (sa - s0)) / cph * u2
        f1 = PD @ m1
        t1 = np.abs(f1[-6:])
        resolved = tail_verdict(float(t1[:3].max()), limit)
        if not resolved:
            if resolved is None:
                break
            n *= 2
            continue
        f1 = f1[:-6] * half
        ps = x0[2] + E @ f1[:, 2]
        sps, cps = np.sin(ps), np.cos(ps)
        m2 = np.empty((n + 1, 2))
        m2[:, 0] = R * (-cph * cps * u1 + sps * u2)
        m2[:, 1] = R * (cph * sps * u1 + cps * u2)
        f2 = PD @ m2
        t2 = np.abs(f2[-6:])
        resolved = tail_verdict(float(t2[:3].max()), limit)
        if not resolved:
            if resolved is None:
                break
            n *= 2
            continue
        coef = np.empty((5, n + 2))
        coef[:3] = f1.T
        coef[3:] = (f2[:-6] * half).T
        coef[:, 0] += x0  # T0 = 1: add the initial values
        nxt = next_degree(n, max(float(t1[3:].max()), float(t2[3:].max())), limit)
        return ChebyshevPath(duration=float(T), coef=coef), nxt
    path = integrate_triangular(circle.inputs, x0, T, params, degree=max(n, degree))
    return path, path.degree


def integrate_circle(
    circle: Circle, start: ArrayLike, params: RobotParams, *, degree: int = MIN_DEGREE
) -> ChebyshevPath:
    """Exact integration of the original model (12) under one circle of inputs.

    The same Chebyshev quadrature, series and stopping rule as
    :func:`~sphere_rotors.planning.quadrature.integrate_triangular` (same degree, agreement to rounding,
    tested), using what is known in closed form: along a circle ϑ and ϕ are (35)-(36)
    (:meth:`Circle.angles`), so the three integrands of the first stage, u1, u2 and ψ̇, are
    evaluated at the nodes at once, and the transforms are precomputed matrices (one product
    each instead of an FFT call: for the degrees of these circles, 32-256, call overhead and not
    arithmetic is the cost). Falls back to ``integrate_triangular`` above degree 256.
    """
    return _integrate_circle(circle, np.asarray(start, dtype=float), params, degree)[0]


def _integrate_eight(
    first: Circle, second: Circle, x0: NDArray[np.float64], params: RobotParams, degree: int
) -> tuple[ChebyshevPath, ChebyshevPath, int] | None:
    """Both circles of a figure eight at one degree, as :func:`_integrate_circle` does each.

    The second circle starts where the first ends. What couples them is only that start: ϑ, ϕ
    along each circle are closed form (the first circle closes to rounding, so the second's
    integrands use the same start angles), ψ̇ does not depend on ψ, and ẋ, ẏ do not depend on
    (x, y); so the two circles' integrands are evaluated together and each transform is one
    product for both. Returns None above :data:`FAST_MAX_DEGREE` (the caller then integrates
    the circles one by one).
    """
    k, R = params.k, params.R
    T = first.duration
    half = 0.5 * T
    n = degree
    limit = tail_limit(x0, half)
    th0 = np.array([[first.theta], [second.theta]])
    w = np.array([[first.sigma * first.omega], [second.sigma * second.omega]])
    r = np.array([[first.r], [second.r]])
    rho = r / w
    s0, c0 = np.sin(th0), np.cos(th0)
    while n <= FAST_MAX_DEGREE:
        xp1, PD, E = _circle_matrices(n)
        a = th0 + (w * half) * xp1  # (2, n + 1)
        ca, sa = np.cos(a), np.sin(a)
        ph = x0[1] + rho * (c0 - ca)
        cph = np.cos(ph)
        u1, u2 = r * ca, r * sa
        m1 = np.empty((n + 1, 6))
        m1[:, 0:2] = u1.T
        m1[:, 2:4] = u2.T
        m1[:, 4:6] = (
            (1.0 - k) * np.sin(ph) * u1 + k * np.tan(x0[0] + rho * (sa - s0)) / cph * u2
        ).T
        f1 = PD @ m1
        t1 = np.abs(f1[-6:])
        resolved = tail_verdict(float(t1[:3].max()), limit)
        if not resolved:
            if resolved is None:
                return None
            n *= 2
            continue
        f1 = f1[:-6] * half
        rel = E @ f1[:, 4:6]  # ψ − ψ(start of each circle) at the nodes
        psi_mid = x0[2] + float(f1[:, 4].sum())  # end of the first circle (T_m(1) = 1)
        ps = np.empty((2, n + 1))
        ps[0] = x0[2] + rel[:, 0]
        ps[1] = psi_mid + rel[:, 1]
        sps, cps = np.sin(ps), np.cos(ps)
        m2 = np.empty((n + 1, 4))
        m2[:, 0:2] = (R * (-cph * cps * u1 + sps * u2)).T
        m2[:, 2:4] = (R * (cph * sps * u1 + cps * u2)).T
        f2 = PD @ m2
        t2 = np.abs(f2[-6:])
        resolved = tail_verdict(float(t2[:3].max()), limit)
        if not resolved:
            if resolved is None:
                return None
            n *= 2
            continue
        f2 = f2[:-6] * half
        ca_ = np.empty((5, n + 2))
        ca_[0], ca_[1], ca_[2], ca_[3], ca_[4] = f1[:, 0], f1[:, 2], f1[:, 4], f2[:, 0], f2[:, 2]
        ca_[:, 0] += x0
        mid = ca_.sum(axis=1)  # the first circle's end, where the second starts
        cb = np.empty((5, n + 2))
        cb[0], cb[1], cb[2], cb[3], cb[4] = f1[:, 1], f1[:, 3], f1[:, 5], f2[:, 1], f2[:, 3]
        cb[:, 0] += mid
        nxt = next_degree(n, max(float(t1[3:].max()), float(t2[3:].max())), limit)
        pa = ChebyshevPath(duration=float(T), coef=ca_)
        pb = ChebyshevPath(duration=float(T), coef=cb)
        return pa, pb, nxt
    return None


def integrate_iteration(
    part: str,
    circles: tuple[Circle, ...],
    s: NDArray[np.float64],
    params: RobotParams,
    degree: int,
) -> tuple[tuple[CirclePiece, ...], NDArray[np.float64], int]:
    """Integrate the circles of one iteration (one heading circle, or the two circles of a
    figure eight) one after the other on the original model, exactly: the pieces, the end state
    and the degree to start the next iteration with."""
    if part == "position":
        both = _integrate_eight(circles[0], circles[1], s, params, degree)
        if both is not None:
            pa, pb, degree = both
            eight = (
                CirclePiece(kind="position_a", circle=circles[0], path=pa),
                CirclePiece(kind="position_b", circle=circles[1], path=pb),
            )
            return eight, pb.end, degree
    kinds = ["heading"] if part == "heading" else ["position_a", "position_b"]
    pieces: list[CirclePiece] = []
    x = s
    for kind, c in zip(kinds, circles, strict=True):
        # Circles shrink as the error does: start from the last resolved degree.
        path, degree = _integrate_circle(c, x, params, degree)
        pieces.append(CirclePiece(kind=kind, circle=c, path=path))
        x = path.end
    # ϑ, ϕ come back to their start values to ~1e-16 (closed circles); the end is kept as
    # integrated, not reset.
    return tuple(pieces), np.array(x, dtype=float), degree
