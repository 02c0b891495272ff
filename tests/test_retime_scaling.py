"""TOPP-RA's seidel LP on badly scaled rows: a feasible heading correction is timed, not
reported infeasible (robustness case 101 failed its closed loop there, "friction binds")."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sphere_rotors.batch.spec import CAMPAIGN_DIR, load_spec
from sphere_rotors.io.scenario_files import parse_scenario
from sphere_rotors.planning.params import RobotParams
from sphere_rotors.planning.plan import Plan, Segment
from sphere_rotors.planning.quadrature import ChebyshevPath
from sphere_rotors.planning.steering.circles import Circle, CirclePiece
from sphere_rotors.planning.timing import time_plan
from sphere_rotors.planning.timing.retime import (
    GRID_DENSITY,
    _coefficients,
    _stretches,
    _toppra_speeds,
)
from sphere_rotors.simulation.pipeline import robot_for

#: The final approach's last plan in robustness case 101 (the shipped spec, seed 20261217):
#: a heading circle of Δψ ≈ −1.4e-4 on the nominal model of that case. Its exact path (the
#: Chebyshev coefficients as the loop integrated them) is stored: the solver's NaN depends on
#: the last bits (the same circle integrated again differs by 1e-19 and times at once).
PATH = Path(__file__).parent / "data" / "robustness_101_heading.npz"
CIRCLE = Circle(r=0.014848795685435954, theta=0.0, sigma=-1.0, omega=2.0 * math.pi)
PARAMS = RobotParams(R=0.9999998002223655, k=4.40213064338207, c=0.02704931537510593, M=7.0,
                     Jzz=2.0575333333333354, Jxx=9.05753053644673, Jr=0.245)  # fmt: skip


@pytest.fixture(scope="module")
def case():
    """The heading plan and the time limits of case 101's robot."""
    robot = robot_for(parse_scenario(load_spec(CAMPAIGN_DIR / "robustness.toml").case(101)))
    with np.load(PATH) as data:
        path = ChebyshevPath(float(data["duration"]), data["coef"])
    piece = CirclePiece("heading", CIRCLE, path)
    start = tuple(map(float, piece.state(0.0)))
    plan = Plan(PARAMS, start, (Segment("heading", 0, 0.0, (piece,)),), "linear")
    return plan, robot.time_limits()


def test_the_raw_rows_give_seidel_a_nan(case):
    """The rows as made (coefficients 1e-5 to 0.8 at one point, ṡ² bounds near 1e5): the
    solver's answer is not finite, which is what this test's fix is for (if a later toppra
    solves them at once, this test says so and the retry is no longer needed)."""
    plan, limits = case
    (stretch,) = _stretches(plan, plan.params.c, limits.robot, GRID_DENSITY)
    a, b, g, xmax = _coefficients(stretch.rates, stretch.slopes, limits)
    assert _toppra_speeds(stretch.grid, a, b, g, xmax) is None


def test_a_badly_scaled_but_feasible_heading_is_timed_within_the_limits(case):
    plan, limits = case
    tp = time_plan(plan, limits)
    assert tp.ok, tp.message
    # Time-optimal (a 3 cm circle of the inputs needs far less than its nominal second), every
    # limit's ratio within 1 on the binding series, and some limit reached.
    assert 0.0 < tp.plan.duration < plan.duration
    ratio = tp.binding.ratio
    assert ratio.size and float(ratio.max()) <= 1.0 + 1e-6
    assert float(ratio.max()) > 0.99
