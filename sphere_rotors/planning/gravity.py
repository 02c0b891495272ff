"""A displaced centre of mass: where the robot can rest, and how long it can hold elsewhere.

With the robot's centre of mass at ``d`` from the sphere's centre (shell frame, ``[robot]
com_offset``), gravity exerts the torque ``τ = (R d) × (−m g e3)`` about the contact point
(``R`` the orientation ``[n1 | n2 | n3]``, eqs. (1)-(3)): the angular momentum about it is no
longer conserved, as the paper's momentum integral (6) assumes, but changes at that rate.

**Rest set.** The torque vanishes where the centre of mass lies straight below the centre (or
above it, unstably). The direction straight down, seen from the shell, is the contact point's:
``c(ϑ, ϕ)/R = (−sin ϑ cos ϕ, sin ϕ, −cos ϑ cos ϕ)`` (:func:`~.orientation.contact_point_on_sphere`),
so at rest ``d/|d| = c(ϑ, ϕ)/R`` fixes (ϑ, ϕ); ψ, x and y stay free (:func:`rest_attitude`).

**Holding elsewhere.** Off the rest set the horizontal torque ``m g |d_h|`` (``d_h`` the
horizontal part of ``R d``) must be met by the rotors' angular momentum changing at that rate;
a rotor pair of axial inertia Jr stores at most ``Jr q̇max``, so a pose is held for at most
``Jr q̇max / (m g |d_h|)`` seconds from rotors at rest; with ``|d|`` for ``|d_h|`` that bound
is the shortest over all poses (:func:`hold_time`). The rotors' momentum lies in the
plane of n1 and n2 (no rotor turns about n3), so they take the torque only where it lies in that
plane: where ``n3 · τ ≠ 0`` (:func:`unheld_torque`) no rotor motion keeps the shell at rest, and
the hold time is an upper bound only (docs/guide/gravity.md).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .angles import nearest_branch
from .orientation import orientation_matrix
from .params import ParameterError, check_positive

#: Standard gravity [m/s²] (MuJoCo's default, the shipped scene's).
G = 9.81


def _offset(d: ArrayLike) -> NDArray[np.float64]:
    v = np.asarray(d, dtype=float)
    if v.shape != (3,) or not np.isfinite(v).all():
        raise ParameterError(f"com_offset must be 3 finite numbers, got {d!r}")
    return v


def rest_attitude(d: ArrayLike, *, reference: float = 0.0) -> tuple[float, float]:
    """The (ϑ, ϕ) at which a robot whose centre of mass is at ``d`` (shell frame) rests: the
    centre of mass straight below the centre, ``d/|d| = c(ϑ, ϕ)/R``.

    Parameters
    ----------
    d : array_like, shape (3,)
        Centre-of-mass offset [m]; it must not be zero (then every attitude is a rest).
    reference : float
        ϑ is returned in the 2π branch nearest to it.

    Returns
    -------
    (float, float)
        ϑ and ϕ [rad], ϕ in [−π/2, π/2] (at ϕ = ±π/2, d along ±n2, ϑ is not defined and 0 is
        returned).
    """
    v = _offset(d)
    n = float(np.linalg.norm(v))
    if n == 0.0:
        raise ParameterError("com_offset is zero: every attitude is at rest")
    u = v / n
    phi = math.asin(max(-1.0, min(1.0, float(u[1]))))
    theta = math.atan2(-float(u[0]), -float(u[2])) if math.hypot(u[0], u[2]) > 1e-15 else 0.0
    return float(nearest_branch(theta, reference)), phi


def gravity_torque(state: ArrayLike, d: ArrayLike, mass: float,
                   g: float = G) -> NDArray[np.float64]:  # fmt: skip
    """The gravity torque about the contact point at ``state`` (ϑ, ϕ, ψ, ...): ``(R d) ×
    (−m g e3)``, world frame [N m]; zero on the rest set."""
    s = np.asarray(state, dtype=float)
    rd = orientation_matrix(s[0], s[1], s[2]) @ _offset(d)
    m, gg = check_positive("mass", mass), check_positive("g", g)
    return np.asarray(np.cross(rd, [0.0, 0.0, -m * gg]), dtype=float)


def unheld_torque(state: ArrayLike, d: ArrayLike, mass: float, g: float = G) -> float:
    """``n3 · τ`` at ``state`` [N m]: the part of the gravity torque about the contact point that
    no rotor acceleration can balance (the rotors' momentum ``Jr (q̇1 n1 + q̇2 n2)`` has no n3
    part). Zero at a level pose (n3 vertical), for an offset along n3, and on the rest set; a
    pose can be held at rest only where it is zero."""
    s = np.asarray(state, dtype=float)
    rot = orientation_matrix(s[0], s[1], s[2])
    return float(rot[:, 2] @ gravity_torque(s, d, mass, g))


def hold_time(d: ArrayLike, mass: float, Jr: float, rotor_speed_max: float, *,
              state: ArrayLike | None = None, g: float = G) -> float:  # fmt: skip
    """How long the rotors, from rest, can balance the gravity torque: ``Jr q̇max / |τ|``, an
    upper bound (the pose is held exactly only where :func:`unheld_torque` is zero).

    Parameters
    ----------
    d : array_like, shape (3,)
        Centre-of-mass offset, shell frame [m].
    mass : float
        Total mass m [kg].
    Jr : float
        Axial inertia of one rotor pair [kg m²].
    rotor_speed_max : float
        Largest rotor speed q̇max [rad/s].
    state : array_like, optional
        The pose to hold (ϑ, ϕ, ψ, ...): ``|τ| = m g |d_h|`` there (inf on the rest set).
        None: the issue's bound ``Jr q̇max / (m g |d|)``, the shortest over all poses.
    g : float
        Gravity [m/s²].

    Returns
    -------
    float
        Seconds (inf for a zero offset or torque).
    """
    v = _offset(d)
    store = check_positive("Jr", Jr) * check_positive("rotor_speed_max", rotor_speed_max)
    m, gg = check_positive("mass", mass), check_positive("g", g)
    if state is None:
        torque = m * gg * float(np.linalg.norm(v))
    else:
        torque = float(np.linalg.norm(gravity_torque(state, v, m, gg)))
    return math.inf if torque == 0.0 else store / torque
