"""The receding loop's edge to its final approach: once near the goal, minimum-time plans that
swing out of its neighbourhood hand over to the final approach (``stall.swung_out``).

The sequences are the errors to the goal at which the receding phase's plans began, recorded on
robustness cases of the shipped campaign with the rule off (docs/guide/closed-loop.md, "The
approach's edge")."""

from __future__ import annotations

import pytest

from sphere_rotors.simulation.closed_loop import APPROACH
from sphere_rotors.simulation.stall import SWING_NEAR, SWING_PLANS, swung_out

#: Case 114: 0.0372 off (just above APPROACH), then the minimum-time plans swung out and stayed
#: 0.1-0.2 off until the stall rule ended the run 60 plans later (the first 26 of them here).
CASE_114 = [0.4945, 0.5169, 0.435, 0.0372, 0.1104, 0.1384, 0.1442, 0.1602, 0.157, 0.17, 0.1551,
            0.1727, 0.1544, 0.1723, 0.1543, 0.1767, 0.1522, 0.1802, 0.1282, 0.1798, 0.1494,
            0.1812, 0.1492, 0.183, 0.1483, 0.1754]  # fmt: skip
#: Case 24 (passes; the longest such swing of robustness cases 0-39): 0.0304 off, 11 plans
#: farther, then within APPROACH.
CASE_24 = [0.347, 0.3982, 0.0304, 0.126, 0.1204, 0.1514, 0.2638, 0.3671, 0.2581, 0.1387, 0.0345,
           0.0769, 0.1543, 0.0915, 0.0297]  # fmt: skip


def first_swing(errors):
    """The index of the first plan the rule hands to the final approach, or None."""
    return next((i for i in range(len(errors)) if swung_out(errors[: i + 1])), None)


def test_the_stalled_case_hands_over_after_the_window():
    # The plan SWING_PLANS after its best start (index 3) is the first made by the approach.
    assert first_swing(CASE_114) == 3 + SWING_PLANS
    assert CASE_114[3] <= SWING_NEAR


def test_a_passing_case_that_came_back_is_left_alone():
    assert first_swing(CASE_24) is None
    # Kept out SWING_PLANS plans after its best and it would have been handed over.
    longer = [*CASE_24[:-1], *[0.2] * (SWING_PLANS - 11), 0.0297]
    assert first_swing(longer) == 2 + SWING_PLANS


@pytest.mark.parametrize("best", [SWING_NEAR * 1.01, 0.4])
def test_far_from_the_goal_the_minimum_time_plans_go_on(best):
    # The error rises and falls along a minimum-time path (robustness case 0: 1.23 → 1.40 →
    # 0.66): far from the goal a rise is not a swing out.
    assert first_swing([1.0, best, *[best * 1.5] * (3 * SWING_PLANS)]) is None


def test_the_window_and_the_neighbourhood_are_checked():
    errors = [0.5, 0.04, 0.1, 0.12, 0.13, 0.14]  # 4 plans above the best
    assert swung_out(errors, near=0.05, plans=4)
    assert not swung_out(errors, near=0.03, plans=4)
    assert not swung_out(errors, near=0.05, plans=5)
    assert not swung_out(errors, near=0.05, plans=0)  # 0 switches the rule off
    assert not swung_out([*errors[:-1], 0.039], near=0.05, plans=4)  # a new best
    assert SWING_NEAR > APPROACH  # the rule reaches beyond the approach itself
