"""The trivial manoeuvres (Appendix, geodesic rolls) against the rotor-speed dynamics ẋ = H(x) q̇
and the chart-free pose ODE, and the rolling constraints along the rolls."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sphere_rotors.planning.model import (
    angular_velocity,
    rotor_momentum_residual,
)
from sphere_rotors.planning.orientation import contact_angles_from_matrix, orientation_matrix
from sphere_rotors.planning.params import RobotParams
from sphere_rotors.planning.trivial import (
    roll_from_south_pole,
    roll_to_south_pole,
    south_pole_image,
)

from .support import integrate_H, integrate_pose, wrap

#: Agreement of the Chebyshev quadrature with the reference, end and interior points.
QUAD_TOL = 1e-10
#: Landing accuracy of the rolls (integrated with rtol 1e-12).
ROLL_TOL = 1e-9
SEED = 1402


# ------------------------------------------------------------------------------------------------
# Trivial manoeuvres


STARTS = [
    (0.7, -0.4, 1.2, 0.5, -1.0),
    (-0.3, 0.9, -2.5, -2.0, 1.5),
    (0.05, 0.02, 0.0, 0.0, 0.0),
]


@pytest.mark.parametrize("start", STARTS)
@pytest.mark.parametrize("k", [0.0, 2.5, 10.0])
def test_roll_to_south_pole_under_H(start, k):
    p = RobotParams(R=1.3, k=k, c=0.2)
    roll = roll_to_south_pole(start, p, rate=0.5)
    q = roll.rotor_speeds(0.0, p.c)
    np.testing.assert_allclose(roll.rotor_speeds(np.linspace(0, roll.duration, 5), p.c),
                               np.tile(q, (5, 1)), atol=0)  # fmt: skip
    t = np.linspace(0.0, roll.duration, 9)
    x = integrate_H(lambda _t: q, np.asarray(start, float), roll.duration, p, t)
    np.testing.assert_allclose(x[-1, :2], 0.0, atol=ROLL_TOL)
    np.testing.assert_allclose(x[-1], roll.end, atol=ROLL_TOL)
    np.testing.assert_allclose(x, roll.state(t), atol=ROLL_TOL)
    assert abs(roll.angle - math.acos(math.cos(start[0]) * math.cos(start[1]))) < 1e-14


@pytest.mark.parametrize("start", [(2.3, 0.4, 0.8, 1.0, 2.0), (-2.0, -0.6, -1.0, 0.0, 0.0)])
def test_roll_across_singular_line_chart_free(start):
    """|ϑ| > π/2: the roll crosses ϑ = ±π/2; the chart-free pose ODE driven by the roll's rotor
    speeds lands on the south pole, and ẋ = H q̇ (regular on that line) agrees."""
    p = RobotParams(R=1.0, k=2.5, c=0.1)
    roll = roll_to_south_pole(start, p, rate=0.5)
    assert roll.angle > math.pi / 2
    q = roll.rotor_speeds(0.0, p.c)
    t = np.linspace(0.0, roll.duration, 17)
    rots, xy = integrate_pose(lambda _t: q, orientation_matrix(*start[:3]), np.array(start[3:]),
                              roll.duration, p, t)  # fmt: skip
    ang = contact_angles_from_matrix(rots[-1])
    np.testing.assert_allclose(wrap(ang[:2]), 0.0, atol=ROLL_TOL)
    end = roll.end
    assert abs(wrap(ang[2] - end[2])) < ROLL_TOL
    np.testing.assert_allclose(xy[-1], end[3:], atol=ROLL_TOL)
    # the closed-form pose along the way
    rot_cf, xy_cf = roll.pose(t)
    np.testing.assert_allclose(rots, rot_cf, atol=ROLL_TOL)
    np.testing.assert_allclose(xy, xy_cf, atol=ROLL_TOL)
    # ϑ passes through ±π/2 on the way
    th = roll.state(t)[:, 0]
    assert th.min() < math.pi / 2 < th.max() or th.min() < -math.pi / 2 < th.max()
    # the contact-coordinate ODE agrees (H is regular on ϑ = ±π/2)
    x = integrate_H(lambda _t: q, np.asarray(start, float), roll.duration, p, t)
    np.testing.assert_allclose(wrap(x[-1, :3] - end[:3]), 0.0, atol=ROLL_TOL)
    np.testing.assert_allclose(x[-1, 3:], end[3:], atol=ROLL_TOL)


GOALS = [
    (0.4, -0.5, -2.0, 1.5, -1.0),
    (-1.0, 0.3, 2.9, -2.0, 0.5),
    (2.2, -0.3, 0.5, 0.0, 1.0),  # |ϑ| > π/2
]


@pytest.mark.parametrize("goal", GOALS)
def test_south_pole_image_then_roll_lands_on_goal(goal):
    p = RobotParams(R=1.1, k=2.5, c=0.3)
    image = south_pole_image(goal, p)
    assert abs(image[0]) < 1e-12 and abs(image[1]) < 1e-12
    roll = roll_from_south_pole(image, goal, p, rate=0.7)
    np.testing.assert_allclose(wrap(roll.end[:3] - np.array(goal[:3])), 0.0, atol=1e-12)
    np.testing.assert_allclose(roll.end[3:], goal[3:], atol=1e-12)
    q = roll.rotor_speeds(0.0, p.c)
    rots, xy = integrate_pose(lambda _t: q, orientation_matrix(*image[:3]), image[3:],
                              roll.duration, p)  # fmt: skip
    np.testing.assert_allclose(rots[-1], orientation_matrix(*goal[:3]), atol=ROLL_TOL)
    np.testing.assert_allclose(xy[-1], goal[3:], atol=ROLL_TOL)


def test_roll_from_offset_south_pole_state_carries_offset():
    """A heading error δψ and position error δp at the south pole become exactly a heading error
    δψ at the goal (ϑ, ϕ exact) and a position error ≤ |δp| + R α |δψ| (the roll's displacement
    of length R α is turned by δψ). This bounds what the final roll adds to the planner error."""
    p = RobotParams(R=1.0, k=2.5)
    goal = np.array([0.9, -0.6, 0.3, 0.2, -0.4])
    image = south_pole_image(goal, p)
    alpha = math.acos(math.cos(goal[0]) * math.cos(goal[1]))
    for dpsi, dxy in [(1e-3, (0.0, 0.0)), (-7e-4, (3e-4, -5e-4)), (0.0, (1e-3, 0.0))]:
        s = image + np.r_[0.0, 0.0, dpsi, dxy]
        end = roll_from_south_pole(s, goal, p, rate=0.5).end
        np.testing.assert_allclose(end[:2], goal[:2], atol=1e-12)
        assert wrap(end[2] - goal[2]) == pytest.approx(dpsi, abs=1e-12)
        err = math.hypot(*(end[3:] - goal[3:]))
        assert err <= math.hypot(*dxy) + p.R * alpha * abs(dpsi) + 1e-12


@pytest.mark.parametrize("k", [2.5, 10.0])
def test_rolls_are_pure_rolling_and_realisable(k):
    """Along a roll ωz = 0, n3 · J ω = 0, and the closed-form motion is the one the rotor speeds
    produce (ω from finite differences of the pose equals the momentum-integral ω)."""
    p = RobotParams(R=0.8, k=k, c=0.15)
    h = 1e-6
    for start in [*STARTS[:2], (2.3, 0.4, 0.8, 1.0, 2.0)]:
        for roll in (roll_to_south_pole(start, p, rate=0.5),
                     roll_from_south_pole(np.r_[0, 0, 0.4, 0, 0], start, p, rate=0.5)):  # fmt: skip
            q = roll.rotor_speeds(0.0, p.c)
            for t in np.linspace(0.1, 0.9, 5) * roll.duration:
                (rp, rm), (xp, xm) = roll.pose(np.array([t + h, t - h]))
                rot, _ = roll.pose(t)
                skew = (rp - rm) / (2 * h) @ rot.T
                w = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
                assert abs(w[2]) < 1e-8  # ωz = 0
                assert abs(rot[:, 2] @ (np.array([1.0, 1.0, 1.0 / k]) * w)) < 1e-8  # n3·Jω/Jxx
                assert abs(rotor_momentum_residual(rot, w, p)) < 1e-8
                np.testing.assert_allclose(w, angular_velocity(rot, q, p), atol=1e-8)
                np.testing.assert_allclose((xp - xm) / (2 * h), p.R * np.array([w[1], -w[0]]),
                                           atol=1e-8)  # fmt: skip
                assert np.linalg.norm(w) == pytest.approx(abs(roll.rate), rel=1e-8)
