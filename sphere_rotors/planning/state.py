"""The state x = (ϑ, ϕ, ψ, x, y) of the contact coordinates: names, validation, angle branches.

One home for what every layer needs to know about the state (Section II): its order, names and
units, which entries are angles on the circle (ϑ and ψ; ϕ stays in [−π/2, π/2] by the chart), the
singular line ϑ = ±π/2 (with the chart singularity ϕ = ±π/2 on the same great circle), and how to
compare, wrap and unwrap angles along a trajectory.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .angles import TWO_PI, wrap_angle
from .params import ParameterError
from .schema import number_text

#: Field names, in state order (CSV columns, JSON keys, Rerun entity names).
STATE_NAMES: tuple[str, ...] = ("theta", "phi", "psi", "x", "y")
#: The paper's symbols, in state order.
STATE_SYMBOLS: tuple[str, ...] = ("ϑ", "ϕ", "ψ", "x", "y")
#: Units, in state order.
STATE_UNITS: tuple[str, ...] = ("rad", "rad", "rad", "m", "m")
#: ϑ and ψ live on the circle: compared modulo 2π and unwrapped along trajectories.
CIRCLE_ANGLES: tuple[int, int] = (0, 2)
#: A start or goal closer than this to the singular line (|cos ϑ cos ϕ| below it) is rejected.
SINGULAR_MARGIN = 1e-6
#: Largest |ϑ|, |ϕ|, |ψ| [rad] of a start or goal: beyond it an angle has lost the precision
#: that its reduction modulo 2π needs (1e4 rad keeps ~1e-12 rad).
MAX_ANGLE = 1e4
#: Largest |x|, |y| [m] of a start or goal.
MAX_POSITION = 1e6


def error_scale(R: float) -> NDArray[np.float64]:
    """What a per-coordinate error (ϑ, ϕ, ψ, x, y) is divided by before it is compared with a
    tolerance: 1 for the angles, the radius R for the positions. Every tolerance (the planner's
    ``tol``, the checks' ``tolerance``, ``fidelity_tolerance`` and ``run_tolerance``) is in
    radians and radii, so that a robot of R = 1 mm is not "converged" 0.87 radii from its goal
    with ``tol = 1e-3``."""
    return np.array([1.0, 1.0, 1.0, R, R])


def in_radii(errors: ArrayLike, R: float) -> tuple[float, ...]:
    """Per-coordinate errors with the positions in units of R (:func:`error_scale`)."""
    return tuple(float(v) for v in np.asarray(errors, dtype=float) / error_scale(R))


def state_labels() -> tuple[str, ...]:
    """``"ϑ [rad]"``, ... ``"y [m]"``: axis labels in state order."""
    return tuple(f"{s} [{u}]" for s, u in zip(STATE_SYMBOLS, STATE_UNITS, strict=True))


def check_state(name: str, state: ArrayLike) -> NDArray[np.float64]:
    """Validate a start or goal: five finite numbers, off the singular line ϑ = ±π/2 (and off the
    chart singularity ϕ = ±π/2, which lies on the same great circle of the shell).

    Raises
    ------
    ParameterError
        Naming ``name`` and the offending coordinate.
    """
    try:
        s = np.asarray(state, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be 5 numbers (ϑ, ϕ, ψ, x, y), got {state!r}") from None
    if s.shape != (5,):
        raise ParameterError(f"{name} must be 5 numbers (ϑ, ϕ, ψ, x, y), got shape {s.shape}")
    for i, (label, v) in enumerate(zip(STATE_SYMBOLS, s, strict=True)):
        if not math.isfinite(v):
            raise ParameterError(f"{name} {label} must be finite, got {v}")
        bound, unit = (MAX_ANGLE, "rad") if i < 3 else (MAX_POSITION, "m")
        if abs(v) > bound:
            raise ParameterError(
                f"{name} {label} = {number_text(v)} is beyond ±{number_text(bound)} {unit}"
            )
    if abs(math.cos(s[0]) * math.cos(s[1])) < SINGULAR_MARGIN:
        raise ParameterError(
            f"{name} is on the singular line: cos ϑ cos ϕ = {math.cos(s[0]) * math.cos(s[1]):.2e} "
            "(ϑ = ±π/2 or ϕ = ±π/2, contact point in the rotors' plane)"
        )
    return s


def wrapped_difference(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """``a − b`` per coordinate (shape (..., 5)) with ϑ and ψ taken modulo 2π into [−π, π)."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    for j in CIRCLE_ANGLES:
        d[..., j] = wrap_angle(d[..., j])
    return d


def branch_shift(state: ArrayLike, reference: ArrayLike) -> NDArray[np.float64]:
    """What to add to ``state`` (shape (5,)) to put its ϑ and ψ on the branch of ``reference``:
    the multiples of 2π nearest to their differences, zeros for ϕ, x, y. A plan reaches the goal
    modulo 2π (ψ = 1.5 − 2π for a goal ψ = 1.5 when that turn is shorter); printed shifted, the
    two read alike."""
    d = np.asarray(reference, dtype=float) - np.asarray(state, dtype=float)
    out = np.zeros(d.shape)
    for j in CIRCLE_ANGLES:
        out[j] = TWO_PI * np.round(d[j] / TWO_PI)
    return out


def unwrap_angles(angles: ArrayLike, reference: ArrayLike | None = None) -> NDArray[np.float64]:
    """Unwrap ϑ and ψ along a trajectory of samples, shape (N, 3) (ϑ, ϕ, ψ) or (N, 5).

    With ``reference`` (a state or angle triple), the unwrapped ϑ and ψ start on the branch
    nearest to it; ϕ is left alone (the chart keeps it in [−π/2, π/2]).
    """
    a = np.array(angles, dtype=float)
    for j in CIRCLE_ANGLES:
        a[:, j] = np.unwrap(a[:, j])
        if reference is not None and a.shape[0]:
            ref = float(np.asarray(reference, dtype=float)[j])
            a[:, j] += TWO_PI * round((ref - a[0, j]) / TWO_PI)
    return a
