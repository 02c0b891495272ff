"""Quality measures of a plan: rolling distance, rotor effort, peak rotor speed, singular margin.

Every measure is an integral or an extremum over the plan's own pieces, computed piece by piece on
real time (through the segment's timing law) with Gauss-Legendre quadrature and dense sampling
refined by a bounded scalar search, so no coarse global grid smears a short piece.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize_scalar

from .plan import Plan, Segment, timing
from .results import Figure, figures_dict

#: Gauss-Legendre nodes per piece: the pieces are smooth (circles, rolls, trigonometric series).
GAUSS_NODES = 64
#: Samples per piece for the extrema, before the local refinement.
EXTREMUM_SAMPLES = 257


@dataclass(frozen=True)
class PlanQuality:
    """Quality of a plan (R = the sphere's radius units, rotor speeds for the plan's c).

    Attributes
    ----------
    rolling_distance : float
        Length of the contact path on the plane, ∫ |(ẋ, ẏ)| dt [m].
    rotor_effort : float
        ∫ (q̇1² + q̇2²) dt times the duration [rad²/s² · s²]: invariant under a uniform change of
        pace of the driftless system (12), so plans of different durations compare.
    peak_rotor_speed : float
        max over the plan of max(|q̇1|, |q̇2|) [rad/s] at the plan's own pace.
    duration : float
        Duration of the motion [s].
    singular_distance : float
        Closest angular approach of the contact point to the singular great circle (the rotors'
        plane, cos ϑ cos ϕ = 0): min over the path of asin |cos ϑ cos ϕ| [rad].
    max_abs_theta, max_abs_phi : float
        Largest |ϑ| and |ϕ| reached [rad] (π/2 − |ϑ| is the margin to the input singularity of (11)).
    """

    rolling_distance: float
    rotor_effort: float
    peak_rotor_speed: float
    duration: float
    singular_distance: float
    max_abs_theta: float
    max_abs_phi: float

    FIGURES: ClassVar[tuple[Figure, ...]] = (
        Figure("rolling_distance", "m", "length of the contact path on the plane"),
        Figure("rotor_effort", "rad²", "∫ (q̇1² + q̇2²) dt times the duration"),
        Figure("peak_rotor_speed", "rad/s", "largest rotor speed at the plan's own pace"),
        Figure("duration", "s", "duration of the motion"),
        Figure("singular_distance", "rad", "closest approach to the singular great circle"),
        Figure("max_abs_theta", "rad", "largest |ϑ| reached"),
        Figure("max_abs_phi", "rad", "largest |ϕ| reached"),
    )

    def to_dict(self) -> dict:
        return figures_dict(self)


def _real_piece_bounds(seg: Segment, law: str) -> NDArray[np.float64]:
    """Plan times at which the segment's pieces start and end (the timing law inverted)."""
    T = seg.duration
    ends = np.concatenate([[0.0], np.cumsum([p.duration for p in seg.pieces])]) / T
    lo, hi = np.zeros_like(ends), np.ones_like(ends)
    for _ in range(60):  # bisection: the timing laws are monotone on [0, 1]
        mid = 0.5 * (lo + hi)
        below = timing(law, mid)[0] < ends
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    s = 0.5 * (lo + hi)
    s[0], s[-1] = 0.0, 1.0
    return seg.t0 + s * T


def _refine_max(f, t: NDArray[np.float64], v: NDArray[np.float64]) -> float:
    """max of a smooth scalar function sampled as ``v`` at ``t``: a bounded search around the
    best sample."""
    j = int(np.argmax(v))
    best = float(v[j])
    lo, hi = t[max(j - 1, 0)], t[min(j + 1, len(t) - 1)]
    if hi > lo:
        res = minimize_scalar(
            lambda s: -float(f(np.array([s]))[0]),
            bounds=(lo, hi),
            method="bounded",
            options={"xatol": 1e-12 * max(1.0, abs(hi))},
        )
        best = max(best, -float(res.fun))
    return best


def _measures(x: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per sample: peak |q̇|, −(distance to the singular circle), |ϑ|, |ϕ| (all to maximise)."""
    return np.stack(
        [
            np.abs(q).max(axis=1),
            -np.arcsin(np.minimum(1.0, np.abs(np.cos(x[:, 0]) * np.cos(x[:, 1])))),
            np.abs(x[:, 0]),
            np.abs(x[:, 1]),
        ]
    )


def plan_quality(plan: Plan, *, c: float | None = None) -> PlanQuality:
    """Quality measures of ``plan`` (see :class:`PlanQuality`).

    Parameters
    ----------
    plan : Plan
        Any plan (steering, refined, ...).
    c : float, optional
        Rotor ratio (10) for the rotor speeds (11); defaults to the plan's parameters.

    Returns
    -------
    PlanQuality
    """
    c = plan.params.c if c is None else float(c)
    R = plan.params.R
    xg, wg = np.polynomial.legendre.leggauss(GAUSS_NODES)
    dist = effort = 0.0
    s0 = np.asarray(plan.start, dtype=float)
    best = _measures(s0[None], np.zeros((1, 2)))[:, 0]
    where: list = [None] * 4  # (evaluator, sample times, values) of the best piece per measure
    for seg in plan.segments:
        bounds = _real_piece_bounds(seg, plan.timing)

        def ev(t, seg=seg):
            return seg.evaluate(np.asarray(t, dtype=float), plan.timing, c)

        for a, b in pairwise(bounds):
            if b <= a:
                continue
            t = a + 0.5 * (b - a) * (xg + 1.0)
            w = 0.5 * (b - a) * wg
            x, u, q, _ = ev(t)
            # Planar speed from (12): |(ẋ, ẏ)| = R sqrt(cos²ϕ u1² + u2²).
            dist += float(w @ (R * np.hypot(np.cos(x[:, 1]) * u[:, 0], u[:, 1])))
            effort += float(w @ np.sum(q * q, axis=1))
            ts = np.linspace(a, b, EXTREMUM_SAMPLES)
            xs, _, qs, _ = ev(ts)
            m = _measures(xs, qs)
            for i in range(4):
                if m[i].max() > best[i]:
                    best[i] = m[i].max()
                    where[i] = (ev, ts, m[i])
    for i in range(4):
        if where[i] is not None:
            ev, ts, v = where[i]

            def f(s, ev=ev, i=i):
                x, _, q, _ = ev(s)
                return _measures(x, q)[i]

            best[i] = max(best[i], _refine_max(f, ts, v))
    peak, min_sing, max_th, max_ph = (float(v) for v in (best[0], -best[1], best[2], best[3]))
    return PlanQuality(
        rolling_distance=dist,
        rotor_effort=effort * plan.duration,
        peak_rotor_speed=peak,
        duration=plan.duration,
        singular_distance=min_sing,
        max_abs_theta=max_th,
        max_abs_phi=max_ph,
    )
