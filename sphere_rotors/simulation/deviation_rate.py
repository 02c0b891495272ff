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
#: The estimate is never below the largest deviation per unit of motion of this many of the last
#: measured stretches (see :class:`DeviationRate`).
RATIO_WINDOW = 3


@dataclass(frozen=True)
class DeviationRate:
    """The receding loop's expected deviation per unit of planned motion.

    A wrong model's deviation per unit of motion depends on the direction moved (with the
    planner's k half the plant's: about 1 along a change of heading, which the plant makes
    twice as fast, and below 0.1 along a roll), so one stretch that happened to turn little
    says nothing about the next. Estimated from the last stretch alone (``window = 1``, the
    rule until 2026-12-25), with the budget at half the tracking gate, one such stretch halved
    the estimate and let the next deviate by twice the budget, the whole gate (``make
    closed-loop``'s k × 0.5 on μ = 0.5: 6e-3 over 0.08 of motion, then 0.313 over 0.304, the
    gate 0.25). So the estimate is the largest of the last ``window`` measurements: the next
    stretch deviates within the budget if the plant responds as in the worst of them, within
    the gate if up to twice as badly, and only ``window`` stretches in a row that all moved
    the easy way bring it down. Where the model is right every measurement is tiny, so the
    estimate still falls by :data:`RATIO_DECAY` per stretch from its first guess and the
    stretches double as fast as before (``make closed-loop``'s 100 m case: the same 10).

    Attributes
    ----------
    ratio : float
        The expected deviation per unit of planned motion (largest coordinate of each).
    recent : tuple
        The last measured ratios (at most ``window``), oldest first.
    window : int
        How many measurements the estimate holds.
    """

    ratio: float = 1.0
    recent: tuple[float, ...] = ()
    window: int = RATIO_WINDOW

    def __post_init__(self) -> None:
        if self.window < 1:
            raise ValueError(f"window must be at least 1, got {self.window}")

    def after(self, worst: float, moved: float, floor: float) -> DeviationRate:
        """The estimate after a stretch that planned ``moved`` and deviated ``worst`` from its
        plan on the way; unchanged when ``moved`` is not above ``floor`` (the deviation is then
        the estimate's noise, not the model's error)."""
        if moved <= floor:
            return self
        recent = (*self.recent, worst / moved)[-self.window :]
        return DeviationRate(max(*recent, RATIO_DECAY * self.ratio, RATIO_FLOOR), recent,
                             self.window)  # fmt: skip

    def exceeds(self, motion: float, budget: float) -> bool:
        """Whether ``motion`` of planned motion is expected to deviate beyond ``budget``."""
        return self.ratio * motion > budget
