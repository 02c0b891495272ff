"""Angles on the circle: reduction modulo 2π and the branch nearest to a reference."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

TWO_PI = 2.0 * math.pi


def wrap_angle(angle: ArrayLike) -> NDArray[np.float64]:
    """Angles reduced modulo 2π into [−π, π)."""
    return (np.asarray(angle, dtype=float) + math.pi) % TWO_PI - math.pi


def nearest_branch(angle: ArrayLike, reference: ArrayLike) -> NDArray[np.float64]:
    """``angle`` shifted by a multiple of 2π to the branch nearest to ``reference``."""
    a = np.asarray(angle, dtype=float)
    return a + TWO_PI * np.round((np.asarray(reference, dtype=float) - a) / TWO_PI)
