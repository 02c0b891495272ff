"""Exact integration of the triangular system (12)-(13) by Chebyshev quadrature.

Under the input transform (11) the original model is strictly triangular: ϑ and ϕ are integrals of
the inputs, ψ̇ depends only on (ϑ, ϕ), and ẋ, ẏ only on (ϕ, ψ). Its solution is therefore a chain
of three quadratures, computed here to near machine precision with Chebyshev series (spectral
accuracy for the smooth controls of the steering laws). This integrates the *original* model,
not an approximation of it; tests compare it with tight-tolerance Runge-Kutta integration.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import chebyshev as C
from numpy.typing import ArrayLike, NDArray
from scipy.fft import dct

from .params import RobotParams

#: Series are refined until their trailing coefficients fall below this (absolute, state units).
SERIES_TOL = 1e-15
MIN_DEGREE = 32
MAX_DEGREE = 4096


class QuadratureError(RuntimeError):
    """The controls are too rough (or the path too close to a singularity) to resolve."""


# ----------------------------------------------------------------------------------------------
# The adaptive stopping rule (every Chebyshev integration of the package uses it)


def tail_limit(x0: ArrayLike, half: float, tol: float = SERIES_TOL) -> float:
    """The largest trailing Chebyshev coefficient of an integrand on [−1, 1] that the stopping
    rule accepts: ``tol · max(1, |x0|) / half``, i.e. a tail of the integral (over a half-length
    ``half``) below ``tol`` relative to the size of the state ``x0``."""
    return tol * max(1.0, float(np.abs(np.asarray(x0, dtype=float)).max())) / half


def tail_verdict(tail: float, limit: float) -> bool | None:
    """The stopping rule: ``True`` when the largest of the trailing three coefficients is below
    ``limit`` (resolved), ``None`` when it is not finite (the series cannot resolve the controls:
    give up), ``False`` otherwise (double the degree)."""
    if tail < limit:
        return True
    return None if not math.isfinite(tail) else False


def next_degree(n: int, half_tail: float, limit: float) -> int:
    """The degree to start the next, similar, integration with: half the resolved degree ``n``
    when the tail a series of degree n/2 would have (``half_tail``) already met the rule."""
    return n // 2 if n > MIN_DEGREE and half_tail < limit else n


def _lobatto(n: int) -> NDArray[np.float64]:
    return np.cos(np.pi * np.arange(n + 1) / n)  # x_j in [-1, 1], descending


def _next_chebyshev(n: int) -> NDArray[np.float64]:
    """T_{n+1} at the Lobatto nodes of degree n."""
    return np.cos((n + 1) * np.pi * np.arange(n + 1) / n)


def _coefficients(values: NDArray[np.float64]) -> NDArray[np.float64]:
    """Chebyshev coefficients from values at the Lobatto nodes (last axis), via DCT-I."""
    n = values.shape[-1] - 1
    a = dct(values, type=1, axis=-1) / n
    a[..., 0] *= 0.5
    a[..., -1] *= 0.5
    return a


def _antiderivative(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Coefficients of the antiderivative in x (zero at x = −1) of a Chebyshev series (last axis).

    ∫T0 = T1, ∫T1 = T2/4, ∫Tm = T(m+1)/(2(m+1)) − T(m−1)/(2(m−1)); vectorised (numpy's chebint
    loops in Python over the coefficients).
    """
    n = a.shape[-1] - 1
    ap = np.concatenate([a, np.zeros((*a.shape[:-1], 2))], axis=-1)
    b = np.zeros((*a.shape[:-1], n + 2))
    m = np.arange(1, n + 2)
    b[..., 1:] = (ap[..., :-2] - ap[..., 2:]) / (2.0 * m)
    b[..., 1] = ap[..., 0] - 0.5 * ap[..., 2]
    sign = np.where(m % 2 == 0, 1.0, -1.0)
    b[..., 0] = -np.sum(b[..., 1:] * sign, axis=-1)
    return b


def _integral_values(a: NDArray[np.float64], cos_extra: NDArray[np.float64], half: float) -> tuple:
    """Antiderivative (zero at t = 0) of the series ``a`` in t, and its values at the nodes."""
    F = _antiderivative(a) * half
    n = a.shape[-1] - 1
    head = F[..., : n + 1].copy()
    head[..., 0] *= 2.0
    head[..., -1] *= 2.0
    vals = dct(head, type=1, axis=-1) / 2.0 + F[..., n + 1 : n + 2] * cos_extra
    return F, vals


@dataclass(frozen=True)
class ChebyshevMatrices:
    """The linear maps of the quadrature at degree ``n`` as matrices, for integrators that apply
    them to many integrands at once (a product each instead of an FFT call).

    Attributes
    ----------
    nodes : (n + 1,)
        Lobatto nodes x_j = cos(π j / n) on [−1, 1], descending.
    coefficients : (n + 1, n + 1)
        Values at the nodes → Chebyshev coefficients (``a = D v``).
    antiderivative : (n + 2, n + 1)
        Values → coefficients of the antiderivative in x that is zero at x = −1.
    evaluation : (n + 1, n + 2)
        ``T_m(x_j)``: coefficients up to degree n + 1 → values at the nodes.
    """

    nodes: NDArray[np.float64]
    coefficients: NDArray[np.float64]
    antiderivative: NDArray[np.float64]
    evaluation: NDArray[np.float64]

    @property
    def degree(self) -> int:
        return self.nodes.shape[0] - 1


@functools.lru_cache(maxsize=32)
def chebyshev_matrices(n: int) -> ChebyshevMatrices:
    """:class:`ChebyshevMatrices` of degree ``n``, built from the quadrature's own routines
    applied to the identity (so they agree with :func:`integrate_triangular` to rounding)."""
    D = _coefficients(np.eye(n + 1)).T
    P = _antiderivative(D.T).T
    E = np.cos(np.outer(np.arange(n + 1), np.arange(n + 2)) * np.pi / n)
    return ChebyshevMatrices(*map(_frozen, (_lobatto(n), D, P, E)))


@functools.lru_cache(maxsize=8)
def unit_integration(n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Lobatto nodes τ ∈ [0, 1] (ascending) and the matrix S with (S f)_i = ∫_0^{τ_i} f dτ."""
    m = chebyshev_matrices(n)
    # Row r: the integral of the r-th cardinal function at the nodes (descending order).
    _, vals = _integral_values(m.coefficients.T, _next_chebyshev(n), 0.5)
    return _frozen(0.5 * (m.nodes[::-1] + 1.0)), _frozen(vals[::-1, ::-1].T.copy())


def _frozen(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """``a`` made read-only: the cached matrices are shared by every caller."""
    a.setflags(write=False)
    return a


def clenshaw_at(x: float, series: list[list[float]]) -> list[float]:
    """Chebyshev series (coefficients in ascending degree, at least three) at one point.

    The operations of ``numpy.polynomial.chebyshev.chebval`` (Clenshaw's recurrence) in the same
    order on Python floats, so the values are the same to the last bit; at a single point numpy
    spends most of its time creating arrays, and this is 6-7× faster on the paper case's series
    (``scripts/bench_evaluation.py``; Runge-Kutta replays evaluate plans one time at a time).
    """
    x2 = 2 * x
    out = []
    for c in series:
        c0, c1 = c[-2], c[-1]
        for a in c[-3::-1]:
            c0, c1 = a - c1, c0 + c1 * x2
        out.append(c0 + c1 * x)
    return out


@dataclass(frozen=True)
class ChebyshevPath:
    """A state trajectory on ``t ∈ [0, duration]`` as Chebyshev series, one per coordinate."""

    duration: float
    coef: NDArray[np.float64]  # shape (5, degree + 2)

    def __call__(self, t: ArrayLike) -> NDArray[np.float64]:
        """States (..., 5) at local times ``t`` (clipped to the interval)."""
        tt = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        x = 2.0 * tt / self.duration - 1.0
        if x.size == 1:  # an integrator's single time: the same sums, without array overhead
            values = np.array(clenshaw_at(float(x.flat[0]), self._series))
            return values.reshape(*x.shape, 5)
        values = np.asarray(C.chebval(x, self.coef.T), dtype=float)
        return np.moveaxis(values, 0, -1) if x.ndim else values

    @functools.cached_property
    def _series(self) -> list[list[float]]:
        return self.coef.tolist()

    @property
    def start(self) -> NDArray[np.float64]:
        signs = np.where(np.arange(self.coef.shape[1]) % 2 == 0, 1.0, -1.0)  # T_m(−1)
        return self.coef @ signs

    @property
    def end(self) -> NDArray[np.float64]:
        return self.coef.sum(axis=1)  # T_m(1) = 1

    @property
    def degree(self) -> int:
        return self.coef.shape[1] - 2


def integrate_triangular(
    controls: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    start: ArrayLike,
    duration: float,
    params: RobotParams,
    *,
    degree: int = MIN_DEGREE,
    tol: float = SERIES_TOL,
) -> ChebyshevPath:
    """Integrate (12) from ``start`` under inputs ``u(t)``, ``t ∈ [0, duration]``.

    Parameters
    ----------
    controls : callable
        ``u(t)`` for an array of local times, returning shape (len(t), 2).
    start : array_like, shape (5,)
        Initial state (ϑ, ϕ, ψ, x, y).
    duration : float
        Length of the interval [s].
    params : RobotParams
        Uses k and R.
    degree : int
        Initial series degree; doubled until the trailing coefficients are below ``tol``.

    Returns
    -------
    ChebyshevPath
    """
    x0 = np.asarray(start, dtype=float)
    k, R = params.k, params.R
    half = 0.5 * duration
    n = degree
    while n <= MAX_DEGREE:
        x = _lobatto(n)
        cos_extra = _next_chebyshev(n)
        t = (x + 1.0) * half
        u = np.asarray(controls(t), dtype=float)
        au = _coefficients(u.T)
        Fa, ang = _integral_values(au, cos_extra, half)
        th, ph = x0[0] + ang[0], x0[1] + ang[1]
        dpsi = (1.0 - k) * np.sin(ph) * u[:, 0] + k * np.tan(th) / np.cos(ph) * u[:, 1]
        apsi = _coefficients(dpsi)
        Fpsi, psi_rel = _integral_values(apsi, cos_extra, half)
        ps = x0[2] + psi_rel
        cph, sps, cps = np.cos(ph), np.sin(ps), np.cos(ps)
        dxy = np.stack(
            [R * (-cph * cps * u[:, 0] + sps * u[:, 1]), R * (cph * sps * u[:, 0] + cps * u[:, 1])]
        )
        axy = _coefficients(dxy)
        Fxy, _ = _integral_values(axy, cos_extra, half)
        tail = max(np.abs(au[:, -3:]).max(), np.abs(apsi[-3:]).max(), np.abs(axy[:, -3:]).max())
        resolved = tail_verdict(float(tail), tail_limit(x0, half, tol))
        if resolved:
            coef = np.vstack([Fa, Fpsi[None], Fxy])
            coef[:, 0] += x0  # T0 = 1: add the initial values
            return ChebyshevPath(duration=float(duration), coef=coef)
        if resolved is None:
            break
        n *= 2
    raise QuadratureError(
        "controls not resolved by a Chebyshev series of degree "
        f"{MAX_DEGREE}: the path passes too close to the singular line ϑ = ±π/2 or ϕ = ±π/2"
    )
