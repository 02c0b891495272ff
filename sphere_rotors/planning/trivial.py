"""Trivial manoeuvres (Appendix): rolling along the geodesic through the south pole.

Rolling about a horizontal axis that lies in the rotors' plane moves the contact point on the sphere
along a great circle through the south pole and the contact point on the plane along a straight
line. The motion is pure rolling (ωz = 0) and dynamically realisable (n3 · J ω = 0), with the rotor
speeds (68)-(69) ``q̇ = −(α̇ / c) (cos β, sin β)``, where (cos β, sin β, 0) is the rolling axis in
the shell frame. Everything here is closed form: orientation ``R(t) = R0 Rot(a, α(t))``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .model import inputs_from_rotor_speeds
from .orientation import contact_angles_from_matrix, contact_point_on_sphere, orientation_matrix
from .params import RobotParams
from .state import unwrap_angles

_TABLE = 257  # samples used to unwrap ϑ and ψ continuously along the roll


def _rot(axis: NDArray[np.float64], angle: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rodrigues formula (58), broadcast over ``angle``: shape (..., 3, 3)."""
    a = np.asarray(angle, dtype=float)[..., None, None]
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(a) * K + (1.0 - np.cos(a)) * (K @ K)


def rolling_axis_to_south_pole(theta: float, phi: float) -> tuple[NDArray[np.float64], float]:
    """Shell-frame axis a = (cos β, sin β, 0) and angle α that roll the contact point (ϑ, ϕ) to
    the south pole, eqs. (61)-(62): cos α = cos ϑ cos ϕ, (cos β, sin β) ∝ (sin ϕ, sin ϑ cos ϕ).

    Rolling by +α about a carries the contact point to the south pole.
    """
    c = contact_point_on_sphere(theta, phi)
    alpha = math.acos(max(-1.0, min(1.0, -float(c[2]))))
    # a ∝ p × c with p = (0, 0, −1) the south pole: (c_y, −c_x, 0) = (sin ϕ, sin ϑ cos ϕ, 0).
    h = math.hypot(c[0], c[1])
    if h < 1e-15:
        return np.array([1.0, 0.0, 0.0]), alpha  # at a pole: any axis in the rotor plane
    return np.array([c[1] / h, -c[0] / h, 0.0]), alpha


@dataclass(frozen=True)
class GeodesicRoll:
    """A roll by ``angle`` about the shell-frame ``axis`` at constant rate over ``duration``.

    Attributes
    ----------
    start : tuple
        Start state (ϑ, ϕ, ψ, x, y).
    axis : ndarray
        Rolling axis in the shell frame, (cos β, sin β, 0).
    angle : float
        Signed rolling angle α [rad].
    duration : float
        Nominal duration [s] (constant rolling rate α/duration).
    R : float
        Radius of the sphere.
    """

    kind: str
    start: tuple[float, ...]
    axis: NDArray[np.float64] = field(repr=False)
    angle: float
    duration: float
    R: float
    _table: NDArray[np.float64] = field(repr=False, compare=False, init=False)

    def __post_init__(self) -> None:
        s = np.linspace(0.0, 1.0, _TABLE)
        ang = contact_angles_from_matrix(self._rotation(s * self.duration))
        # Continuous along the roll, on the start's branch.
        object.__setattr__(self, "_table", unwrap_angles(ang, reference=self.start))

    @property
    def rate(self) -> float:
        return self.angle / self.duration

    @property
    def _r0(self) -> NDArray[np.float64]:
        return orientation_matrix(*self.start[:3])

    @property
    def world_axis(self) -> NDArray[np.float64]:
        """The (horizontal) rolling axis in the base frame."""
        return self._r0 @ self.axis

    def _rotation(self, t: ArrayLike) -> NDArray[np.float64]:
        alpha = self.rate * np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        return self._r0 @ _rot(self.axis, alpha)

    def pose(self, t: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Orientation (..., 3, 3) and centre position (..., 2) at local time t."""
        tt = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        aw = self.world_axis
        # Centre velocity ω × (R e_z) with ω = α̇ a_w: R α̇ (a_wy, −a_wx).
        d = self.R * self.rate * tt
        xy = np.asarray(self.start[3:5]) + np.stack([d * aw[1], -d * aw[0]], -1)
        return self._rotation(tt), xy

    def state(self, t: ArrayLike) -> NDArray[np.float64]:
        """State (..., 5) at local time t, with ϑ and ψ continuous along the roll."""
        t = np.asarray(t, dtype=float)
        rot, xy = self.pose(t)
        s = np.clip(t / self.duration, 0.0, 1.0)
        grid = np.linspace(0.0, 1.0, _TABLE)
        ref = np.stack([np.interp(s, grid, self._table[:, j]) for j in range(3)], -1)
        ang = contact_angles_from_matrix(rot, reference=ref)
        return np.concatenate([ang, xy], axis=-1)

    def rotor_speeds(self, t: ArrayLike, c: float) -> NDArray[np.float64]:
        """Rotor pair speeds (68)-(69): q̇ = −(α̇/c)(cos β, sin β), constant along the roll."""
        t = np.asarray(t, dtype=float)
        q = -(self.rate / c) * self.axis[:2]
        return np.broadcast_to(q, (*t.shape, 2)).copy()

    def inputs(self, t: ArrayLike) -> NDArray[np.float64]:
        """u = (ϑ̇, ϕ̇) along the roll (independent of c; undefined at ϕ = ±π/2)."""
        return inputs_from_rotor_speeds(self.state(t), self.rotor_speeds(t, 1.0), 1.0)

    @property
    def end(self) -> NDArray[np.float64]:
        return self.state(self.duration)


def _duration(angle: float, rate: float) -> float:
    return max(abs(angle) / rate, 1e-9)


def roll_to_south_pole(state: ArrayLike, params: RobotParams, *, rate: float) -> GeodesicRoll:
    """First trivial manoeuvre: nullify ϑ and ϕ from ``state`` along the geodesic, at mean
    rolling rate ``rate`` [rad/s]."""
    s = np.asarray(state, dtype=float)
    axis, alpha = rolling_axis_to_south_pole(s[0], s[1])
    return GeodesicRoll(
        "trivial_start", tuple(map(float, s)), axis, alpha, _duration(alpha, rate), params.R
    )


def roll_from_south_pole(
    state: ArrayLike, goal: ArrayLike, params: RobotParams, *, rate: float
) -> GeodesicRoll:
    """Second trivial manoeuvre: from ``state`` (ϑ = ϕ = 0) roll to the goal's ϑf, ϕf.

    It is the reverse of the roll that takes the goal to the south pole: same shell-frame axis,
    opposite angle. It lands exactly on ``goal`` when ``state`` is the image of the goal under
    that roll (see :func:`south_pole_image`); otherwise the offset is carried along exactly.
    """
    g = np.asarray(goal, dtype=float)
    axis, alpha = rolling_axis_to_south_pole(g[0], g[1])
    s = tuple(map(float, np.asarray(state, dtype=float)))
    return GeodesicRoll("trivial_end", s, axis, -alpha, _duration(alpha, rate), params.R)


def pole_target_xy(goal: ArrayLike, psi: float, params: RobotParams) -> NDArray[np.float64]:
    """(x, y) of the south-pole state (0, 0, ψ, x, y) from which the second trivial manoeuvre
    lands on the goal's (x, y): the roll's displacement depends on the heading ψ it starts with,
    eqs. (64)-(65) with ψ0 = ψ."""
    g = np.asarray(goal, dtype=float)
    pole = np.array([0.0, 0.0, float(psi), 0.0, 0.0])
    return g[3:5] - roll_from_south_pole(pole, g, params, rate=1.0).end[3:5]


def south_pole_image(
    goal: ArrayLike, params: RobotParams, *, towards: ArrayLike | None = None
) -> NDArray[np.float64]:
    """The state (0, 0, ψ0, x0, y0) from which the second trivial manoeuvre reaches ``goal``,
    eqs. (60)-(65) computed by rolling the goal to the south pole.

    Parameters
    ----------
    goal : array_like
        State (ϑ, ϕ, ψ, x, y).
    params : RobotParams
    towards : array_like, optional
        A point (x, y). When the contact point is in the upper hemisphere (α > π/2 in (61)),
        the roll the other way round the same great circle (by α − 2π: the same orientation,
        the centre 2πR further back) is taken if its image is nearer ``towards``. The geodesic
        flips direction as the contact point crosses the north pole, so the plain image jumps by
        2πR there; with ``towards`` the image is the one on the side of ``towards``.
    """
    roll = roll_to_south_pole(goal, params, rate=1.0)
    image = roll.end
    if towards is None or roll.angle <= 0.5 * math.pi:
        return image
    moved = image[3:5] - np.asarray(roll.start[3:5])  # R α along the rolling direction
    other = image[3:5] - 2.0 * math.pi * params.R * moved / np.linalg.norm(moved)
    aim = np.asarray(towards, dtype=float)
    if np.linalg.norm(other - aim) < np.linalg.norm(image[3:5] - aim):
        image[3:5] = other
    return image
