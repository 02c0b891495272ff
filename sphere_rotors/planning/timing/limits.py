"""The limits of time planning, one class per limit (as toppra's constraint classes are).

Along a path traced with timing ``t ↦ s(t)`` the rotor speeds are ``q̇ = q'(s) ṡ`` and the shell's
angular velocity (6) is ``ω = w(s) ṡ``, so ``ω̇ = w s̈ + w' ṡ²``: every limit is a constraint on
(s̈, ṡ²). Each class computes its own: the friction cone and the rotor torque are second-order
constraints ``a s̈ + b ṡ² ≤ g`` (rows of an LP), the rotor speed bounds ṡ² (as toppra's
velocity constraints do). Each also gives its demand/limit ratio along a timing and its demand
under a uniform slow-down, and the bound the minimum-time NLP
(:mod:`~sphere_rotors.planning.optimal`) scales by: the cone's :meth:`FrictionCone.roll_accel`,
the speed's :attr:`~RotorSpeedLimit.bound` q̇max, the torque's :attr:`~RotorTorqueLimit.accel`
A0 (its ``Scaling`` reads these, so each limit is declared here once). The numbers come from the
robot (its friction, ``ctrlrange``, ``forcerange``, gravity and rotor inertia), times the margins;
nothing here knows MuJoCo.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from ..params import ParameterError, RobotParams

#: Facets of the polygon inside the friction disc (conservative by 1 − cos(π/N) = 0.5 %).
CONE_FACETS = 32
#: Radius of the disc inscribed in that polygon over the friction disc's: the NLP bounds the
#: contact force by this disc, so that its plans fit the polygon.
DISC = math.cos(math.pi / CONE_FACETS)


@dataclass(frozen=True)
class PathRates:
    """Rates of a path per unit path speed ṡ (or their derivatives in s) at grid points.

    Attributes
    ----------
    q : (..., 2)
        Commanded rotor pair speeds q' (the plan's c).
    w : (..., 3)
        The shell's angular velocity in the world frame per unit ṡ (the robot's k and c).
    body : (..., 2)
        Rates about the rotor pairs' axes, n_i · w + q_i' (what the rotor torque accelerates).
    """

    q: NDArray[np.float64]
    w: NDArray[np.float64]
    body: NDArray[np.float64]

    #: Columns of the stacked array the solver evaluates and differentiates in one piece.
    COLUMNS: ClassVar[dict[str, slice]] = {"q": slice(0, 2), "w": slice(2, 5), "body": slice(5, 7)}

    @classmethod
    def of(cls, stacked: NDArray[np.float64]) -> PathRates:
        """The named views of a stacked array (..., 7) in :attr:`COLUMNS` order."""
        return cls(**{k: stacked[..., s] for k, s in cls.COLUMNS.items()})

    @staticmethod
    def stack(q: NDArray, w: NDArray, body: NDArray) -> NDArray[np.float64]:
        """The stacked array (..., 7) of the three rates."""
        return np.concatenate([q, w, body], axis=-1)

    def side(self, i: int) -> PathRates:
        """The rates from the left (0) or the right (1) of the grid points."""
        return PathRates(self.q[i], self.w[i], self.body[i])


Rows = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]


@dataclass(frozen=True)
class FrictionCone:
    """The contact stays in its friction cone: the centre accelerates by ``R (ω̇y, −ω̇x)``, so the
    horizontal contact force over the normal one is ``R |ω̇_h| / g ≤ margin · μ`` (a regular
    polygon of :data:`CONE_FACETS` facets inside the disc)."""

    mu: float
    margin: float
    R: float
    g: float
    name = "friction"
    #: Its margin is the option ``friction_margin``; its value in reports ``mu``.
    setting = "friction"
    value_key = "mu"
    #: A uniform slow-down by f divides an acceleration demand by f².
    order = 2

    @property
    def bound(self) -> float:
        return self.margin * self.mu

    @property
    def value(self) -> float:
        return self.mu

    @property
    def centre_accel(self) -> float:
        """The largest horizontal acceleration of the centre, ``margin μ g`` [m/s²] (the
        polygon's vertices)."""
        return self.bound * self.g

    def roll_accel(self, R: float) -> float:
        """The NLP's bound on the horizontal angular acceleration of a shell of radius ``R``,
        ``|ω̇_h| ≤ margin μ g / R · DISC`` [rad/s²] (the disc inscribed in the polygon)."""
        return self.centre_accel / R * DISC

    def rows(self, r: PathRates, s: PathRates) -> Rows:
        """``a s̈ + b ṡ² ≤ g``, one row per facet, at the grid points of rates ``r`` and slopes
        ``s`` (one side)."""
        ang = 2 * math.pi * np.arange(CONE_FACETS) / CONE_FACETS
        dirs = np.stack([np.cos(ang), np.sin(ang)], -1)  # (F, 2)
        # Centre acceleration / g = (R/g)(ω̇y, −ω̇x); its norm bounded by the polygon.
        acc_a = (self.R / self.g) * np.stack([r.w[:, 1], -r.w[:, 0]], -1)
        acc_b = (self.R / self.g) * np.stack([s.w[:, 1], -s.w[:, 0]], -1)
        g = np.full(CONE_FACETS, self.bound * DISC)
        return acc_a @ dirs.T, acc_b @ dirs.T, g

    def ratio(self, r: PathRates, s: PathRates, u: NDArray, x: NDArray) -> NDArray[np.float64]:
        """Demand / bound at the grid points for s̈ = ``u`` and ṡ² = ``x`` (one side)."""
        wd = r.w[:, 0:2] * u[:, None] + s.w[:, 0:2] * x[:, None]
        return self.R * np.hypot(wd[:, 0], wd[:, 1]) / self.g / self.bound

    def demand(self, q: NDArray, qd: NDArray, wd: NDArray, time_scale: float) -> float:
        """The largest ``R |ω̇_h| / g`` of a sampled motion played ``time_scale`` times slower."""
        s2 = time_scale * time_scale
        return float(self.R * np.hypot(wd[:, 0], wd[:, 1]).max() / self.g / s2)


@dataclass(frozen=True)
class RotorSpeedLimit:
    """Rotor pair speeds within ``margin · ctrlrange``: a bound on ṡ² (no acceleration term)."""

    ctrlrange: float
    margin: float
    name = "speed"
    setting = "speed"
    value_key = "ctrlrange"
    order = 1

    @property
    def bound(self) -> float:
        return self.margin * self.ctrlrange

    @property
    def value(self) -> float:
        return self.ctrlrange

    def squared_speed_bound(self, rates: PathRates) -> NDArray[np.float64]:
        """The largest ṡ² at each grid point (rates of both sides); no rotor motion, no bound
        (capped at 1e12 for the LP)."""
        qmax = np.abs(rates.q).max(axis=(0, 2))
        with np.errstate(divide="ignore", over="ignore"):
            xmax = np.where(qmax > 0, (self.bound / np.maximum(qmax, 1e-300)) ** 2, np.inf)
        return np.minimum(xmax, 1e12)

    def ratio(self, r: PathRates, s: PathRates, u: NDArray, x: NDArray) -> NDArray[np.float64]:
        return np.abs(r.q).max(axis=1) * np.sqrt(np.maximum(x, 0.0)) / self.bound

    def demand(self, q: NDArray, qd: NDArray, wd: NDArray, time_scale: float) -> float:
        """The largest |q̇| [rad/s] of a sampled motion played ``time_scale`` times slower."""
        return float(np.abs(q).max() / time_scale)


@dataclass(frozen=True)
class RotorTorqueLimit:
    """The rotor torque ``Jr |q̈_i + ω̇_i| ≤ margin · forcerange`` (``ω_i``: the shell's rate about
    the pair's axis, body frame): two-sided rows per pair."""

    forcerange: float
    margin: float
    Jr: float | None
    name = "torque"
    #: Its margin is ``force_margin`` and its demand the tendon ``force`` estimate.
    setting = "force"
    value_key = "forcerange"
    order = 2

    @property
    def bound(self) -> float:
        return self.margin * self.forcerange

    @property
    def value(self) -> float:
        return self.forcerange

    @property
    def accel(self) -> float:
        """``A0 = bound / Jr`` [rad/s²]: the rotor acceleration the torque allows (relative to the
        shell), the NLP's unit of acceleration."""
        if self.Jr is None or not self.Jr > 0:
            raise ParameterError(f"robot.Jr is {self.Jr}: the torque limit needs a positive "
                                 "rotor inertia")  # fmt: skip
        return self.bound / self.Jr

    def rows(self, r: PathRates, s: PathRates) -> Rows:
        """``± Jr (body' s̈ + body'' ṡ²) ≤ bound`` for both pairs (one side)."""
        if self.Jr is None:
            raise ParameterError("robot.Jr is unknown: the torque limit needs the rotor inertia")
        a = np.concatenate([sign * self.Jr * r.body for sign in (1.0, -1.0)], axis=1)
        b = np.concatenate([sign * self.Jr * s.body for sign in (1.0, -1.0)], axis=1)
        return a, b, np.full(4, self.bound)

    def ratio(self, r: PathRates, s: PathRates, u: NDArray, x: NDArray) -> NDArray[np.float64]:
        Jr = float(self.Jr or 0.0)
        tq = Jr * np.abs(r.body * u[:, None] + s.body * x[:, None]).max(axis=1)
        return tq / self.bound

    def demand(self, q: NDArray, qd: NDArray, wd: NDArray, time_scale: float) -> float:
        """``Jr (|q̈| + |ω̇|)`` [N m], an estimate of the tendon force, played ``time_scale``
        times slower."""
        s2 = time_scale * time_scale
        return float(float(self.Jr or 0.0) * (np.abs(qd).max() + np.linalg.norm(wd, axis=1).max())
                     / s2)  # fmt: skip


Limit = FrictionCone | RotorSpeedLimit | RotorTorqueLimit


@dataclass(frozen=True)
class TimeLimits:
    """The limits a time plan respects, with their margins applied, and the physical robot's
    parameters (R, k, c, Jr) that give the shell's angular velocity along the path.

    Iterating gives the limits in the order of :data:`LIMITS`.
    """

    friction: FrictionCone
    speed: RotorSpeedLimit
    torque: RotorTorqueLimit
    robot: RobotParams = field(repr=False)

    def __iter__(self) -> Iterator[Limit]:
        return iter((self.friction, self.speed, self.torque))

    @property
    def second_order(self) -> tuple[FrictionCone, RotorTorqueLimit]:
        """The limits that are rows of the LP (the speed limit bounds ṡ² instead)."""
        return self.friction, self.torque

    def rows(
        self,
        rates: PathRates,
        slopes: PathRates,
        only: tuple[FrictionCone | RotorTorqueLimit, ...] | None = None,
    ) -> Rows:
        """The rows of the second-order limits (or of ``only`` these), both sides of the grid
        points stacked: per side, the limits in order."""
        limits = self.second_order if only is None else only
        blocks = [lim.rows(rates.side(i), slopes.side(i)) for i in (0, 1) for lim in limits]
        a, b, g = (np.concatenate(parts, axis=-1) for parts in zip(*blocks, strict=True))
        return a, b, g


#: Limits in the order of the binding series.
LIMITS = ("friction", "speed", "torque")
