"""When the stop-and-replan loop has stalled: it cycles or diverges (issue 33, "fails fast").

The loop records where each of its plans began (:class:`PlanStart`: the error to the goal, the
plan's duration, its phase), and :func:`stalled` says, from that record alone, whether its recent
plans of the current phase brought it any nearer the goal. ``[feedback] stall_plans`` is the
window (:func:`~sphere_rotors.simulation.closed_loop.steer_receding`); measured on recorded runs
by ``scripts/measure_stall.py`` (docs/guide/closed-loop.md, "Failing fast").
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

#: The plans of a window must bring the error to the goal below this × the best
#: before them, or the loop fails (it cycles or diverges).
STALL_PROGRESS = 0.9
#: The receding phase's stall window, as a multiple of the final approach's (:func:`stalled`):
#: robustness case 33 cycled for 35 minimum-time plans (time to go 1.6-1.7 s, error 0.17-0.22)
#: before it left the cycle and converged (at 2 and 3 the rule would have ended it; the next
#: longest of 89 passing runs needed 13 plans, the final approaches at most 4).
RECEDING_WINDOW = 6


class PlanStart(NamedTuple):
    """Where one plan of the loop began.

    Attributes
    ----------
    error : float
        The error to the goal there (largest coordinate of the estimate's) [rad, m].
    planned : float
        The plan's own duration (nominal time) [s]: for a minimum-time plan to the goal, the
        time still to go.
    receding : bool
        Made in the receding phase (minimum-time plans to the goal), not the final approach.
    """

    error: float
    planned: float
    receding: bool


def stalled(starts: Sequence[PlanStart], window: int, floor: float = 0.0) -> str | None:
    """Why a loop whose plans began at ``starts`` (in order) cycles or diverges, or None
    (``window`` 0: never).

    Each phase of the loop is judged on its own plans. The final approach has stalled when its
    last ``window`` plans all began above :data:`STALL_PROGRESS` × the best error to the goal
    before them. The receding phase's minimum-time plans go to the goal, so their duration is
    the time still to go, and the error to the goal rises and falls along a minimum-time path:
    it has stalled when, over its last ``RECEDING_WINDOW × window`` plans, neither was the time
    to go ever shorter than the shortest before them nor the error ever at most
    :data:`STALL_PROGRESS` × the best before them. The longer window is for the optimiser's local
    optima: from one re-plan to the next the time to go jumps by up to 3× (robustness case 11,
    1.37 s then 4.23 s), and a run may cycle for 35 plans and then converge (case 33,
    :data:`RECEDING_WINDOW`). The error is for a wrong model, under which the time to go stays level
    while the error falls (``make closed-loop``'s k × 0.5 on μ 0.5: 2.0-2.6 s over 30 plans that
    took the error from 1.5 to 0.8).

    ``floor``: an error the loop cannot be judged below, the goal tolerance plus what the
    estimate adds to it (:attr:`~sphere_rotors.simulation.loop_result.FeedbackResult.
    verdict_tolerance`). A final approach whose recent plans began within it is at the
    estimate's noise floor, not stalled: on the filter at 1.5-2.5° of attitude noise the
    estimated error hovers in 5e-4 to 2.5e-3 for 30-60 plans until one estimate falls within the
    goal test (CoM grid cases 8 and 12, which pass; at a floor of 0 the rule ended them).
    """
    if window <= 0 or not starts:
        return None
    receding = starts[-1].receding
    phase: list[PlanStart] = []
    for p in reversed(starts):
        if p.receding != receding:
            break
        phase.append(p)
    phase.reverse()
    w = window * RECEDING_WINDOW if receding else window
    if len(phase) <= w:
        return None
    errors = [p.error for p in phase]
    best, recent = min(errors[:-w]), errors[-w:]
    if min(recent) <= max(STALL_PROGRESS * best, floor):
        return None
    times = [p.planned for p in phase]
    if receding and min(times[-w:]) < min(times[:-w]):
        return None
    what = (f"the planned time to the goal stayed in [{min(times[-w:]):.3g}, "
            f"{max(times[-w:]):.3g}] s (best before {min(times[:-w]):.3g} s) and "
            if receding else "")  # fmt: skip
    return (f"no progress in {w} plans: {what}the error to the goal stayed in "
            f"[{min(recent):.3g}, {max(recent):.3g}] (best before {best:.3g}; the loop cycles "
            "or diverges)")  # fmt: skip


#: The receding phase's best plan start within this of the goal [rad, m] ...
SWING_NEAR = 0.06
#: ... and this many minimum-time plans since, none of them begun nearer: the loop makes its
#: final approach from where it is (:func:`swung_out`). The passing runs of robustness cases
#: 0-79 stayed out at most 13 plans before they came within APPROACH (case 62; 0-39: case 24,
#: 11); at 4 the rule changed 5 of cases 0-39, by -0.1 to +5.2 s of motion.
SWING_PLANS = 16


def swung_out(errors: Sequence[float], near: float = SWING_NEAR, plans: int = SWING_PLANS) -> bool:
    """Whether the receding phase's minimum-time plans, whose starts were ``errors`` from the
    goal (in order, the plan about to be made last), swing out of the goal's neighbourhood.

    A rest-to-rest minimum-time correction of an orientation error δ rolls a loop of about √δ
    (the system is nonholonomic), so from a few 1e-2 the next plan may begin 0.1-0.2 off. True
    when the best start was within ``near`` and the last ``plans`` starts all began above it:
    the loop has been near the goal and the minimum-time plans took it away, so it makes its final
    approach from there, with its step caps at most ``APPROACH`` (uncapped, ``make
    closed-loop``'s k × 0.5 broke the tracking gate, 0.316 in ψ). Robustness cases
    114 and 175 began a plan 0.0372 and 0.0316 off (just above ``APPROACH``) and then stayed
    0.1-0.2 off for 60 plans (stalled); with the rule both pass (docs/guide/closed-loop.md,
    "The approach's edge", with the passing cases it changes).
    """
    if plans <= 0 or len(errors) <= plans:
        return False
    best = min(errors[:-plans])
    return best <= near and min(errors[-plans:]) > best
