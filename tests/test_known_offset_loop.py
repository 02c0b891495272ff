"""The closed loop with a known centre-of-mass offset (issue 34): the real-time loop's first
plan is the gravity plan (planning/optimal/gravity_plan.py), tracked by the LQR, then the hold.
Known, the offset is planned for; hidden from the planner (the same plant, the offset a
``[faults]`` one), the same motion fails."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sphere_rotors.io.scenario_files import parse_scenario
from sphere_rotors.planning.gravity import rest_attitude
from sphere_rotors.simulation.pipeline import run_pipeline

#: 1 mm along no body axis (tests/test_gravity_plan.py's direction); 0.8 m, Δψ 1.
OFFSET = tuple(float(v) for v in 0.001 * np.array([1.0, -1.0, -3.0]) / math.sqrt(11.0))
THETA, PHI = rest_attitude(OFFSET)
START = [THETA, PHI, 0.0, 0.0, 0.0]
GOAL = [THETA, PHI, 1.0, 0.8 * math.cos(0.5), 0.8 * math.sin(0.5)]
#: 1.5 m, Δψ 1.5 (scripts/measure_gravity_plan.py's second motion).
FAR = [THETA, PHI, 1.5, 1.5 * math.cos(-0.6), 1.5 * math.sin(-0.6)]


def _scenario(known: bool, error: float = 0.0, goal=GOAL):
    """``known``: the planner is told the offset ([robot] com_offset); the plant's is the same,
    times 1 + ``error`` (a [faults] offset adds to it, R = 1 m); otherwise the whole offset is a
    fault the planner does not know."""
    share = error if known else 1.0
    faults = {f"com_offset_{a}": share * v for a, v in zip("xyz", OFFSET, strict=True) if share}
    spec = {"name": "known_offset", "start": START, "goal": goal,
            "simulation": {"closed_loop": True}, "feedback": {"loop": "realtime"}}  # fmt: skip
    if known:
        spec["robot"] = {"com_offset": list(OFFSET)}
    if faults:
        spec["faults"] = faults
    return parse_scenario(spec)


@pytest.mark.slow
def test_a_known_offset_closed_loop_reaches_the_goal_and_holds_it():
    """Known (measured: 1 plan, goal error 3.6e-5, hold 3.6e-5; the gravity plan tracked at
    its own timing, the momentum held to the plan's), the run passes every gate and the 2 s
    hold; hidden, the same run fails (no progress in 20 plans, 0.44 off)."""
    known = run_pipeline(_scenario(True))
    c = known.closed_loop
    assert known.passed, known.cause
    assert c.hold_time >= 2.0 and c.hold_max_error <= 0.25 * c.tolerance
    assert max(c.errors) <= 0.25 * c.tolerance
    assert c.iterations["plans"] == 1  # the gravity plan alone, tracked: no correction
    assert c.com_offset is None  # the hold's estimate is an unknown offset's (level goals)
    hidden = run_pipeline(_scenario(False))
    assert not hidden.passed
    assert max(hidden.closed_loop.errors) > 10.0 * max(c.errors)


@pytest.mark.slow
def test_a_known_offset_closed_loop_holds_with_the_plant_20_percent_off():
    """The plant's offset 1.2 × the planner's on 1.5 m (measured: 1 plan, goal error 3.0e-4,
    hold 3.0e-4): the gravity impulse is 20 % off the plan's, the momentum hold puts the
    difference into the rotors, and the loop reaches and holds the goal."""
    run = run_pipeline(_scenario(True, error=0.2, goal=FAR))
    c = run.closed_loop
    assert run.passed, run.cause
    assert c.hold_max_error <= c.tolerance
    assert c.iterations["plans"] == 1


@pytest.mark.slow
def test_a_correction_from_rest_is_a_gravity_plan():
    """2.5 mm, the plant's offset 1.2 × the planner's, 0.8 m (measured: the motion ends 2.2e-3
    off; one gravity plan from rest, the estimate's tilt put on the rest set, then 2.2e-4 and
    a hold of 2.2e-4). Handed to the driftless stop-and-replan loop instead, the same case
    failed: no progress in 20 plans, 0.43 off."""
    offset = tuple(2.5 * v for v in OFFSET)  # the same direction: the same rest set
    faults = {f"com_offset_{a}": 0.2 * v for a, v in zip("xyz", offset, strict=True)}
    sc = parse_scenario({"name": "known_offset", "start": START, "goal": GOAL,
                         "robot": {"com_offset": list(offset)}, "faults": faults,
                         "simulation": {"closed_loop": True},
                         "feedback": {"loop": "realtime"}})  # fmt: skip
    run = run_pipeline(sc)
    c = run.closed_loop
    assert run.passed, run.cause
    assert c.corrections >= 1 and c.iterations["plans"] == 1 + c.corrections
    assert c.iterations["stretches"] == 0  # the stop-and-replan loop never ran
    assert c.hold_max_error <= c.tolerance
