"""How long the receding loop's next stretch may be: its expected deviation per unit of motion.

A stretch of minimum-time parts (:func:`~sphere_rotors.simulation.closed_loop.steer_receding`)
is as many parts as keep ``ratio × planned motion`` within the budget ``step_margin ×
tracking_tolerance``, where ``ratio`` is the plant's deviation from the plan per unit of planned
motion (largest coordinate of each), as measured on the stretches before.
"""

from __future__ import annotations

from dataclasses import dataclass

#: Smallest deviation per unit of planned motion the receding loop assumes, and the factor by
#: which its estimate may fall per stretch (from its first guess, 1: an exact model's tiny
#: deviations halve the estimate, and double the stretch, at every stretch).
RATIO_FLOOR, RATIO_DECAY = 1e-3, 0.5
#: The next stretch, were the plant to deviate per unit of motion as in the worst of the last
#: ``RATIO_WINDOW`` measured stretches, deviates at most ``GATE_SHARE`` × the tracking gate
#: (see :class:`DeviationRate`).
RATIO_WINDOW, GATE_SHARE = 4, 0.8


@dataclass(frozen=True)
class DeviationRate:
    """The receding loop's expected deviation per unit of planned motion.

    The estimate is the last stretch's measurement (it rises at once to it) or half the one
    before, whichever is larger, so an exact model's stretches double at every stretch. But a
    wrong model's deviation per unit of motion depends on the direction moved (with the
    planner's k half the plant's: about 1 along a change of heading, which the plant makes
    twice as fast, below 0.1 along a roll), so one stretch that happened to turn little says
    little about the next: with the budget at half the tracking gate, one such stretch let the
    next deviate by the whole gate and more (``make closed-loop``'s k × 0.5 on μ = 0.5: 6e-3
    over 0.08 of motion, then 0.313 over 0.304, the gate 0.25). So the estimate is also never
    below ``guard`` × the largest measurement of the last ``window`` stretches, ``guard =
    budget / (GATE_SHARE × gate)``: were the plant to respond as in the worst of them, the next
    stretch would still deviate within :data:`GATE_SHARE` of the gate. Where the model is right
    every measurement is tiny and the guard never binds (``make closed-loop``'s 100 m case: the
    same stretches); where the deviation per unit of motion is steady (within 1/guard, 1.6 at
    the defaults, of its recent worst) it does not bind either.

    Attributes
    ----------
    guard : float
        ``budget / (GATE_SHARE × tracking gate)``: the least estimate per unit of the recent
        worst measurement (0: the last measurement alone, the rule until 2026-12-25).
    ratio : float
        The expected deviation per unit of planned motion (largest coordinate of each).
    recent : tuple
        The last measured ratios (at most ``window``), oldest first.
    window : int
        How many measurements the guard holds.
    """

    guard: float
    ratio: float = 1.0
    recent: tuple[float, ...] = ()
    window: int = RATIO_WINDOW

    def __post_init__(self) -> None:
        if self.window < 1:
            raise ValueError(f"window must be at least 1, got {self.window}")
        if not self.guard >= 0.0:
            raise ValueError(f"guard must be non-negative, got {self.guard}")

    @classmethod
    def of(cls, budget: float, gate: float) -> DeviationRate:
        """The first estimate of a loop whose stretches may deviate ``budget`` [rad, m] and
        whose tracking gate is ``gate``."""
        return cls(budget / (GATE_SHARE * gate))

    def after(self, worst: float, moved: float, floor: float) -> DeviationRate:
        """The estimate after a stretch that planned ``moved`` and deviated ``worst`` from its
        plan on the way; unchanged when ``moved`` is not above ``floor`` (the deviation is then
        the estimate's noise, not the model's error)."""
        if moved <= floor:
            return self
        last = worst / moved
        recent = (*self.recent, last)[-self.window :]
        ratio = max(last, self.guard * max(recent), RATIO_DECAY * self.ratio, RATIO_FLOOR)
        return DeviationRate(self.guard, ratio, recent, self.window)

    def exceeds(self, motion: float, budget: float) -> bool:
        """Whether ``motion`` of planned motion is expected to deviate beyond ``budget``."""
        return self.ratio * motion > budget
