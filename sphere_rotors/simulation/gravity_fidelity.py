"""The reduced model with the gravity torque against MuJoCo (issue 34): the fidelity check (b)
of :mod:`~sphere_rotors.simulation.checks` for a robot whose centre of mass is off its centre.

The model of :mod:`~sphere_rotors.planning.gravity_model` (pose and momentum about the contact
point) is driven by the rotor speeds MuJoCo recorded, from the pose and momentum MuJoCo had at
the first sample, and compared with MuJoCo's shell over the run; beside it the driftless model
(check (b) as it stands, which ignores the offset) and the model without each of its two small
terms, to say what each is worth. The momentum itself is compared with MuJoCo's
(:func:`~sphere_rotors.simulation.measures.momentum_about_contact`, from its bodies).
State order (ϑ, ϕ, ψ, x, y); errors in ϑ and ψ modulo 2π.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike

from ..planning.gravity_model import GravityModel
from ..planning.results import Figure
from ..planning.state import in_radii
from .checks import gravity_model_error, reduced_model_error
from .mass_offset import com_offset_of
from .measures import momentum_about_contact
from .playback import Playback
from .robot import SimRobot

#: Samples of MuJoCo's momentum compared with the model's (evenly spaced, end included).
MOMENTUM_SAMPLES = 200


@dataclass(frozen=True)
class GravityFidelity:
    """How closely a reduced model follows MuJoCo over one run of an unbalanced robot.

    Attributes
    ----------
    offset : tuple of 3 float
        The centre-of-mass offset the model was given, shell frame [m].
    seconds : float
        Length of the run [s].
    error : tuple of 5 float
        Largest |MuJoCo − the gravity model| per coordinate over the run [rad, m].
    driftless_error : tuple of 5 float
        The same for the driftless model (momentum zero, check (b)).
    without_moving_contact, without_offset_inertia : tuple of 5 float
        The gravity model without the moving contact point's term of L̇, and without the
        offset's term of I_P (empty when not computed).
    momentum_error : float
        Largest |L_model − L_MuJoCo| at :data:`MOMENTUM_SAMPLES` samples [kg m²/s].
    momentum_max : float
        Largest |L_MuJoCo| at the same samples [kg m²/s].
    R : float
        The model's radius (positions are compared in radii) [m].
    """

    offset: tuple[float, float, float]
    seconds: float
    error: tuple[float, ...]
    driftless_error: tuple[float, ...]
    without_moving_contact: tuple[float, ...]
    without_offset_inertia: tuple[float, ...]
    momentum_error: float
    momentum_max: float
    R: float = 1.0

    FIGURES: ClassVar[tuple[Figure, ...]] = (
        Figure("offset", "m", "centre-of-mass offset given to the model (shell frame)"),
        Figure("seconds", "s", "length of the run"),
        Figure("worst", "rad, R", "largest error of the gravity model, any coordinate"),
        Figure("driftless_worst", "rad, R", "largest error of the driftless model"),
        Figure("momentum_error", "kg m²/s", "largest |L_model − L_MuJoCo|"),
        Figure("momentum_max", "kg m²/s", "largest |L_MuJoCo|"),
    )

    def largest(self, errors: tuple[float, ...]) -> float:
        """The largest of per-coordinate ``errors``, positions in radii (nan if none)."""
        return max(in_radii(errors, self.R)) if errors else float("nan")

    @property
    def worst(self) -> float:
        """Largest error of the gravity model, any coordinate, positions in radii."""
        return self.largest(self.error)

    @property
    def driftless_worst(self) -> float:
        """Largest error of the driftless model, any coordinate, positions in radii."""
        return self.largest(self.driftless_error)


def gravity_fidelity(
    playback: Playback, robot: SimRobot, offset: ArrayLike | None = None, *,
    terms: bool = True, rtol: float = 1e-12,
) -> GravityFidelity:  # fmt: skip
    """Compare the gravity model with MuJoCo over ``playback`` of ``robot`` (module docstring).

    Parameters
    ----------
    playback : Playback
        A MuJoCo run (at least two samples).
    robot : SimRobot
        The robot simulated; its own reduced-model parameters (``robot.params``, with Jr) and
        gravity are the model's.
    offset : array_like, optional
        The offset the model is given (shell frame, m); by default the plant's true one, read from
        MuJoCo's bodies (:func:`~sphere_rotors.simulation.mass_offset.com_offset_of`).
    terms : bool
        Also integrate the model without each small term (two more integrations).
    rtol : float
        Relative tolerance of the integration (absolute: 1e-12). At 1e-12 the integration's
        error (3e-9 over 4 s) is below MuJoCo's own against the driftless model on the balanced
        robot; at 1e-10 it is 7e-8, in half the time.
    """
    tr = playback.trace
    if len(tr) < 2:
        raise ValueError("gravity_fidelity needs a run of at least two samples")
    d = com_offset_of(robot.model) if offset is None else np.asarray(offset, dtype=float)
    model = GravityModel(robot.params, tuple(d), g=robot.gravity)
    err, L = gravity_model_error(playback, robot, model, rtol=rtol)
    others: list[tuple[float, ...]] = [(), ()]
    if terms:  # each from the full model's momentum at the start, as MuJoCo's
        others = [gravity_model_error(playback, robot, replace(model, **{flag: False}), L0=L[0],
                                      rtol=rtol)[0]
                  for flag in ("moving_contact", "offset_inertia")]  # fmt: skip
    t = np.asarray(tr.t, dtype=float)
    n = t.size
    idx = np.unique(np.linspace(0, n - 1, min(n, MOMENTUM_SAMPLES)).round().astype(int))
    measured = momentum_about_contact(robot, playback.qpos[idx], playback.qvel[idx])
    return GravityFidelity(
        offset=(float(d[0]), float(d[1]), float(d[2])), seconds=float(t[-1] - t[0]), error=err,
        driftless_error=reduced_model_error(tr, robot.params), without_moving_contact=others[0],
        without_offset_inertia=others[1],
        momentum_error=float(np.linalg.norm(measured - L[idx], axis=1).max()),
        momentum_max=float(np.linalg.norm(measured, axis=1).max()), R=robot.params.R,
    )  # fmt: skip
