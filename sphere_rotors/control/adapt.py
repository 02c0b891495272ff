r"""The planner's model fitted to the measured motion: the two parameters (k, c) of (11)-(12).

The reduced model is linear in ``c`` and in ``c k`` along a measured path: with
``u = c a(x, q̇)`` (the inverse of (11), :func:`~sphere_rotors.planning.model.
inputs_from_rotor_speeds` at ``c = 1``) and the fields of (12),

.. math::

    Δϑ = c ∫ a_1, \quad Δϕ = c ∫ a_2, \quad
    Δψ = c ∫ \sin ϕ\, a_1 + c k ∫ (\sec ϕ \tan ϑ\, a_2 − \sin ϕ\, a_1),

    Δx / R = c ∫ (\sin ψ\, a_2 − \cos ϕ \cos ψ\, a_1), \quad
    Δy / R = c ∫ (\cos ϕ \sin ψ\, a_1 + \cos ψ\, a_2),

integrals over a window of measured states and rotor encoder speeds (trapezoids; integrating
averages the estimate's noise out). Least squares in ``θ = (c, c k)``, pulled toward the
current model with a weight (the prior), give the fitted model. The window must have moved
(its integrals above :data:`MIN_MOTION`) and stay off the singular line (``|cos ϑ|``,
``|cos ϕ|`` above :data:`MIN_COS`): else no fit. k shows only in the heading turned by
``c k ∫ (sec ϕ tan ϑ a_2 − sin ϕ a_1)``, which vanishes near ϑ = ϕ = 0: below
:data:`MIN_MOTION` of it k is held and c alone fitted from the other rows (a campaign case's k went 4.1 → 10.2 on
such a window). State order (ϑ, ϕ, ψ, x, y).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from ..planning.model import inputs_from_rotor_speeds
from ..planning.params import RobotParams

#: Least rolling in a window for a fit [rad]: the integrals of ``a`` must exceed this.
MIN_MOTION = 0.05
#: Samples this close to the singular line (or ϕ = ±π/2) stop a fit.
MIN_COS = 0.2
#: Fitted parameters stay within this factor of the nominal ones (and k > 1, (12)).
RANGE = 3.0
#: One fit changes k or c by at most this factor.
STEP = 1.5


def fit_model(times: NDArray[np.float64], states: NDArray[np.float64],
              speeds: NDArray[np.float64], current: RobotParams, nominal: RobotParams,
              prior: float = 1e-3) -> RobotParams | None:  # fmt: skip
    """``current`` with (k, c) fitted to a window of measurements (the module docstring).

    Parameters
    ----------
    times : ndarray, shape (N,)
    states : ndarray, shape (N, 5)
        Measured (estimated) states, angles unwrapped.
    speeds : ndarray, shape (N, 2)
        Rotor pair speeds q̇ [rad/s] (the encoders).
    current : RobotParams
        The model now (the prior's centre).
    nominal : RobotParams
        The planner's model at the start (the fit stays within :data:`RANGE` of it).
    prior : float
        Weight of the prior, in units of the rows' (rad²).

    Returns
    -------
    RobotParams or None
        None when the window did not move enough or came near the singular line.
    """
    x = np.asarray(states, dtype=float)
    th, ph, ps = x[:, 0], x[:, 1], x[:, 2]
    if len(times) < 3 or min(np.abs(np.cos(th)).min(), np.abs(np.cos(ph)).min()) < MIN_COS:
        return None
    a = inputs_from_rotor_speeds(x, speeds, 1.0)
    a1, a2 = a[:, 0], a[:, 1]
    sph, cph = np.sin(ph), np.cos(ph)
    spsi, cpsi = np.sin(ps), np.cos(ps)
    fields = np.stack([a1, a2, sph * a1, np.tan(th) / cph * a2 - sph * a1,
                       spsi * a2 - cph * cpsi * a1, cph * spsi * a1 + cpsi * a2], 1)  # fmt: skip
    dt = np.diff(times)[:, None]
    f = np.sum(0.5 * (fields[1:] + fields[:-1]) * dt, axis=0)
    if max(abs(f[0]), abs(f[1])) < MIN_MOTION:
        return None
    d = x[-1] - x[0]
    R = current.R
    w = np.sqrt(prior)
    if abs(current.k * current.c * f[3]) >= MIN_MOTION:
        #     c      c k
        A = np.array([[f[0], 0.0], [f[1], 0.0], [f[2], f[3]], [f[4], 0.0], [f[5], 0.0]])
        b = np.array([d[0], d[1], d[2], d[3] / R, d[4] / R])
        centre = np.array([current.c, current.c * current.k])
        theta = np.linalg.lstsq(np.vstack([A, w * np.eye(2)]), np.concatenate([b, w * centre]),
                                rcond=None)[0]  # fmt: skip
        c_fit, k_fit = float(theta[0]), float(theta[1] / theta[0])
    else:
        # Too little heading change that k makes (ϑ, ϕ near 0): k is not seen; c alone, from
        # the rows without k (ψ's would carry k's error into c).
        a_c = np.array([f[0], f[1], f[4], f[5]])
        b = np.array([d[0], d[1], d[3] / R, d[4] / R])
        c_fit = float((a_c @ b + prior * current.c) / (a_c @ a_c + prior))
        k_fit = current.k
    # One window moves the model by at most STEP (a window's noise or an unmodelled fault must
    # not throw it far), and never beyond RANGE of the nominal one.
    c_fit = float(np.clip(c_fit, current.c / STEP, current.c * STEP))
    k_fit = float(np.clip(k_fit, current.k / STEP, current.k * STEP))
    c = float(np.clip(c_fit, nominal.c / RANGE, nominal.c * RANGE))
    k = float(np.clip(k_fit, max(1.0 + 1e-3, nominal.k / RANGE), nominal.k * RANGE))
    if not (np.isfinite(c) and np.isfinite(k)):
        return None
    return replace(current, c=c, k=k)
