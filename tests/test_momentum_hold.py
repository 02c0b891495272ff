"""The real-time controller's momentum hold for a known offset (control/momentum.py): the
momentum about the contact point measured from two attitudes and two encoder readings equals
the gravity model's along a gravity path, and the added rotor speeds put a mismatch into the
rotors."""

from __future__ import annotations

import numpy as np
import pytest

from sphere_rotors.control.momentum import MomentumHold, plan_momentum
from sphere_rotors.planning.gravity_model import GravityModel
from sphere_rotors.planning.optimal.gravity_path import GravityPath
from sphere_rotors.planning.orientation import orientation_matrix, quaternion_from_matrix
from sphere_rotors.planning.params import RobotParams
from sphere_rotors.planning.plan import Plan, Segment

PARAMS = RobotParams.from_inertia(R=1.0, M=7.0, Jzz=2.0575333333333354, Jr=0.245)
MODEL = GravityModel(PARAMS, (0.002, -0.001, -0.003))
H = 0.005


def _path() -> GravityPath:
    """Rotor speeds linear between knots from an off-rest attitude with a momentum: the shell
    rolls and turns under gravity's torque."""
    knots = np.linspace(0.0, 1.0, 6)
    speeds = np.array([[0, 0], [12, -20], [30, -5], [-10, 25], [-25, 8], [0, 0]], dtype=float)
    quat = quaternion_from_matrix(orientation_matrix(0.3, -0.2, 0.4))
    start = np.concatenate([quat, [0.1, -0.2], [0.05, -0.02, 0.01]])
    return GravityPath("optimal", knots, speeds, MODEL, start, np.array([0.3, -0.2, 0.4]))


def _measurements(path: GravityPath, t: np.ndarray):
    """Attitudes and encoder angles (the integral of the linear speeds) at times ``t``."""
    quat = path._at(t)[:, :4]
    fine = np.linspace(0.0, t[-1], 20001)
    q = np.stack([np.interp(fine, path.knots, path.speeds[:, i]) for i in range(2)], -1)
    ang = np.concatenate([[[0.0, 0.0]], np.cumsum(0.5 * (q[1:] + q[:-1]) * np.diff(fine)[:, None],
                                                  axis=0)])  # fmt: skip
    return quat, np.stack([np.interp(t, fine, ang[:, i]) for i in range(2)], -1)


def test_the_measured_momentum_is_the_gravity_models_and_a_mismatch_goes_into_the_rotors():
    path = _path()
    t = np.arange(0.0, 1.0 + 1e-9, H)
    quat, ang = _measurements(path, t)
    plan = Plan(start=tuple(path.state(0.0).tolist()), params=PARAMS,
                segments=(Segment("optimal", 0, 0.0, (path,)),))  # fmt: skip
    L = plan_momentum(plan, t - 0.5 * H)
    np.testing.assert_allclose(L[1:], path.momentum(t[1:] - 0.5 * H), atol=1e-12)
    assert np.abs(L).max() > 0.02  # a momentum the driftless model does not have
    # Told the plan's L: no mismatch (to the two-sample measurement's error), no speeds added.
    told = MomentumHold(MODEL, H, rate=1e3, gain=1.0)
    # Told L = 0 (a driftless plan): the whole momentum is the mismatch.
    blind = MomentumHold(MODEL, H, rate=1e3, gain=1.0)
    worst = 0.0
    for i in range(t.size):
        told.update(quat[i], ang[i], L[i])
        blind.update(quat[i], ang[i], np.zeros(3))
        if i:
            worst = max(worst, float(np.abs(blind.mismatch - L[i]).max()))
            assert np.abs(told.mismatch).max() <= 2e-3 * np.abs(L).max()
    assert worst <= 2e-3 * np.abs(L).max(), worst
    rot = orientation_matrix(*path.state(t[-1])[:3])
    want = rot[:, :2].T @ blind.mismatch / PARAMS.Jr  # (n1·ΔL, n2·ΔL) / Jr
    np.testing.assert_allclose(blind.speeds, want, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(told.speeds, 0.0, atol=2e-3 * np.abs(L).max() / PARAMS.Jr)


def test_the_added_speeds_move_at_most_the_rate_per_update():
    path = _path()
    t = np.arange(0.0, 0.1, H)
    quat, ang = _measurements(path, t)
    hold = MomentumHold(MODEL, H, rate=0.01, gain=1.0)
    last = np.zeros(2)
    for i in range(t.size):
        s = hold.update(quat[i], ang[i], np.array([1.0, -1.0, 0.5]))  # a large mismatch
        assert np.abs(s - last).max() <= 0.01 + 1e-15
        last = s.copy()
    assert np.abs(last).max() == pytest.approx(0.01 * (t.size - 1))
