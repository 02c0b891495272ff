"""What a played motion asks of each of the robot's limits, sample by sample, against the limit
itself (not the margin a time plan keeps): the cause a failed run's report names.

Along a played motion with rotor pair speeds ``q̇(t)`` and the shell's angular velocity
``ω(t) = −c diag(1, 1, k)(q̇1 n1 + q̇2 n2)`` of (6), the three limits of
:mod:`~sphere_rotors.planning.timing.limits` ask for

- the friction demand ``R |ω̇_h| / g`` (horizontal over normal contact force) against μ;
- the rotor pair speed ``|q̇_i|`` against the actuators' ``ctrlrange`` [rad/s];
- the rotor pair torque ``Jr |q̈_i + ω̇_i|`` (``ω_i = n_i · ω``, the shell's rate about the pair's
  axis: what the servo must supply to make the rotor follow) against ``forcerange`` [N m].

These are the per-sample forms of the rows the time-optimal law respects; the uniform law's
estimate (:func:`~sphere_rotors.planning.timing.uniform.plan_demand`) bounds the torque by
``Jr (max |q̈| + max |ω̇|)``, which is never smaller.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from ..model import angular_velocity
from ..orientation import orientation_matrix
from ..results import Figure, figures_dict
from .limits import TimeLimits

#: How each limit is named in a report: (quantity, unit, the robot's value's name).
QUANTITIES: dict[str, tuple[str, str, str]] = {
    "friction": ("friction demand R|ω̇_h|/g", "", "μ"),
    "speed": ("speed", "rad/s", "ctrlrange"),
    "torque": ("torque Jr|q̈ + ω̇|", "N m", "forcerange"),
}
_PAIRS = ("x", "y")


@dataclass(frozen=True)
class LimitUse:
    """The largest demand of a played motion on one limit, and when it went beyond the limit.

    Attributes
    ----------
    limit : str
        ``friction``, ``speed`` or ``torque`` (:data:`~sphere_rotors.planning.timing.limits.LIMITS`).
    pair : str
        The rotor pair (``x`` or ``y``) of a speed or torque peak; empty for friction.
    peak : float
        The largest demand (unit :attr:`unit`).
    at : float
        When it happens [s of played time].
    allowed : float
        The robot's limit itself: μ, ``ctrlrange`` or ``forcerange``.
    bound : float
        The margin's share of it that a time plan keeps to (``margin × allowed``).
    first_over : float or None
        First time the demand exceeds ``allowed`` [s]; None when it never does.
    seconds_over : float
        How long the demand exceeds ``allowed`` [s].
    """

    limit: str
    pair: str
    peak: float
    at: float
    allowed: float
    bound: float
    first_over: float | None
    seconds_over: float

    @property
    def exceeded(self) -> bool:
        """The motion asks for more than the robot has."""
        return self.first_over is not None

    @property
    def unit(self) -> str:
        return QUANTITIES[self.limit][1]

    def sentence(self) -> str:
        """The limit in one sentence, e.g. ``rotor pair x torque Jr|q̈ + ω̇| 42.2 N m asked
        against the 38 allowed (forcerange) at t = 10.726 s, beyond it from t = 9.977 s for
        0.783 s``."""
        quantity, unit, name = QUANTITIES[self.limit]
        who = f"rotor pair {self.pair} {quantity}" if self.pair else quantity
        u = f" {unit}" if unit else ""
        text = (f"{who} {self.peak:.3g}{u} asked against the {self.allowed:.3g}{u} allowed "
                f"({name}) at t = {self.at:.3f} s")  # fmt: skip
        if self.first_over is not None:
            text += f", beyond it from t = {self.first_over:.3f} s for {self.seconds_over:.3g} s"
        return text

    @property
    def text(self) -> str:
        """:meth:`sentence`."""
        return self.sentence()

    FIGURES: ClassVar[tuple[Figure, ...]] = (
        Figure("limit", help="friction, speed or torque"),
        Figure("pair", help="the rotor pair of a speed or torque peak"),
        Figure("peak", help="the largest demand (in unit)"),
        Figure("at", "s", "when it happens, in played time"),
        Figure("allowed", help="the robot's limit itself: μ, ctrlrange or forcerange (in unit)"),
        Figure("bound", help="the margin's share of it a time plan keeps to (in unit)"),
        Figure("first_over", "s", "first time the demand exceeds allowed (None: never)"),
        Figure("seconds_over", "s", "how long the demand exceeds allowed"),
        Figure("unit", help="unit of peak, allowed and bound"),
        Figure("exceeded", help="the motion asks for more than the robot has"),
        Figure("text", help="the limit in one sentence"),
    )

    def to_dict(self) -> dict:
        """JSON-ready (:data:`FIGURES`), with the unit and the sentence."""
        return figures_dict(self)


def _use(limit: str, t: NDArray, values: NDArray, allowed: float, bound: float,
         step: float) -> LimitUse:  # fmt: skip
    """The :class:`LimitUse` of per-sample ``values`` (N,) or (N, 2) (one column per pair)."""
    v = values if values.ndim == 2 else values[:, None]
    i, j = np.unravel_index(int(np.argmax(v)), v.shape)
    over = (v > allowed).any(axis=1)
    first = float(t[int(np.argmax(over))]) if over.any() else None
    return LimitUse(limit=limit, pair=_PAIRS[j] if values.ndim == 2 else "",
                    peak=float(v[i, j]), at=float(t[i]), allowed=float(allowed),
                    bound=float(bound), first_over=first,
                    seconds_over=float(over.sum() * step))  # fmt: skip


def limit_use(
    t: NDArray[np.float64],
    state: NDArray[np.float64],
    rotor_speeds: NDArray[np.float64],
    limits: TimeLimits,
) -> tuple[LimitUse, ...]:
    """What a played motion asks of each limit (in the order friction, speed, torque).

    Parameters
    ----------
    t : (N,)
        Played times [s], uniformly spaced (N ≥ 2).
    state : (N, 5)
        The planned state (ϑ, ϕ, ψ, x, y) at those times.
    rotor_speeds : (N, 2)
        The commanded rotor pair speeds at those times [rad/s of played time].
    limits : TimeLimits
        The robot's limits; ``limits.robot`` (the physical robot's R, k, c, Jr) gives ω.
    """
    if t.shape[0] < 2:
        return ()
    step = float(t[1] - t[0])
    rot = orientation_matrix(state[:, 0], state[:, 1], state[:, 2])
    w = angular_velocity(rot, rotor_speeds, limits.robot)
    wd = np.gradient(w, step, axis=0)
    fr, sp, tq = limits.friction, limits.speed, limits.torque
    friction = fr.R * np.hypot(wd[:, 0], wd[:, 1]) / fr.g
    # The rate the servo accelerates: the rotor's own plus the shell's about the pair's axis.
    body = np.einsum("nji,nj->ni", rot, w)[:, :2] + rotor_speeds
    torque = float(tq.Jr or 0.0) * np.abs(np.gradient(body, step, axis=0))
    return (
        _use("friction", t, friction, fr.mu, fr.bound, step),
        _use("speed", t, np.abs(rotor_speeds), sp.ctrlrange, sp.bound, step),
        _use("torque", t, torque, tq.forcerange, tq.bound, step),
    )
