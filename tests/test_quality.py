"""Plan quality measures against independent computations: a geodesic roll in closed form, and a
steering plan against dense sampling (polyline length, trapezoidal effort, sampled extrema)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from sphere_rotors.planning.params import RobotParams
from sphere_rotors.planning.plan import Plan, Segment
from sphere_rotors.planning.planner import PlannerOptions, plan_motion
from sphere_rotors.planning.quality import plan_quality
from sphere_rotors.planning.trivial import roll_to_south_pole

PARAMS = RobotParams(k=2.5, c=0.02, R=1.3)
#: Closed forms (roll) to rounding; dense sampling of a 33-piece plan to its own resolution.
CLOSED_TOL = 1e-10
SAMPLED_RTOL = 2e-5


def test_geodesic_roll_closed_form():
    # A roll by α at constant rate: the contact point moves R|α| on the plane, the rotor speeds
    # (68)-(69) are constant, |q̇| = |α̇|/c, and the closest approach to the singular circle is
    # at the start, π/2 − α away (the roll ends at the south pole).
    start = (0.5, -0.4, 1.0, -1.0, 0.5)
    roll = roll_to_south_pole(start, PARAMS, rate=0.3)
    plan = Plan(PARAMS, start, (Segment("trivial_start", 0, 0.0, (roll,)),), timing="linear")
    q = plan_quality(plan)
    a, T = abs(roll.angle), roll.duration
    assert q.duration == pytest.approx(T, abs=CLOSED_TOL)
    assert q.rolling_distance == pytest.approx(PARAMS.R * a, abs=CLOSED_TOL)
    assert q.rotor_effort == pytest.approx((a / PARAMS.c) ** 2, rel=CLOSED_TOL)
    peak = a / T / PARAMS.c * np.abs(roll.axis[:2]).max()
    assert q.peak_rotor_speed == pytest.approx(peak, rel=CLOSED_TOL)
    assert q.singular_distance == pytest.approx(math.pi / 2 - a, abs=1e-9)
    assert q.max_abs_theta == pytest.approx(0.5, abs=1e-9)


@pytest.mark.parametrize("timing", ["linear", "quintic"])
def test_steering_plan_against_dense_sampling(timing):
    res = plan_motion((0, 0, 3 * math.pi / 4, 2, 2), (0,) * 5, PARAMS,
                      PlannerOptions(timing=timing))  # fmt: skip
    q = plan_quality(res.plan)
    t = np.linspace(0.0, res.duration, 400_001)
    s = res.plan.sample(t)
    length = np.hypot(*np.diff(s.state[:, 3:5], axis=0).T).sum()
    sq = np.sum(s.rotor_speeds**2, axis=1)
    effort = np.sum(0.5 * (sq[1:] + sq[:-1]) * np.diff(t)) * res.duration
    assert q.rolling_distance == pytest.approx(length, rel=SAMPLED_RTOL)
    assert q.rotor_effort == pytest.approx(effort, rel=SAMPLED_RTOL)
    # Extrema: never below what the samples show, and not far above.
    peak = np.abs(s.rotor_speeds).max()
    assert peak <= q.peak_rotor_speed * (1 + 1e-12) <= peak * (1 + SAMPLED_RTOL)
    sing = np.arcsin(np.abs(np.cos(s.state[:, 0]) * np.cos(s.state[:, 1]))).min()
    assert sing * (1 - SAMPLED_RTOL) <= q.singular_distance <= sing + 1e-12
    assert q.max_abs_theta == pytest.approx(np.abs(s.state[:, 0]).max(), rel=SAMPLED_RTOL)


def test_quality_in_plan_json():
    res = plan_motion((0, 0, 1.0, 1, 0), (0,) * 5, PARAMS)
    d = json.loads(json.dumps(res.to_dict(), allow_nan=False))
    assert set(d["quality"]) == {"rolling_distance", "rotor_effort", "peak_rotor_speed",
                                 "duration", "singular_distance", "max_abs_theta",
                                 "max_abs_phi"}  # fmt: skip
    assert d["quality"]["duration"] == pytest.approx(res.duration)
    assert d["refinement"] is None
