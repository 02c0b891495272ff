"""The controller interface, and a re-planning controller behind it.

State order (ϑ, ϕ, ψ, x, y); rotor pair speeds (q̇1, q̇2) in rad/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..planning.optimal.motion import MotionOptions
from ..planning.optimal.replan import (
    ReplanError,
    ReplanOptions,
    ReplanResult,
    plan_of,
    replan,
    shifted_guess,
)
from ..planning.params import RobotParams
from ..planning.plan import Plan
from ..planning.results import Ended
from ..planning.state import check_state
from ..planning.timing.limits import TimeLimits


@dataclass(frozen=True)
class Measurement:
    """What the controller is told at one step.

    Attributes
    ----------
    state : tuple of 5 floats
        The estimated shell state (ϑ, ϕ, ψ, x, y).
    speeds : tuple of 2 floats
        The measured rotor pair speeds q̇1, q̇2 [rad/s].
    quaternion : tuple of 4 floats, optional
        The estimated shell orientation (w, x, y, z) the state was read from (chart-free
        feedback uses it; default: from ``state``).
    angles : tuple of 2 floats, optional
        The rotor pairs' angles [rad] (the encoders). With them a controller knows its
        integrating servos' set-point error (the integral of its commands less the angle).
    """

    state: tuple[float, ...]
    speeds: tuple[float, float]
    quaternion: tuple[float, ...] | None = None
    angles: tuple[float, float] | None = None


@runtime_checkable
class Controller(Protocol):
    """A controller: one call per control period.

    ``step(measurement, time)`` returns the rotor pair speed command (shape (2,), rad/s) to hold
    until the next call. ``time`` is the controller's clock [s] (monotonic, the measurement's
    time). A controller may keep state between calls (its current plan); it must not block on
    anything but its own computation, and it knows nothing of the plant (no MuJoCo).
    """

    def step(self, measurement: Measurement, time: float) -> NDArray[np.float64]: ...


@dataclass(frozen=True)
class ReplanLog(Ended):
    """One re-plan of :class:`ReplanController`: how it ended
    (:class:`~sphere_rotors.planning.results.Ended`; the message says why its plan was not
    taken), when, its cost, whether it was warm-started and whether its plan was taken."""

    time: float
    cpu_seconds: float
    iterations: int
    warm: bool
    taken: bool


@dataclass
class ReplanController:
    """Re-plans from the measurement every ``period`` seconds and commands the current plan.

    Each re-plan is the minimum-time motion from the measured moving state to rest at ``goal``
    (:func:`~sphere_rotors.planning.optimal.replan.replan`), warm-started from the last one
    shifted to the measurement's time. A re-plan that fails or runs over its budget leaves the
    current plan running (its log says so). Within ``settle`` seconds of the current plan's end
    it stops re-planning and plays the plan out (a re-plan of a few milliseconds is
    ill-conditioned). A re-plan that fails waits a period like any other, and the next one starts
    cold. Between re-plans the command is the plan's rotor speeds in the middle of the coming
    control period ``hold`` (what a zero-order hold of linear speeds should be given: its mean
    over the period); after the plan's end, rest. With no plan yet the measured speeds are held
    (no torque step).

    Not yet (issue 33): the compute time is not charged as latency (a new plan takes effect at
    the measurement's time), and there is no feedback between re-plans.
    """

    goal: tuple[float, ...]
    params: RobotParams
    limits: TimeLimits
    options: ReplanOptions = field(default_factory=ReplanOptions)
    motion: MotionOptions = field(default_factory=MotionOptions)
    period: float = 0.1
    settle: float = 0.3
    hold: float = 0.01
    log: list[ReplanLog] = field(default_factory=list)
    _plan: Plan | None = field(default=None, repr=False)
    _t0: float = field(default=0.0, repr=False)
    _last: ReplanResult | None = field(default=None, repr=False)
    _last_time: float = field(default=-math.inf, repr=False)
    _tried: float = field(default=-math.inf, repr=False)
    _cold_next: bool = field(default=False, repr=False)

    def __post_init__(self) -> None:
        self.goal = tuple(map(float, check_state("goal", self.goal)))
        for name in ("period", "settle", "hold"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not v > 0 or v == math.inf:
                raise ReplanError(f"{name} must be a positive number of seconds, got {v!r}")

    @property
    def plan(self) -> Plan | None:
        """The plan being commanded (None before the first successful re-plan)."""
        return self._plan

    def _due(self, time: float) -> bool:
        if time - self._tried < self.period - 1e-9:
            return False
        return self._plan is None or time - self._t0 <= self._plan.duration - self.settle

    def step(self, measurement: Measurement, time: float) -> NDArray[np.float64]:
        """The rotor speed command for ``time`` (re-planning first when one is due)."""
        x = check_state("measurement", measurement.state)
        q = np.asarray(measurement.speeds, dtype=float)
        if self._due(time):
            self._replan(x, q, time)
        if self._plan is None:
            return q.copy()
        t = time - self._t0 + 0.5 * self.hold
        if t >= self._plan.duration:
            return np.zeros(2)
        return self._plan.rotor_speeds(np.array([t]), self.params.c)[0]

    def _replan(self, x: NDArray[np.float64], q: ArrayLike, time: float) -> None:
        guess = None
        last, self._tried = self._last, time
        if (
            not self._cold_next
            and last is not None
            and 0.0 <= time - self._last_time < last.duration
        ):
            guess = shifted_guess(last, time - self._last_time, x, q)
        res = replan(x, q, self.goal, self.params, self.limits, self.options, guess=guess,
                     motion=self.motion)  # fmt: skip
        taken, why = False, res.message
        if res.converged:
            plan, reason = plan_of(res, self.params, self.limits, self.motion)
            if plan is not None:
                self._plan, self._t0, taken = plan, time, True
                self._last, self._last_time = res, time
            else:
                why = reason
        self._cold_next = not taken
        self.log.append(ReplanLog(time=time, status=res.status, cpu_seconds=res.cpu_seconds,
                                  iterations=res.iterations, warm=res.warm, taken=taken,
                                  message=why))  # fmt: skip
