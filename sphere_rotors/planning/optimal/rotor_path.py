r"""Exact integration of piecewise-linear rotor speeds on the chart-free model, and its plan piece.

The reduced model in rotor-speed form (the momentum integral (6) with Montana's kinematics, as in
:func:`sphere_rotors.model.pose_derivative`) is

.. math:: \dot R = [ω]_× R, \qquad ω = −c\,D R b, \qquad \dot p = ρ (ω_y, −ω_x),

with ``b = (q̇1, q̇2, 0)`` the rotor pair speeds in the shell frame, ``D = diag(1, 1, k)`` in the
base frame and ρ the radius. It has no singularity: only the chart (ϑ, ϕ) and the input transform
(11) are singular on the line ϑ = ±π/2. Writing ``D = I + (k − 1) e_z e_zᵀ`` and
``R = Rz(θ) Q`` splits it into a cascade (derived here, checked against DOP853 in the tests):

- ``Q̇ = Q [β]×`` with the shell-frame rate ``β = −c b``: a rotation driven by a *known* body
  angular velocity, a linear ODE whose solution over an interval depends on that interval's
  rotor speeds only (``Q(t) = Q_i Φ_i(t − t_i)``);
- ``θ̇ = c (1 − k) e_z · (Q b)``: the spin about the vertical, a quadrature once Q is known;
- ``ṗ = −c ρ J Rz(θ) (Q b)_h`` with ``J(u) = (u_y, −u_x)``: a quadrature.

Each interval's Φ_i is computed for all intervals at once by Picard iteration on Chebyshev-Lobatto
nodes (spectrally exact: intervals are split so that the rotation per sub-interval stays below
:data:`MAX_TURN`), then the products ``Q_{i+1} = Q_i Φ_i`` and the quadratures run along the path.
The result is the original model's solution to ~1e-14, evaluable at any time from the Chebyshev
coefficients of every sub-interval.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import overload

import numpy as np
from numpy.polynomial import chebyshev as C
from numpy.typing import ArrayLike, NDArray

from ..angles import nearest_branch
from ..model import inputs_from_rotor_speeds
from ..orientation import contact_angles_from_matrix, matrix_from_quaternion, quaternion_product
from ..params import RobotParams
from ..plan import Plan, Segment
from ..state import unwrap_angles

#: Chebyshev degree of every sub-interval (17 Lobatto nodes).
DEGREE = 16
#: Largest rotation [rad] of Φ (and of the vertical spin θ) over one sub-interval.
MAX_TURN = 1.0
#: Picard iterations stop when the update is below this (quaternion units).
PICARD_TOL = 2e-16
MAX_PICARD = 80
#: Most sub-intervals a path may need (a bound on the work for absurd speeds).
MAX_SUBINTERVALS = 200_000

_X = np.cos(np.pi * np.arange(DEGREE, -1, -1) / DEGREE)  # Lobatto nodes on [−1, 1], ascending
_TAU = 0.5 * (_X + 1.0)  # the same on [0, 1]
_VINV = np.linalg.inv(C.chebvander(_X, DEGREE))  # node values -> Chebyshev coefficients
# (S f)_m = ∫_{−1}^{x_m} f dx for f given at the nodes (its interpolant integrated exactly).
_S = (
    C.chebvander(_X, DEGREE + 1)
    @ np.vstack([C.chebint(np.eye(DEGREE + 1)[j], lbnd=-1.0) for j in range(DEGREE + 1)]).T
    @ _VINV
)


class RotorPathError(RuntimeError):
    """The rotor speeds could not be integrated (not finite, or the Picard iteration stalled)."""


def qmul(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Hamilton product of (w, x, y, z) quaternions, broadcast over leading axes
    (:func:`~sphere_rotors.planning.orientation.quaternion_product`)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    product = quaternion_product([a[..., i] for i in range(4)], [b[..., i] for i in range(4)])
    for i, component in enumerate(product):
        out[..., i] = component
    return out


def rotate(q: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
    """The vector ``v`` rotated by the unit quaternion ``q`` (``q v q*``), broadcast."""
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


@dataclass(frozen=True)
class Pose:
    """A pose of the chart-free model: orientation ``R = Rz(theta) · rot(quat)`` and centre."""

    quat: NDArray[np.float64]  # (4,) (w, x, y, z), Q of the cascade
    theta: float  # spin about the vertical accumulated outside Q [rad]
    xy: NDArray[np.float64]  # (2,) [m]

    @classmethod
    def of_matrix(cls, rot: NDArray[np.float64], xy: ArrayLike) -> Pose:
        from ..orientation import quaternion_from_matrix

        return cls(quaternion_from_matrix(rot), 0.0, np.asarray(xy, dtype=float).copy())

    @property
    def matrix(self) -> NDArray[np.float64]:
        """The orientation ``[n1 | n2 | n3]`` (shell to base frame)."""
        return _rz(np.asarray(self.theta)) @ matrix_from_quaternion(self.quat)

    @property
    def quaternion(self) -> NDArray[np.float64]:
        """The orientation as one (w, x, y, z) quaternion (``Rz(θ)`` folded in)."""
        h = 0.5 * self.theta
        return qmul(np.array([math.cos(h), 0.0, 0.0, math.sin(h)]), self.quat)


def _rz(theta: NDArray[np.float64]) -> NDArray[np.float64]:
    c, s = np.cos(theta), np.sin(theta)
    z, o = np.zeros_like(c), np.ones_like(c)
    return np.stack(
        [np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2
    )


@dataclass(frozen=True)
class RotorPath:
    """A plan piece: rotor speeds linear between knots, and the model's exact motion under them.

    Attributes
    ----------
    kind : str
        The piece's label (``"optimal"``, ``"cruise"``).
    knots : ndarray, shape (M + 1,)
        Times of the knots from 0 [s]; ``knots[-1]`` is the duration.
    speeds : ndarray, shape (M + 1, 2)
        Rotor pair speeds q̇1, q̇2 at the knots [rad/s] (for ``params.c``), linear in between.
    params : RobotParams
        k, c and R of the integration.
    start : Pose
    """

    kind: str
    knots: NDArray[np.float64] = field(repr=False)
    speeds: NDArray[np.float64] = field(repr=False)
    params: RobotParams = field(repr=False)
    start: Pose = field(repr=False)
    # Sub-intervals: start times, lengths, speeds and slopes, start Q, θ, centre, coefficients.
    _t0: NDArray[np.float64] = field(repr=False, compare=False, init=False)
    _h: NDArray[np.float64] = field(repr=False, compare=False, init=False)
    _b0: NDArray[np.float64] = field(repr=False, compare=False, init=False)
    _b1: NDArray[np.float64] = field(repr=False, compare=False, init=False)
    _q: NDArray[np.float64] = field(repr=False, compare=False, init=False)
    _cphi: NDArray[np.float64] = field(repr=False, compare=False, init=False)
    _cth: NDArray[np.float64] = field(repr=False, compare=False, init=False)
    _cxy: NDArray[np.float64] = field(repr=False, compare=False, init=False)
    _ref_t: NDArray[np.float64] = field(repr=False, compare=False, init=False)
    _ref: NDArray[np.float64] = field(repr=False, compare=False, init=False)
    end: Pose = field(repr=False, compare=False, init=False)

    def __post_init__(self) -> None:
        _integrate(self)

    @property
    def duration(self) -> float:
        return float(self.knots[-1])

    @property
    def end_angles(self) -> NDArray[np.float64]:
        """(ϑ, ϕ, ψ) at the end, on the piece's branch (the reference for the next piece)."""
        return self._ref[-1].copy()

    # -- evaluation -------------------------------------------------------------------------
    def _locate(self, t: ArrayLike) -> tuple[NDArray[np.intp], NDArray[np.float64], tuple]:
        tt = np.asarray(t, dtype=float)
        shape = tt.shape
        tt = np.clip(tt.ravel(), 0.0, self.duration)
        j = np.clip(np.searchsorted(self._t0, tt, side="right") - 1, 0, self._t0.size - 1)
        return j, np.clip(tt - self._t0[j], 0.0, self._h[j]), shape

    def pose(self, t: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Orientation (..., 3, 3) and centre (..., 2) at local times ``t``."""
        j, tau, shape = self._locate(t)
        x = 2.0 * tau / self._h[j] - 1.0
        phi = np.asarray(C.chebval(x, self._cphi[j].transpose(1, 2, 0), tensor=False), float).T
        th = np.asarray(C.chebval(x, self._cth[j].T, tensor=False), float)
        xy = np.asarray(C.chebval(x, self._cxy[j].transpose(1, 2, 0), tensor=False), float).T
        rot = _rz(th) @ matrix_from_quaternion(qmul(self._q[j], phi))
        return rot.reshape(*shape, 3, 3), xy.reshape(*shape, 2)

    def state(self, t: ArrayLike) -> NDArray[np.float64]:
        """State (..., 5) (ϑ, ϕ, ψ, x, y), ϑ and ψ continuous along the piece (unwrapped from a
        table of the piece's own nodes)."""
        rot, xy = self.pose(t)
        tt = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        ref = np.stack([np.interp(tt, self._ref_t, self._ref[:, i]) for i in range(3)], -1)
        ang = contact_angles_from_matrix(rot, reference=ref)
        return np.concatenate([ang, xy], axis=-1)

    def rotor_speeds(self, t: ArrayLike, c: float) -> NDArray[np.float64]:
        """Rotor pair speeds at local times ``t`` for rotor ratio ``c`` (the path needs ``c q̇``
        unchanged, so another c scales them by ``params.c / c``)."""
        j, tau, shape = self._locate(t)
        q = self._b0[j] + self._b1[j] * tau[:, None]
        return (q * (self.params.c / c)).reshape(*shape, 2)

    def inputs(self, t: ArrayLike) -> NDArray[np.float64]:
        """u = (ϑ̇, ϕ̇) along the piece (first two rows of H; undefined at ϕ = ±π/2)."""
        return self._inputs(t, self.state(t))

    def sample(self, t: ArrayLike, c: float) -> tuple[NDArray, NDArray, NDArray]:
        """:meth:`state`, :meth:`inputs` and :meth:`rotor_speeds` at ``t``, the state computed
        once (the same numbers as the three calls)."""
        x = self.state(t)
        return x, self._inputs(t, x), self.rotor_speeds(t, c)

    def _inputs(self, t: ArrayLike, x: NDArray[np.float64]) -> NDArray[np.float64]:
        return inputs_from_rotor_speeds(x, self.rotor_speeds(t, 1.0), 1.0)


def _subintervals(
    knots: NDArray[np.float64], sp: NDArray[np.float64], params: RobotParams
) -> tuple[NDArray, ...]:
    """Split every knot interval so that Φ and θ turn by at most MAX_TURN in a sub-interval.

    ``sp`` is (M + 1, 2) or a batch (B, M + 1, 2) sharing the knots (one split for all)."""
    k, c = params.k, params.c
    h = np.diff(knots)
    if np.any(h <= 0) or not (np.all(np.isfinite(knots)) and np.all(np.isfinite(sp))):
        raise RotorPathError("knots must increase and the rotor speeds be finite")
    norm = np.linalg.norm(sp, axis=-1).reshape(-1, knots.size).max(axis=0)
    rate = c * np.maximum(norm[:-1], norm[1:]) * max(1.0, abs(1.0 - k))
    m = np.maximum(1, np.ceil(rate * h / MAX_TURN)).astype(int)
    if m.sum() > MAX_SUBINTERVALS:
        raise RotorPathError(f"the rotor speeds turn the shell too far ({m.sum()} sub-intervals)")
    slope = np.diff(sp, axis=-2) / h[:, None]
    idx = np.repeat(np.arange(h.size), m)
    part = np.concatenate([np.arange(n) for n in m])
    hs = (h / m)[idx]
    t0 = knots[idx] + part * hs
    b0 = sp[..., idx, :] + slope[..., idx, :] * (t0 - knots[idx])[:, None]
    return t0, hs, b0, slope[..., idx, :]


@dataclass(frozen=True)
class _Cascade:
    """The cascade solved on the sub-intervals: nodes of Φ, Q_i, θ and the centre. Arrays have a
    leading batch axis (B paths sharing the knots) when the speeds do."""

    t0: NDArray[np.float64]
    h: NDArray[np.float64]
    b0: NDArray[np.float64]
    b1: NDArray[np.float64]
    phi: NDArray[np.float64]  # (..., J, n+1, 4)
    q: NDArray[np.float64]  # (..., J, 4)
    theta: NDArray[np.float64]  # (..., J, n+1)
    xy: NDArray[np.float64]  # (..., J, n+1, 2)


def _cascade(
    start: Pose, knots: NDArray[np.float64], speeds: NDArray[np.float64], params: RobotParams
) -> _Cascade:
    """Integrate the cascade of the module notes from ``start`` under the rotor speeds
    (M + 1, 2), or under a batch of them (B, M + 1, 2) at once."""
    k, c, rho = params.k, params.c, params.R
    t0, h, b0, b1 = _subintervals(knots, speeds, params)
    J = t0.size
    lead = b0.shape[:-2]
    tau = h[:, None] * _TAU[None, :]  # (J, n+1)
    b2 = b0[..., None, :] + b1[..., None, :] * tau[..., None]  # (..., J, n+1, 2)
    b = np.concatenate([b2, np.zeros((*b2.shape[:-1], 1))], axis=-1)
    beta = np.concatenate([np.zeros((*b2.shape[:-1], 1)), -c * b], axis=-1)  # pure quaternion
    S = 0.5 * h[:, None, None] * _S[None]  # ∫ over τ on each sub-interval
    one = np.zeros(beta.shape)
    one[..., 0] = 1.0
    phi = one.copy()
    for _ in range(MAX_PICARD):
        new = one + S @ (0.5 * qmul(phi, beta))  # per sub-interval, batched (matmul broadcasts)
        step = float(np.abs(new - phi).max())
        phi = new
        if step <= PICARD_TOL:
            break
    else:
        raise RotorPathError(f"Picard iteration did not converge (last update {step:.2e})")
    if not np.all(np.isfinite(phi)):
        raise RotorPathError("rotor speeds produced a non-finite rotation")
    g = rotate(phi, b)  # Φ b Φ*: the rotor vector in the frame of Q_i
    G = S @ g
    # Along the path: Q_{i+1} = Q_i Φ_i(h_i) (one product per sub-interval, for all paths).
    q = np.empty((*lead, J, 4))
    cur = np.broadcast_to(np.asarray(start.quat, dtype=float), (*lead, 4))
    cur = cur / np.linalg.norm(cur, axis=-1, keepdims=True)
    # The products as 4 × 4 matrices acting on Q_i (q ⊗ p = M(p) q), built for all sub-intervals
    # at once: the serial loop is then one small matmul per step (a qmul of slices cost 10×).
    w, x, y, z = np.moveaxis(phi[..., -1, :], -1, 0)
    right = np.stack([np.stack([w, -x, -y, -z], -1), np.stack([x, w, z, -y], -1),
                      np.stack([y, -z, w, x], -1), np.stack([z, y, -x, w], -1)], -2)  # fmt: skip
    cur = cur[..., None]
    for j in range(J):
        q[..., j, :] = cur[..., 0]
        cur = right[..., j, :, :] @ cur
        cur = cur / np.sqrt(np.sum(cur * cur, axis=-2, keepdims=True))
    Qg = rotate(q[..., None, :], g)  # Q_i g at the nodes (..., J, n+1, 3)
    dth = c * (1.0 - k) * rotate(q[..., None, :], G)[..., 2]  # θ − θ_i at the nodes
    th0 = np.cumsum(dth[..., -1], axis=-1) - dth[..., -1]
    th = start.theta + th0[..., None] + dth
    cs, sn = np.cos(th), np.sin(th)
    wx = -c * (cs * Qg[..., 0] - sn * Qg[..., 1])
    wy = -c * (sn * Qg[..., 0] + cs * Qg[..., 1])
    P = S @ (rho * np.stack([wy, -wx], -1))
    ends_p = P[..., -1, :]
    xy0 = np.asarray(start.xy, dtype=float) + (np.cumsum(ends_p, axis=-2) - ends_p)
    xy = xy0[..., None, :] + P
    return _Cascade(t0, h, b0, b1, phi, q, th, xy)


def _end(start: Pose, cas: _Cascade, speeds: NDArray) -> NDArray[np.float64]:
    """(quaternion with Rz(θ) folded in, centre) at the end: (..., 6)."""
    ends = qmul(cas.q[..., -1, :], cas.phi[..., -1, -1, :])
    ends = ends / np.linalg.norm(ends, axis=-1, keepdims=True)
    half = 0.5 * cas.theta[..., -1, -1]
    spin = np.stack([np.cos(half), 0 * half, 0 * half, np.sin(half)], -1)
    return np.concatenate([qmul(spin, ends), cas.xy[..., -1, -1, :]], axis=-1)


def end_pose(start: Pose, knots: ArrayLike, speeds: ArrayLike, params: RobotParams) -> Pose:
    """Where the rotor speeds (linear between ``knots``) take the model from ``start``."""
    cas = _cascade(start, np.asarray(knots, float), np.asarray(speeds, float), params)
    q = qmul(cas.q[-1], cas.phi[-1, -1])
    return Pose(q / np.linalg.norm(q), float(cas.theta[-1, -1]), cas.xy[-1, -1].copy())


def end_poses(
    start: Pose, knots: ArrayLike, speeds: ArrayLike, params: RobotParams
) -> NDArray[np.float64]:
    """End orientations (one quaternion, ``Rz(θ)`` folded in) and centres, (B, 6), of a batch of
    rotor speed profiles (B, M + 1, 2) on the same knots: one integration for all."""
    sp = np.asarray(speeds, float)
    return _end(start, _cascade(start, np.asarray(knots, float), sp, params), sp)


def _integrate(path: RotorPath) -> None:
    """Fill in the sub-interval table of ``path`` (see the module notes)."""
    cas = _cascade(path.start, path.knots, path.speeds, path.params)
    set_ = object.__setattr__
    for name in ("t0", "h", "b0", "b1", "q"):
        set_(path, f"_{name}", getattr(cas, name))
    set_(path, "_cphi", _VINV @ cas.phi)
    set_(path, "_cth", cas.theta @ _VINV.T)
    set_(path, "_cxy", _VINV @ cas.xy)
    q_end = qmul(cas.q[-1], cas.phi[-1, -1])
    set_(path, "end", Pose(q_end / np.linalg.norm(q_end), float(cas.theta[-1, -1]),
                           cas.xy[-1, -1].copy()))  # fmt: skip
    # Unwrapping table: the contact angles at every node, continuous along the piece.
    rot = _rz(cas.theta) @ matrix_from_quaternion(qmul(cas.q[:, None, :], cas.phi))
    ref0 = contact_angles_from_matrix(path.start.matrix)
    ang = unwrap_angles(contact_angles_from_matrix(rot.reshape(-1, 3, 3)), reference=ref0)
    set_(path, "_ref_t", (cas.t0[:, None] + cas.h[:, None] * _TAU[None, :]).ravel())
    set_(path, "_ref", ang)


def link(reference: ArrayLike, piece: RotorPath) -> RotorPath:
    """``piece`` with its angle table shifted by multiples of 2π so that its ϑ and ψ start on the
    branch nearest to ``reference`` (ϑ, ϕ, ψ): consecutive pieces stay continuous."""
    first = piece._ref[0]
    shift = nearest_branch(first, np.asarray(reference, dtype=float)[:3]) - first
    object.__setattr__(piece, "_ref", piece._ref + shift)
    return piece


def chain(
    start_state: ArrayLike,
    legs: list[tuple[str, NDArray[np.float64], NDArray[np.float64]]],
    params: RobotParams,
) -> list[RotorPath]:
    """Integrate consecutive legs ``(kind, knots, speeds)`` from the state ``start_state``
    (ϑ, ϕ, ψ, x, y), each starting where the previous one ends, ϑ and ψ continuous."""
    from ..orientation import orientation_matrix

    s = np.asarray(start_state, dtype=float)
    pose = Pose.of_matrix(orientation_matrix(s[0], s[1], s[2]), s[3:5])
    out = []
    ref = s[:3]
    for kind, knots, speeds in legs:
        piece = RotorPath(kind, np.asarray(knots, float), np.asarray(speeds, float), params, pose)
        out.append(link(ref, piece))
        ref, pose = piece.end_angles, piece.end
    return out


class _Cuts:
    """The parts of one piece as :func:`split` cuts it: the knot table and the cuts are made at
    once (no integration), each part is integrated when first asked for, from the previous
    part's end pose (so in order)."""

    def __init__(self, piece: RotorPath, span: float) -> None:
        if not span > 0:
            raise ValueError(f"span must be > 0, got {span}")
        knots, speeds = piece.knots, piece.speeds
        times = [knots[:1]]
        for a, b in itertools.pairwise(knots):
            m = max(1, math.ceil((b - a) / span - 1e-12))
            times.append(np.linspace(a, b, m + 1)[1:])
        t = np.concatenate(times)
        cuts = [0]
        for j in range(1, t.size):
            if t[j] - t[cuts[-1]] > span * (1 + 1e-12):
                cuts.append(j - 1)
        cuts.append(t.size - 1)
        self.piece, self.t = piece, t
        self.q = np.stack([np.interp(t, knots, speeds[:, i]) for i in range(2)], -1)
        self.bounds = list(itertools.pairwise(cuts))
        self.parts: list[RotorPath] = []

    def duration(self, k: int) -> float:
        """Part ``k``'s duration, as its knots give it (without integrating it)."""
        i0, i1 = self.bounds[k]
        return float(self.t[i1] - self.t[i0])

    def part(self, k: int) -> RotorPath:
        while len(self.parts) <= k:
            i0, i1 = self.bounds[len(self.parts)]
            prev = self.parts[-1] if self.parts else None
            pose = self.piece.start if prev is None else prev.end
            ref = self.piece._ref[0] if prev is None else prev.end_angles
            t, q = self.t, self.q
            part = RotorPath(self.piece.kind, t[i0 : i1 + 1] - t[i0], q[i0 : i1 + 1],
                             self.piece.params, pose)  # fmt: skip
            self.parts.append(link(ref, part))
        return self.parts[k]


def split(piece: RotorPath, span: float) -> list[RotorPath]:
    """``piece`` cut into consecutive pieces of at most ``span`` seconds each, the same motion.

    The cuts are at knots, with knots added (at the linearly interpolated speeds, so the
    commanded speeds are unchanged) inside intervals longer than ``span``; each part is
    integrated from the previous part's end pose. A receding-horizon loop executes a plan a
    part at a time.
    """
    cuts = _Cuts(piece, span)
    return [cuts.part(k) for k in range(len(cuts.bounds))]


class SplitPlan(Sequence[Segment]):
    """The segments of :func:`split_plan` (``plan`` with every minimum-time piece cut into
    segments of at most ``span`` seconds), each part integrated only when first indexed.

    The closed loop executes a few of a plan's parts (20 ms each) before it re-plans: cutting
    a 2.5 s plan integrates 125 parts, a 100 m one 1400, of which it mostly runs a handful. The
    parts it does ask for are the same numbers :func:`split_plan` gives (same cuts, each
    integrated from the previous part's end). ``params``, ``start`` and ``timing`` are the
    plan's.
    """

    def __init__(self, plan: Plan, span: float) -> None:
        self.params, self.start, self.timing = plan.params, plan.start, plan.timing
        # Per segment of the result: part, iteration, t0, and either its pieces (kept as they
        # are) or the cuts of a minimum-time piece with the part's index in them.
        self._rows: list[tuple[str, int, float, tuple, tuple[_Cuts, int] | None]] = []
        self._made: dict[int, Segment] = {}
        t = 0.0
        for seg in plan.segments:
            pieces = seg.pieces
            if len(pieces) == 1 and isinstance(pieces[0], RotorPath):
                cuts = _Cuts(pieces[0], span)
                for k in range(len(cuts.bounds)):
                    self._rows.append((seg.part, seg.iteration, t, (), (cuts, k)))
                    t += cuts.duration(k)
            else:
                self._rows.append((seg.part, seg.iteration, t, pieces, None))
                t += sum(p.duration for p in pieces)

    def __len__(self) -> int:
        return len(self._rows)

    @overload
    def __getitem__(self, i: int) -> Segment: ...
    @overload
    def __getitem__(self, i: slice) -> list[Segment]: ...
    def __getitem__(self, i: int | slice) -> Segment | list[Segment]:
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(len(self)))]
        i = range(len(self))[i]  # negative indices, and IndexError beyond the end
        if i not in self._made:
            part, iteration, t0, pieces, cut = self._rows[i]
            if cut is not None:
                pieces = (cut[0].part(cut[1]),)
            self._made[i] = Segment(part=part, iteration=iteration, t0=t0, pieces=pieces)
        return self._made[i]

    @property
    def segments(self) -> SplitPlan:
        return self


def split_plan(plan: Plan, span: float) -> Plan:
    """``plan`` with every minimum-time piece cut into segments of at most ``span`` seconds (the
    same motion and timing; :func:`split`): the
    closed loop executes, measures and re-plans a segment group at a time (it uses
    :class:`SplitPlan`, which integrates only the parts it runs). Pieces of other kinds (a
    steering fallback's) are kept as they are."""
    return Plan(params=plan.params, start=plan.start, segments=tuple(SplitPlan(plan, span)),
                timing=plan.timing)  # fmt: skip
