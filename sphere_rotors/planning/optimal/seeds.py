"""Initial guesses of the transcribed problem: interpolated poses, and the cruise junction.

A direct solver lands in the local optimum nearest its guess, and a guess at rest (every node on
the start) sends IPOPT far into infeasibility on its first steps. The guesses here interpolate the
orientation (slerp) and the centre between the boundary poses with the speed profile the phase
needs (rest to rest, or rest to cruise and back), and give each node the rotor speeds whose
angular velocity is closest (least squares) to the one the interpolation asks for; the small
mismatch the model leaves is what the collocation defects then close. Deterministic: the same
problem gives the same guesses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..orientation import matrix_from_quaternion
from .rotor_path import qmul
from .transcription import Scaling


@dataclass(frozen=True)
class Boundary:
    """Scaled boundary poses of a problem: quaternions (w, x, y, z) and centres / ρ."""

    q_start: NDArray[np.float64]
    p_start: NDArray[np.float64]
    q_goal: NDArray[np.float64]
    p_goal: NDArray[np.float64]

    def vector(self, turns: int) -> NDArray[np.float64]:
        return np.concatenate([self.q_start, self.p_start, self.q_goal, self.p_goal, [turns]])


def _slerp(q0: NDArray, q1: NDArray, s: NDArray) -> NDArray[np.float64]:
    if float(q0 @ q1) < 0.0:
        q1 = -q1
    d = min(1.0, max(-1.0, float(q0 @ q1)))
    th = math.acos(d)
    if th < 1e-9:
        return np.tile(q0, (s.size, 1))
    return (np.sin((1 - s) * th)[:, None] * q0 + np.sin(s * th)[:, None] * q1) / math.sin(th)


def _speeds_for(q: NDArray, omega: NDArray, scaling: Scaling) -> NDArray[np.float64]:
    """Scaled rotor speeds whose angular velocity ``−rate D [n1 n2] v`` is closest to ``omega``."""
    rot = matrix_from_quaternion(q)
    A = -scaling.rate * np.array([1.0, 1.0, scaling.k])[None, :, None] * rot[:, :, :2]
    v = np.stack([np.linalg.lstsq(A[i], omega[i], rcond=None)[0] for i in range(q.shape[0])])
    return np.clip(v, -1.0, 1.0)


def _axis_angle(axis: NDArray, angle: NDArray) -> NDArray[np.float64]:
    """Quaternions of rotations by ``angle`` (N,) about the unit ``axis`` (3,)."""
    h = 0.5 * np.asarray(angle, dtype=float)
    return np.concatenate([np.cos(h)[:, None], np.sin(h)[:, None] * axis[None, :]], axis=1)


def phase_guess(
    q0: NDArray,
    p0: NDArray,
    v0: NDArray,
    q1: NDArray,
    p1: NDArray,
    v1: NDArray,
    duration: float,
    grid: NDArray,
    scaling: Scaling,
    *,
    profile: str,
    lateral: float = 0.0,
) -> tuple[NDArray, NDArray, NDArray]:
    """Nodes (n + 1, 8), midpoints (n, 6) and scaled accelerations (n, 2) of one phase whose
    intervals are the fractions ``grid`` (n,) of ``duration``.

    The centre moves along the straight line from ``p0`` to ``p1`` (bent sideways by ``lateral``
    times its length, for a guess in another basin) with the speed profile ``profile``:
    ``"rest"`` (smooth step, rest to rest), ``"launch"`` (s = τ², rest to moving) or ``"land"``
    (s = 1 − (1 − τ)², moving to rest). The orientation rolls with it, without slip, about the
    horizontal axis across the line, and a slerp in that rolling frame carries the rest of the
    change from ``q0`` to ``q1``: the guess's orientation and centre agree with rolling, which a
    plain slerp (turning at most π while the centre rolls metres) does not.
    """  # fmt: skip

    def s_of(tau: NDArray) -> NDArray:
        if profile == "launch":
            return tau * tau
        if profile == "land":
            return 1 - (1 - tau) ** 2
        return tau * tau * (3 - 2 * tau)

    span = p1 - p0
    length = float(np.linalg.norm(span))
    d = span / length if length > 1e-12 else np.array([1.0, 0.0])
    axis = np.array([-d[1], d[0], 0.0])  # ω along it moves the centre along d (ṗ = (ω_y, −ω_x))
    # The goal orientation in the rolling frame: rolling by −length about the axis.
    q1_rolled = qmul(_axis_angle(axis, np.array([-length]))[0], q1)
    perp = np.array([-span[1], span[0]])
    tau_n = np.concatenate([[0.0], np.cumsum(grid)])
    tau_n[-1] = 1.0
    out = []
    for tau in (tau_n, 0.5 * (tau_n[1:] + tau_n[:-1])):
        s = s_of(tau)
        q = qmul(_axis_angle(axis, s * length), _slerp(q0, q1_rolled, s))
        p = p0 + s[:, None] * span + lateral * np.sin(np.pi * tau)[:, None] * perp
        out.append((q, p))
    (qn, pn), (qm, pm) = out
    # Angular velocity of the interpolation, ω = 2 q̇ q* (vector part), by central differences.
    t = duration * tau_n
    dq = np.gradient(qn, t, axis=0)
    conj = qn * np.array([1.0, -1.0, -1.0, -1.0])
    omega = 2.0 * qmul(dq, conj)[:, 1:]
    v = _speeds_for(qn, omega, scaling)
    v[0], v[-1] = v0, v1
    nodes = np.concatenate([qn, pn, v], axis=1)
    acc = np.diff(v, axis=0) / (np.diff(t)[:, None] * scaling.accel)
    return nodes, np.concatenate([qm, pm], axis=1), acc


def cruise_pose(
    direction: NDArray, boundary: Boundary
) -> tuple[list[NDArray[np.float64]], list[NDArray[np.float64]]]:
    """The junction orientations that cruise along ``direction`` with the contact point at the
    south pole (body z vertical) and the rotors on a diagonal (the fastest roll), best first, and
    their scaled rotor speed directions.

    A roll about the horizontal world axis ω̂ = (−d_y, d_x, 0) moves the centre along d; with
    ``R = Rz(γ)`` the rotor vector ``b`` must satisfy ``R b ∥ −ω̂``.
    """
    w_hat = np.array([-direction[1], direction[0], 0.0])
    cands = []
    for bx, by in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
        b = np.array([bx, by, 0.0]) / math.sqrt(2.0)
        # γ with Rz(γ) b = −ω̂.
        gamma = math.atan2(-w_hat[1], -w_hat[0]) - math.atan2(b[1], b[0])
        q = np.array([math.cos(gamma / 2), 0.0, 0.0, math.sin(gamma / 2)])
        cost = _distance(q, boundary.q_start) + _distance(q, boundary.q_goal)
        cands.append((cost, q, np.array([bx, by], dtype=float)))
    cands.sort(key=lambda c: c[0])
    return [c[1] for c in cands], [c[2] for c in cands]


def _distance(a: NDArray, b: NDArray) -> float:
    """Rotation angle between two unit quaternions."""
    return 2.0 * math.acos(min(1.0, abs(float(a @ b))))
