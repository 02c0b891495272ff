"""The planner's model fitted to a measured motion (control/adapt.py): against motions of the
reduced model (12) integrated by scipy with a known (k, c), started from a wrong model."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sphere_rotors.control.adapt import RANGE, STEP, fit_model
from sphere_rotors.planning.model import inputs_from_rotor_speeds, state_derivative
from sphere_rotors.planning.params import RobotParams

TRUE = RobotParams(R=0.15, k=4.4, c=0.027)


def speeds(t: np.ndarray) -> np.ndarray:
    """Rotor pair speeds [rad/s] that roll and turn (both pairs, varying)."""
    t = np.asarray(t, dtype=float)
    return np.stack([40 * np.sin(3 * t) + 10, 60 * np.cos(2 * t)], -1)


def one_pair(t: np.ndarray) -> np.ndarray:
    """The first pair alone: from ϑ = 0 the shell rolls in ϕ only and k turns no heading."""
    t = np.asarray(t, dtype=float)
    return np.stack([40 + 0 * t, 0 * t], -1)


def motion(x0, duration=0.3, n=61, params=TRUE, drive=speeds):
    def f(t, x):
        return state_derivative(x, inputs_from_rotor_speeds(x, drive(t), params.c), params)

    t = np.linspace(0.0, duration, n)
    sol = solve_ivp(f, (0.0, duration), x0, t_eval=t, rtol=1e-11, atol=1e-12)
    return t, sol.y.T, drive(t)


def refit(t, x, q, current, nominal, times=4):
    """Fits in a row on the same window (the controller fits every re-plan; one moves the model
    by at most STEP)."""
    for _ in range(times):
        current = fit_model(t, x, q, current, nominal)
        assert current is not None
    return current


def test_one_fit_moves_the_model_by_at_most_step():
    t, x, q = motion([0.4, -0.3, 0.5, 0.0, 0.0])
    wrong = replace(TRUE, k=0.5 * TRUE.k)
    fit = fit_model(t, x, q, wrong, wrong)
    assert fit is not None and fit.k == pytest.approx(STEP * wrong.k)


@pytest.mark.parametrize("x0", [[0.4, -0.3, 0.5, 0.0, 0.0], [-0.6, 0.5, -2.0, 1.0, 2.0]])
def test_a_wrong_model_is_fitted_to_the_true_one(x0):
    t, x, q = motion(x0)
    wrong = replace(TRUE, k=0.5 * TRUE.k, c=1.2 * TRUE.c)
    fit = refit(t, x, q, wrong, wrong)
    assert fit.k == pytest.approx(TRUE.k, rel=2e-3)
    assert fit.c == pytest.approx(TRUE.c, rel=2e-3)
    assert fit.R == TRUE.R  # only k and c are fitted


def test_noise_on_the_measured_states_is_averaged_out():
    t, x, q = motion([0.4, -0.3, 0.5, 0.0, 0.0])
    rng = np.random.default_rng(0)
    noisy = x + rng.normal(0.0, 2e-4, x.shape)
    wrong = replace(TRUE, k=1.3 * TRUE.k)
    fit = fit_model(t, noisy, q, wrong, wrong)
    assert fit is not None
    assert abs(fit.k / TRUE.k - 1) < 0.05 and abs(fit.c / TRUE.c - 1) < 0.01


def test_no_fit_without_motion_or_near_the_singular_line():
    t, x, q = motion([0.4, -0.3, 0.5, 0.0, 0.0])
    assert fit_model(t, x, 0.0 * q, TRUE, TRUE) is None  # the rotors at rest: nothing to fit
    still = np.repeat(x[:1], len(t), axis=0)
    assert fit_model(t, still, 1e-4 * q, TRUE, TRUE) is None
    t, x, q = motion([1.45, 0.2, 0.0, 0.0, 0.0], duration=0.05, n=11)
    assert fit_model(t, x, q, TRUE, TRUE) is None  # |cos ϑ| < MIN_COS


def test_the_fit_stays_within_range_of_the_nominal_model():
    t, x, q = motion([0.4, -0.3, 0.5, 0.0, 0.0])
    nominal = replace(TRUE, k=TRUE.k / 4)
    assert refit(t, x, q, nominal, nominal).k == pytest.approx(nominal.k * RANGE)
    nominal = replace(TRUE, c=TRUE.c / 10)
    assert refit(t, x, q, nominal, nominal).c == pytest.approx(nominal.c * RANGE)


def test_k_is_held_where_the_motion_does_not_show_it():
    """Rolling in ϕ alone from ϑ = 0: the heading k turns is 0, so k stays the model's and c is
    fitted from the rolling."""
    t, x, q = motion([0.0, 0.0, 0.5, 0.0, 0.0], drive=one_pair)
    assert np.ptp(x[:, 1]) > 0.1 and np.ptp(x[:, 2]) < 1e-9  # it rolled; no heading turned
    wrong = replace(TRUE, k=2.0, c=1.3 * TRUE.c)
    fit = refit(t, x, q, wrong, wrong)
    assert fit.k == 2.0
    assert fit.c == pytest.approx(TRUE.c, rel=1e-3)
