"""The uniform law: the plan slowed down by one factor, the smallest candidate that fits the
limits, from an estimate of what the plan asks of the robot."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model import angular_velocity
from ..orientation import orientation_matrix
from ..plan import Plan, PlanSample
from .limits import TimeLimits

#: Candidate factors of the uniform law (the smallest that fits is taken).
TIME_SCALES = (1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0)
#: Plan-time step of the demand estimate of the uniform law [s].
DEMAND_STEP = 2e-3


def demand_of(
    s: PlanSample | None, step: float, plan: Plan, limits: TimeLimits, time_scale: float
) -> dict:
    """What the plan samples ``s`` (uniform plan-time ``step``) played at ``time_scale`` ask of
    the robot (see :func:`plan_demand`), with the robot's values of the limits."""
    out = {lim.value_key: lim.value for lim in limits}
    if s is None or s.t.shape[0] < 2:
        return out | {lim.setting: 0.0 for lim in limits}
    rot = orientation_matrix(s.state[:, 0], s.state[:, 1], s.state[:, 2])
    w = angular_velocity(rot, s.rotor_speeds, plan.params)
    wd = np.gradient(w, step, axis=0)
    qd = np.gradient(s.rotor_speeds, step, axis=0)
    return out | {lim.setting: lim.demand(s.rotor_speeds, qd, wd, time_scale) for lim in limits}


def plan_demand(plan: Plan, limits: TimeLimits, time_scale: float = 1.0) -> dict:
    """What the plan played at ``time_scale`` asks of the robot, on a plan-time grid of
    :data:`DEMAND_STEP`.

    ``friction``: the largest ``R |ω̇_h| / g`` (the horizontal contact force over the weight);
    ``speed``: the largest |q̇| [rad/s]; ``force``: ``Jr (|q̈| + |ω̇|)`` [N m], an estimate of the
    tendon force. ω is the reduced model's with the plan's own parameters.
    """
    if plan.duration <= 0:
        return demand_of(None, DEMAND_STEP, plan, limits, time_scale)
    t = np.arange(0.0, plan.duration + DEMAND_STEP, DEMAND_STEP)
    return demand_of(plan.sample(t), DEMAND_STEP, plan, limits, time_scale)


@dataclass(frozen=True)
class UniformChoice:
    """The uniform slow-down factor: the smallest of :data:`TIME_SCALES` that fits.

    Attributes
    ----------
    scale : float
        The smallest candidate that fits, or the largest candidate when none does.
    fits : bool
        Whether ``scale`` fits every limit.
    needed : float
        The smallest factor that fits (continuous), from the estimated demand.
    binding : str
        The limit that needs ``needed`` (:data:`LIMITS`).
    factors : dict
        Factor needed by each limit alone.
    """

    scale: float
    fits: bool
    needed: float
    binding: str
    factors: dict[str, float]

    @property
    def message(self) -> str:
        if self.fits:
            return f"uniform factor {self.scale:g} fits ({self.binding} binds at {self.needed:.3g})"
        return (
            f"no uniform factor up to {self.scale:g} fits: {self.binding} needs {self.needed:.3g}"
        )


def uniform_choice(
    plan: Plan, limits: TimeLimits, *, candidates: tuple[float, ...] | None = None
) -> UniformChoice:
    """The uniform time scale from the demand estimate of :func:`plan_demand`: speeds scale
    with ``1/f``, accelerations (friction, torque) with ``1/f²``."""
    cands = TIME_SCALES if candidates is None else tuple(candidates)
    d = plan_demand(plan, limits, 1.0)
    factors = {lim.name: _factor(d[lim.setting] / lim.bound, lim.order) for lim in limits}
    binding = max(factors, key=factors.__getitem__)
    needed = factors[binding]
    for s in cands:
        if s >= needed * (1 - 1e-12):
            return UniformChoice(float(s), True, needed, binding, factors)
    return UniformChoice(float(cands[-1]), False, needed, binding, factors)


def _factor(ratio: float, order: int) -> float:
    """The slow-down that brings a demand/bound ``ratio`` of the given order in 1/f to 1."""
    return math.sqrt(ratio) if order == 2 else ratio
