"""An unknown centre-of-mass offset, estimated from the hold at the goal (issue 34).

With the centre of mass at ``r`` from the sphere's centre (world axes), gravity exerts about the
contact point the torque ``τ = m g e_z × r = m g (−r_y, r_x, 0)``: angular momentum about the
contact point is no longer conserved (:mod:`~sphere_rotors.planning.gravity`). While the robot
keeps station at the goal (:mod:`~sphere_rotors.simulation.hold`), the momentum the rotors and
the slowly moving shell carry,

.. math:: L = J_r (q̇_1 n_1 + q̇_2 n_2) + R_s I_P ω_b, \\qquad
          I_P = \\mathrm{diag}(J_{xx}, J_{xx}, J_{zz}),

(``J_xx = J_zz + M R²`` already holds the centre's height; the offset's own O(M R |d|) term
of :mod:`~sphere_rotors.planning.gravity_model` is negligible on a shell at rest) therefore grows
at the rate ``τ``: a straight line fitted to ``L(t)`` gives τ, and with it the
horizontal part of ``r`` (the vertical part exerts no torque at a level pose). Only what a robot
measures enters: the encoders' rotor speeds, the shell's attitude and the nominal model's
``M, R, Jxx, Jzz, Jr``; the first :data:`SKIP` of the hold, where its PI is still taking the
torque over, is left out. The estimate is turned into the shell frame at the hold's end, the
frame of ``[faults] com_offset_x/_y`` and ``[robot] com_offset``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from ..planning.orientation import matrix_from_quaternion
from ..planning.results import Figure
from .mjcf import ModelParams
from .trace import Trace

#: Share of the hold left out of the fit (the PI's transient, ≈ 1/(4 rad/s) of the 2 s hold).
SKIP = 0.25
#: Fewest hold samples a fit is made from.
MIN_SAMPLES = 20


@dataclass(frozen=True)
class OffsetEstimate:
    """A centre-of-mass offset estimated from the hold, beside the plant's true one.

    Attributes
    ----------
    estimate : tuple of 2 float
        The horizontal offset (shell frame x, y at the hold's end) [m].
    truth : tuple of 3 float
        The plant's centre of mass from the sphere's centre, shell frame, read from MuJoCo's
        bodies [m] (the planner is not told it).
    error : float
        |estimate − truth's x, y| [m].
    samples : int
        Hold samples in the fit.
    """

    estimate: tuple[float, float]
    truth: tuple[float, float, float]
    error: float
    samples: int

    FIGURES: ClassVar[tuple[Figure, ...]] = (
        Figure("estimate", "m", "horizontal CoM offset estimated from the hold (shell frame)"),
        Figure("truth", "m", "the plant's CoM offset from MuJoCo's bodies (shell frame)"),
        Figure("error", "m", "|estimate − truth| in x, y"),
        Figure("samples", "samples", "hold samples in the fit"),
    )


def estimate_offset(
    trace: Trace, hold: NDArray[np.bool_], physical: ModelParams, gravity: float,
    truth: NDArray[np.float64],
) -> OffsetEstimate | None:  # fmt: skip
    """Estimate the horizontal centre-of-mass offset from the hold's samples of ``trace``
    (``hold``: mask of its samples) with the nominal model ``physical`` (``M, R, Jxx, Jzz,
    Jr``) and ``gravity`` [m/s²] (module docstring); None when the hold has fewer than
    :data:`MIN_SAMPLES` samples after :data:`SKIP`."""
    t = trace.t[hold]
    if t.size < 2:
        return None
    keep = t >= t[0] + SKIP * (t[-1] - t[0])
    if keep.sum() < MIN_SAMPLES:
        return None
    t, q = t[keep], trace.rotor_speed[hold][keep]
    rot = matrix_from_quaternion(trace.quat[hold][keep])
    p = physical
    rotor = p.Jr * (q[:, 0, None] * rot[:, :, 0] + q[:, 1, None] * rot[:, :, 1])
    # The shell's body rate between samples, its momentum about the contact point at midpoints.
    r = Rotation.from_matrix(rot)
    w = (r[:-1].inv() * r[1:]).as_rotvec() / np.diff(t)[:, None]
    inertia = np.array([p.Jxx, p.Jxx, p.Jzz])  # about the contact point (Jxx = Jzz + M R²)
    momentum = 0.5 * (rotor[1:] + rotor[:-1]) + np.einsum("nij,nj->ni", rot[:-1], inertia * w)
    tm = 0.5 * (t[1:] + t[:-1])
    design = np.stack([np.ones_like(tm), tm - tm[0]], axis=1)
    coef, *_ = np.linalg.lstsq(design, momentum, rcond=None)
    tau = coef[1]
    world = np.array([tau[1], -tau[0], 0.0]) / (p.M * gravity)
    est = rot[-1].T @ world
    truth = np.asarray(truth, dtype=float)
    return OffsetEstimate(
        estimate=(float(est[0]), float(est[1])),
        truth=(float(truth[0]), float(truth[1]), float(truth[2])),
        error=float(math.hypot(est[0] - truth[0], est[1] - truth[1])),
        samples=int(tm.size),
    )
