"""The momentum about the contact point held to the plan's, for a known centre-of-mass offset.

With an offset d, gravity changes the angular momentum L about the contact point (the gravity
model, :mod:`~sphere_rotors.planning.gravity_model`: L̇ = m g e3 × r − m v_P × v_G), and the
gravity plan (:class:`~sphere_rotors.planning.optimal.gravity_path.GravityPath`) carries the
L(t) its motion needs. The plant's L differs from it when the offset is not exactly the
planner's (issue 34: known to within 20 %), or after a push. The LQR's rotor corrections cannot
change L (they are internal torques), so a mismatch ΔL stays and, by (7), ω = I_P⁻¹ (L − Jr h)
takes the shell off the plan. Rotor speeds (n1 · ΔL, n2 · ΔL) / Jr added to the command put the
mismatch into the rotors: the shell moves as planned (the part along n3 cannot be held).

The measurement is what a robot has: the shell's mean rate over the last control period from
two attitudes, and the rotors' mean speed over the same period from two encoder angles (the two
terms are each about Jr q̇ and cancel in L, so they must cover the same interval). The mismatch
is low-passed by ``gain`` per update; the added speeds move at most ``rate`` per update.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..estimation.so3 import log_so3
from ..planning.gravity_model import GravityModel
from ..planning.orientation import matrix_from_quaternion
from ..planning.plan import Plan, timing

#: Share of the measured mismatch taken per update (0.1 at 5 ms: a 50 ms time constant, the
#: stop loop's measured ``momentum_gain``).
GAIN = 0.1


def plan_momentum(plan: Plan, t: NDArray[np.float64], scale: float = 1.0) -> NDArray[np.float64]:
    """L(t) of ``plan`` at real times ``t`` (plan time × ``scale``), world axes (N, 3) [kg m²/s]:
    its gravity pieces' momentum, 0 on driftless pieces (the driftless model's L) and outside."""
    tt = np.asarray(t, dtype=float) / scale
    out = np.zeros((tt.shape[0], 3))
    for seg in plan.segments:
        m = (tt >= seg.t0) & (tt <= seg.t1)
        if not m.any() or not any(hasattr(p, "momentum") for p in seg.pieces):
            continue
        nominal, _ = timing(plan.timing, (tt[m] - seg.t0) / seg.duration)
        idx, local = seg._locate(nominal * seg.duration)
        rows = np.flatnonzero(m)
        for j, piece in enumerate(seg.pieces):
            k = idx == j
            if k.any() and hasattr(piece, "momentum"):
                out[rows[k]] = piece.momentum(local[k])
    return out


class MomentumHold:
    """The rotor speeds that hold the measured L to the plan's (module docstring; mutable, as a
    filter's state is).

    Parameters
    ----------
    model : GravityModel
        The planner's gravity model (its inertia about the contact point and Jr).
    period : float
        The control period [s].
    rate : float
        Largest change of the added speeds per update [rad/s].
    gain : float
    """

    def __init__(self, model: GravityModel, period: float, rate: float, gain: float = GAIN):
        self.model, self.period, self.rate, self.gain = model, period, rate, gain
        self.mismatch = np.zeros(3)
        self.speeds = np.zeros(2)
        self._last: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None

    def step(self, quat, angles, plan: Plan, t: float, scale: float, *,
             ended: bool) -> NDArray[np.float64]:  # fmt: skip
        """The added rotor speeds at real time ``t`` from the start of ``plan`` (played at
        ``scale``): :meth:`update` against the plan's L at the middle of the last period, or,
        once the plan has ``ended``, the speeds held (off the rest set the torque would wind
        the rotors up while its part along n3 turns the shell)."""
        if ended:
            return self.speeds
        mid = np.array([max(t - 0.5 * self.period, 0.0)])
        return self.update(quat, angles, plan_momentum(plan, mid, scale)[0])

    def update(self, quat, angles, planned: NDArray[np.float64]) -> NDArray[np.float64]:
        """The added rotor speeds after one measurement: attitude ``quat`` (w, x, y, z) and encoder
        angles ``angles`` now, ``planned`` the plan's L at the middle of the last period."""
        rot = matrix_from_quaternion(np.asarray(quat, dtype=float)[None])[0]
        ang = np.asarray(angles, dtype=float)
        last, self._last = self._last, (rot, ang)
        if last is None:
            return self.speeds
        r0, a0 = last
        h = self.period
        omega = log_so3(rot @ r0.T) / h  # the world rotation over the period, as a mean rate
        mid = 0.5 * (rot + r0)
        qdot = (ang - a0) / h
        L = self.model.momentum(mid, omega, qdot)
        self.mismatch = self.mismatch + self.gain * (L - planned - self.mismatch)
        n = rot[:, :2]
        want = n.T @ self.mismatch / self.model.params.Jr
        self.speeds = self.speeds + np.clip(want - self.speeds, -self.rate, self.rate)
        return self.speeds
