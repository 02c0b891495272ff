"""Small SO(3) helpers for the filter: the hat map, the exponential and the logarithm.

Written out (Rodrigues' formula) rather than through :class:`scipy.spatial.transform.Rotation`:
the filter calls them a few times per update on single 3-vectors, where scipy's object
construction costs more than the arithmetic (the tests compare both with scipy).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

#: Below this angle [rad] exp and log use their Taylor series (no 0/0).
_SMALL = 1e-8
#: Within this of π [rad] the logarithm is taken by scipy (the axis from the symmetric part).
_NEAR_PI = 1e-4


def hat(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """The skew matrix ``[v]×`` of a 3-vector, ``[v]× w = v × w``."""
    x, y, z = float(v[0]), float(v[1]), float(v[2])
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def exp_so3(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """``exp([v]×)``: the rotation of angle |v| about v/|v|."""
    a = math.sqrt(float(v @ v))
    k = hat(v)
    if a < _SMALL:
        return np.eye(3) + k + 0.5 * (k @ k)
    return np.eye(3) + (math.sin(a) / a) * k + ((1.0 - math.cos(a)) / (a * a)) * (k @ k)


def log_so3(rot: NDArray[np.float64]) -> NDArray[np.float64]:
    """The rotation vector v with ``exp([v]×) = rot``, |v| ≤ π."""
    c = min(1.0, max(-1.0, 0.5 * (float(np.trace(rot)) - 1.0)))
    a = math.acos(c)
    w = np.array([rot[2, 1] - rot[1, 2], rot[0, 2] - rot[2, 0], rot[1, 0] - rot[0, 1]])
    if a < _SMALL:
        return 0.5 * w
    if a > math.pi - _NEAR_PI:
        return np.asarray(Rotation.from_matrix(rot).as_rotvec(), dtype=float)
    return (a / (2.0 * math.sin(a))) * w
