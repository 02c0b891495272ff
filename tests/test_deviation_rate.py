"""The receding loop's stretch rule (simulation/deviation_rate.py) on recorded stretches: careful
where the model is wrong, as fast as before where it is right. No MuJoCo."""

from __future__ import annotations

import pytest

from sphere_rotors.planning.feedback import FeedbackOptions
from sphere_rotors.simulation.deviation_rate import (
    GATE_SHARE,
    RATIO_DECAY,
    RATIO_FLOOR,
    RATIO_WINDOW,
    DeviationRate,
)

OPTIONS = FeedbackOptions()
GATE = OPTIONS.tracking_tolerance
BUDGET = OPTIONS.step_margin * GATE
NEW = DeviationRate.of(BUDGET, GATE)
OLD = DeviationRate(0.0, window=1)  # the rule until 2026-12-25: the last measurement alone
FLOOR = 4 * 5e-4  # RULE_FLOOR × the loop's planner tol at the default goal tolerance

#: (worst deviation from the plan, planned motion) of the first 32 stretches of `make
#: closed-loop`'s k0.5_mu0.5 (the planner's k half the plant's, μ = 0.5) at 69d94b4, all
#: minimum-time parts. Stretch 14 (after 6e-3 over 0.08) deviated 0.313 > the gate 0.25.
WRONG_K = [
    (7.039e-05, 0.08003), (0.004332, 0.2437), (0.04952, 0.07968), (0.06911, 0.05927),
    (0.05894, 0.07232), (0.05007, 0.08087), (0.03067, 0.07917), (0.02258, 0.07827),
    (0.01243, 0.08035), (0.007696, 0.07735), (0.0004055, 0.08194), (0.1094, 0.1192),
    (0.05417, 0.07839), (0.006049, 0.07981), (0.3129, 0.3044), (0.1225, 0.1125),
    (0.1087, 0.09783), (0.09058, 0.08578), (0.1074, 0.1043), (0.1107, 0.1147),
    (0.119, 0.1232), (0.1237, 0.1196), (0.1147, 0.1184), (0.04394, 0.07462),
    (0.1934, 0.1993), (0.1222, 0.1205), (0.1067, 0.1085), (0.1264, 0.1234),
    (0.116, 0.1177), (0.02545, 0.07332), (0.2465, 0.2482), (0.1256, 0.1233),
]  # fmt: skip
#: The same for the 100 m case on the exact model (one plan, ten stretches, each twice as long).
EXACT = [
    (3.84e-07, 0.1211), (2.39e-07, 0.2402), (2.88e-07, 0.4892), (3.61e-07, 0.9389),
    (2.35e-07, 1.925), (2.67e-07, 3.888), (3.18e-07, 7.944), (2.41e-07, 15.89),
    (2.41e-07, 31.9), (5.5e-07, 36.9),
]  # fmt: skip


def replay(rate: DeviationRate, stretches: list[tuple[float, float]]) -> list[float]:
    """The estimate before each recorded stretch."""
    before = []
    for worst, moved in stretches:
        before.append(rate.ratio)
        rate = rate.after(worst, moved, FLOOR)
    return before


def longest(rate: DeviationRate) -> list[float]:
    """The longest motion the rule allows each recorded stretch."""
    return [BUDGET / ratio for ratio in replay(rate, WRONG_K)]


def replayed_deviations(rate: DeviationRate) -> list[float]:
    """Each recorded stretch's deviation had it been cut where the rule expects the budget (the
    plant deviating per unit of motion as it did)."""
    return [
        worst / moved * min(moved, most)
        for (worst, moved), most in zip(WRONG_K, longest(rate), strict=True)
    ]


def test_one_easy_stretch_no_longer_lets_the_next_deviate_beyond_the_gate():
    old = replayed_deviations(OLD)
    assert max(old) > GATE  # stretch 14, as in the loop
    assert old.index(max(old)) == 14
    assert max(replayed_deviations(NEW)) <= GATE
    # The guard's promise: as the worst of the last RATIO_WINDOW stretches, within GATE_SHARE.
    ratios = [worst / moved for worst, moved in WRONG_K]
    for n, most in enumerate(longest(NEW)[1:], start=1):
        worst_recent = max(ratios[max(0, n - RATIO_WINDOW) : n])
        assert worst_recent * most <= GATE_SHARE * GATE * (1 + 1e-12)
    # It cuts stretches, it does not stall them: none shorter than 0.1 of motion.
    assert min(longest(NEW)) > 0.1


def test_small_consistent_deviations_keep_the_fast_growth():
    # An exact model: the estimate halves at every stretch (each stretch may be twice as long).
    exact = replay(NEW, EXACT)
    assert exact == replay(OLD, EXACT)
    assert exact == pytest.approx([RATIO_DECAY**n for n in range(len(EXACT))])
    # A wrong model that deviates steadily (0.2-0.3 per unit of motion, within 1/guard of its
    # worst): the same estimate as from the last stretch alone, which it follows from stretch 3.
    steady = [(r * m, m) for r, m in zip((0.2, 0.3, 0.25, 0.2, 0.3, 0.2, 0.2), (0.1, 0.2, 0.4,
                                         0.3, 0.6, 0.5, 0.2), strict=True)]  # fmt: skip
    assert replay(NEW, steady) == pytest.approx(replay(OLD, steady))
    assert replay(NEW, steady)[3:] == pytest.approx([0.25, 0.2, 0.3, 0.2])


def test_the_estimate_ignores_tiny_motions_and_has_a_floor():
    rate = DeviationRate(NEW.guard, 0.3, (0.3,))
    assert rate.after(1e-3, FLOOR, FLOOR) is rate  # not above the floor: the estimate's noise
    rate = DeviationRate(NEW.guard, RATIO_FLOOR)
    assert rate.after(0.0, 1.0, FLOOR).ratio == RATIO_FLOOR
    rate = DeviationRate(NEW.guard, 0.5)
    assert rate.exceeds(0.3, BUDGET) and not rate.exceeds(0.2, BUDGET)
    with pytest.raises(ValueError, match="window"):
        DeviationRate(NEW.guard, window=0)
    with pytest.raises(ValueError, match="guard"):
        DeviationRate(float("nan"))
