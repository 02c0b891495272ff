"""The gravity model's motion along a plan: rotor speeds linear between knots, integrated with
the momentum about the contact point (issue 34).

:class:`GravityPath` is the plan piece of a plan made exact for a centre-of-mass offset
(:mod:`~sphere_rotors.planning.optimal.gravity_plan`): its ``state(t)`` is the gravity model
(:mod:`~sphere_rotors.planning.gravity_model`) integrated by classical Runge-Kutta on a grid of at
most :data:`STEP` that holds the knots (the speeds are linear on every step, so the inputs are
exact); :func:`dop853_end` integrates a plan's speeds independently, by scipy's DOP853.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicHermiteSpline

from ..gravity_model import GravityModel, _flat_rates, rk4_step, rollout, rollout_sampled
from ..orientation import contact_angles_from_quaternion, orientation_matrix, quaternion_from_matrix
from ..plan import Plan
from ..state import unwrap_angles

#: Largest Runge-Kutta step [s] (O(h⁴): the plans' ends are within 4.4e-11 of DOP853's, measured).
STEP = 2e-3


def _grid(knots: NDArray[np.float64], step: float = STEP) -> NDArray[np.float64]:
    """Times from 0 to ``knots[-1]`` holding every knot, no step above ``step``."""
    parts = [knots[:1]]
    for a, b in itertools.pairwise(knots):
        n = max(1, math.ceil((b - a) / step - 1e-9))
        parts.append(np.linspace(a, b, n + 1)[1:])
    t = np.concatenate(parts)
    t[-1] = knots[-1]
    return t


def _batch_end(model: GravityModel, t: NDArray, q: NDArray, y0: NDArray) -> NDArray[np.float64]:
    """The end states (B, 9) (quaternion, centre, L) of a batch of speed histories ``q`` (B, N, 2)
    on the grid ``t`` (linear between its points), from ``y0`` (9,): the Runge-Kutta steps of
    :func:`~sphere_rotors.planning.gravity_model.rollout_sampled` on arrays."""
    rates = _flat_rates(model)
    b = q.shape[0]
    y = [np.full(b, v) for v in y0]
    for i, h in enumerate(np.diff(t)):
        a1, a2 = q[:, i, 0], q[:, i, 1]
        e1, e2 = q[:, i + 1, 0], q[:, i + 1, 1]
        m1, m2 = 0.5 * (a1 + e1), 0.5 * (a2 + e2)
        y = rk4_step(rates, y, float(h), (a1, a2), (m1, m2), (e1, e2))
    return np.stack(y, -1)


def _rollout(model: GravityModel, t: NDArray, q: NDArray, y0: NDArray) -> NDArray[np.float64]:
    """The states (N, 9) along one speed history ``q`` (N, 2), linear between the grid points."""
    angle = np.concatenate([np.zeros((1, 2)), np.cumsum(0.5 * np.diff(t)[:, None]
                                                        * (q[1:] + q[:-1]), axis=0)])  # fmt: skip
    quats, xy, L = rollout_sampled(model, t, angle, q, y0[:4], y0[4:6], y0[6:])
    return np.concatenate([quats, xy, L], axis=1)


@dataclass(frozen=True)
class GravityPath:
    """A plan piece: rotor speeds linear between knots, and the gravity model's motion under them
    (the :class:`~sphere_rotors.planning.plan.Piece` protocol, beside
    :class:`~sphere_rotors.planning.optimal.rotor_path.RotorPath`).

    Attributes
    ----------
    kind : str
        The piece's label (``"optimal"``, ``"cruise"``).
    knots : ndarray, shape (M + 1,)
        Knot times from 0 [s].
    speeds : ndarray, shape (M + 1, 2)
        Rotor pair speeds at the knots [rad/s] (for the model's c), linear in between.
    model : GravityModel
    start : ndarray, shape (9,)
        Quaternion (w, x, y, z), centre (x, y) and momentum L at the start.
    reference : ndarray, shape (3,)
        (ϑ, ϕ, ψ) near the start: ϑ and ψ continue on its branch.
    """

    kind: str
    knots: NDArray[np.float64] = field(repr=False)
    speeds: NDArray[np.float64] = field(repr=False)
    model: GravityModel = field(repr=False)
    start: NDArray[np.float64] = field(repr=False)
    reference: NDArray[np.float64] = field(repr=False)
    _t: NDArray[np.float64] = field(repr=False, compare=False, init=False)
    _y: NDArray[np.float64] = field(repr=False, compare=False, init=False)
    _spline: CubicHermiteSpline = field(repr=False, compare=False, init=False)
    _ref: NDArray[np.float64] = field(repr=False, compare=False, init=False)

    def __post_init__(self) -> None:
        t = _grid(self.knots)
        q = np.stack([np.interp(t, self.knots, self.speeds[:, i]) for i in range(2)], -1)
        y = _rollout(self.model, t, q, self.start)
        dy = np.stack(_flat_rates(self.model)(*y.T, q[:, 0], q[:, 1]), -1)
        ang = contact_angles_from_quaternion(y[:, :4])
        set_ = object.__setattr__
        set_(self, "_t", t)
        set_(self, "_y", y)
        set_(self, "_spline", CubicHermiteSpline(t, y, dy, axis=0))
        set_(self, "_ref", unwrap_angles(ang, reference=self.reference))

    @property
    def duration(self) -> float:
        return float(self.knots[-1])

    @property
    def end(self) -> NDArray[np.float64]:
        """The state (9,) at the end: quaternion, centre, momentum."""
        return self._y[-1].copy()

    @property
    def end_angles(self) -> NDArray[np.float64]:
        """(ϑ, ϕ, ψ) at the end on the piece's branch."""
        return self._ref[-1].copy()

    def momentum(self, t: ArrayLike) -> NDArray[np.float64]:
        """L about the contact point at local times ``t``, world axes (..., 3) [kg m²/s]."""
        return self._at(t)[..., 6:]

    def _at(self, t: ArrayLike) -> NDArray[np.float64]:
        tt = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        return np.asarray(self._spline(tt), dtype=float)

    def state(self, t: ArrayLike) -> NDArray[np.float64]:
        """State (..., 5) (ϑ, ϕ, ψ, x, y), ϑ and ψ continuous along the piece."""
        tt = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        y = self._at(tt)
        quat = y[..., :4] / np.linalg.norm(y[..., :4], axis=-1, keepdims=True)
        ref = np.stack([np.interp(tt, self._t, self._ref[:, i]) for i in range(3)], -1)
        return np.concatenate([contact_angles_from_quaternion(quat, reference=ref), y[..., 4:6]],
                              axis=-1)  # fmt: skip

    def rotor_speeds(self, t: ArrayLike, c: float) -> NDArray[np.float64]:
        """Rotor pair speeds at local times ``t`` for rotor ratio ``c`` (scaled by ``c0 / c``)."""
        tt = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        q = np.stack([np.interp(tt, self.knots, self.speeds[:, i]) for i in range(2)], -1)
        return q * (self.model.params.c / c)

    def inputs(self, t: ArrayLike) -> NDArray[np.float64]:
        """u = (ϑ̇, ϕ̇) along the piece: central differences of :meth:`state` (the chart's rates
        of the gravity model's motion; the driftless ``H`` does not give them)."""
        tt = np.asarray(t, dtype=float)
        h = 1e-6
        lo, hi = np.clip(tt - h, 0.0, self.duration), np.clip(tt + h, 0.0, self.duration)
        span = np.where(hi > lo, hi - lo, 1.0)[..., None]
        return (self.state(hi)[..., :2] - self.state(lo)[..., :2]) / span


def _state_of(x: ArrayLike) -> NDArray[np.float64]:
    """The model state (9,) at rest at the contact state ``x`` (ϑ, ϕ, ψ, x, y): L = 0."""
    s = np.asarray(x, dtype=float)
    return np.concatenate([quaternion_from_matrix(orientation_matrix(*s[:3])), s[3:5], [0.0] * 3])


def orientation_of(quat: NDArray[np.float64]) -> NDArray[np.float64]:
    """The rotation matrix of a (w, x, y, z) quaternion (normalised)."""
    w, x, y, z = quat / np.linalg.norm(quat)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])  # fmt: skip


def dop853_end(plan: Plan, model: GravityModel) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The end of ``plan``'s rotor speeds integrated independently, by scipy's DOP853 on the
    gravity model (:func:`~sphere_rotors.planning.gravity_model.rollout`, rtol 1e-12, one
    integration per knot interval, where the speeds are smooth), from rest at its start: the
    state (ϑ, ϕ, ψ, x, y) (5,) and L(T) (3,)."""
    y = _state_of(plan.start)
    for seg in plan.segments:
        for piece in seg.pieces:
            for a, b in itertools.pairwise(piece.knots):

                def speeds(s: float, piece=piece) -> NDArray:
                    return piece.rotor_speeds(np.array([s]), model.params.c)[0]

                quats, xy, L = rollout(model, speeds, [a, b], y[:4], y[4:6], y[6:], rtol=1e-12,
                                       atol=1e-13)  # fmt: skip
                y = np.concatenate([quats[-1], xy[-1], L[-1]])
    angles = contact_angles_from_quaternion(y[:4], reference=plan.final_state[:3])
    return np.concatenate([angles, y[4:6]]), y[6:]
