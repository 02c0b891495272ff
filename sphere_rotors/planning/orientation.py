"""Orientation of the sphere from the contact coordinates, eqs. (1)-(3), and back.

Conventions: the orientation matrix maps shell-frame vectors to base-frame vectors,
``R(ψ, ϕ, ϑ) = Rz(ψ)ᵀ Rx(ϕ)ᵀ Ry(ϑ)ᵀ = [n1 | n2 | n3]``; quaternions at this boundary are in
MuJoCo's order (w, x, y, z). The contact point on the sphere is
``c(ϑ, ϕ) = R·[−sin ϑ cos ϕ, sin ϕ, −cos ϑ cos ϕ]`` in the shell frame (south pole at ϑ = ϕ = 0).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from .angles import nearest_branch


def orientation_matrix(theta: ArrayLike, phi: ArrayLike, psi: ArrayLike) -> NDArray[np.float64]:
    """Orientation matrix ``[n1 | n2 | n3]`` of eqs. (1)-(3).

    Parameters
    ----------
    theta, phi, psi : array_like
        Contact coordinates ϑ, ϕ, ψ (broadcastable).

    Returns
    -------
    ndarray, shape (..., 3, 3)
        Rotation from the shell frame Σo to the base frame Σb.

    Notes
    -----
    The text of (1) shows ``cos ϑ cos ϕ`` as the third entry of n1; the product of the elementary
    rotations gives ``sin ϑ cos ϕ`` (checked symbolically in the tests).
    """
    # Written out rather than scipy's Rotation.from_euler: the entries are those of (1)-(3), which
    # the symbolic tests compare with the paper, and any broadcast shape of the angles is kept.
    st, ct = np.sin(theta), np.cos(theta)
    sp, cp = np.sin(phi), np.cos(phi)
    ss, cs = np.sin(psi), np.cos(psi)
    n1 = np.stack(np.broadcast_arrays(ct * cs + st * sp * ss, -ct * ss + st * sp * cs, st * cp), -1)
    n2 = np.stack(np.broadcast_arrays(cp * ss, cp * cs, -sp), -1)
    n3 = np.stack(np.broadcast_arrays(-st * cs + ct * sp * ss, st * ss + ct * sp * cs, ct * cp), -1)
    return np.stack([n1, n2, n3], axis=-1)


def contact_point_on_sphere(
    theta: ArrayLike, phi: ArrayLike, R: float = 1.0
) -> NDArray[np.float64]:
    """Contact point ``c(ϑ, ϕ)`` in the shell frame (Section II), shape (..., 3)."""
    st, ct = np.sin(theta), np.cos(theta)
    sp, cp = np.sin(phi), np.cos(phi)
    return R * np.stack(np.broadcast_arrays(-st * cp, sp, -ct * cp), -1)


def contact_angles_from_matrix(
    rot: ArrayLike, *, reference: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Invert (1)-(3): contact angles (ϑ, ϕ, ψ) from an orientation matrix.

    Parameters
    ----------
    rot : array_like, shape (..., 3, 3)
        Rotation from the shell frame to the base frame.
    reference : array_like, shape (..., 3), optional
        Angles to stay close to: ϑ and ψ are shifted by multiples of 2π to the branch nearest to it
        (use the previous sample of a trajectory to unwrap).

    Returns
    -------
    ndarray, shape (..., 3)
        (ϑ, ϕ, ψ) with ϕ in [−π/2, π/2]. The chart is singular at ϕ = ±π/2 (contact point on the
        shell's ±y axis), where ϑ and ψ are not separately defined.
    """
    # Not Rotation.as_euler: the chart is the paper's (ϑ, ϕ, ψ), unwrapped to the branch of a
    # reference, and at ϕ = ±π/2 it returns values rather than scipy's gimbal-lock warning.
    rot = np.asarray(rot, dtype=float)
    # Third row of R is (sin ϑ cos ϕ, −sin ϕ, cos ϑ cos ϕ); second column is n2.
    phi = np.arcsin(np.clip(-rot[..., 2, 1], -1.0, 1.0))
    theta = np.arctan2(rot[..., 2, 0], rot[..., 2, 2])
    psi = np.arctan2(rot[..., 0, 1], rot[..., 1, 1])
    if reference is not None:
        ref = np.asarray(reference, dtype=float)
        theta = nearest_branch(theta, ref[..., 0])
        psi = nearest_branch(psi, ref[..., 2])
    return np.stack([theta, phi, psi], axis=-1)


def matrix_from_quaternion(quat_wxyz: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix from quaternions in MuJoCo's (w, x, y, z) order (normalised first),
    shape (..., 3, 3); scipy's :class:`~scipy.spatial.transform.Rotation`."""
    q = np.asarray(quat_wxyz, dtype=float)
    flat = Rotation.from_quat(q.reshape(-1, 4), scalar_first=True).as_matrix()
    return np.asarray(flat, dtype=np.float64).reshape((*q.shape[:-1], 3, 3))


def quaternion_from_matrix(rot: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternion (w, x, y, z) with w >= 0 from a rotation matrix, shape (..., 4); scipy's
    :class:`~scipy.spatial.transform.Rotation` (canonical form)."""
    m = np.asarray(rot, dtype=float)
    flat = Rotation.from_matrix(m.reshape(-1, 3, 3)).as_quat(canonical=True, scalar_first=True)
    return np.asarray(flat, dtype=np.float64).reshape((*m.shape[:-2], 4))


def quaternion_product(a, b):
    """The Hamilton product ``a ⊗ b`` of two (w, x, y, z) quaternions, given and returned as
    their four components: plain floats, arrays (broadcast) or CasADi symbols alike, so the
    product is written once for the per-sample loops, the batched integrations and the NLP."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return (
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    )


def contact_angles_from_quaternion(
    quat_wxyz: ArrayLike, *, reference: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Contact angles (ϑ, ϕ, ψ) from a (w, x, y, z) quaternion; see :func:`contact_angles_from_matrix`."""
    return contact_angles_from_matrix(matrix_from_quaternion(quat_wxyz), reference=reference)
