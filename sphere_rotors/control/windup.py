"""Anti-windup of the rotor servos' set-points, from the encoders and the controller's own commands.

The rotor pairs are driven by integrating velocity servos: the set-point ``s`` is the integral of
the speed command, and the servo's torque ``kp (s − θ) − kv θ̇`` is clamped to its force range
``F``. The torque saturates where the set-point error ``e = s − θ`` leaves

    ``(kv / kp) θ̇ ± F / kp``

(``F / kp`` is 2 × 10⁻³ rad on the shipped model, ``kv / kp`` 4.7 ms). A pair that cannot follow
its command (a weak pair, a command beyond what the friction or its force allows) winds its
set-point up beyond that window; when it catches up, the stored error drives it past the command
at full torque, and the error swings back: robustness case 23 (a pair at 0.92 of its force)
swung its rotors between ± 65 rad/s with its command near 0, for 300 plans, in both loops.

:class:`SetpointWindow` keeps the set-point error within the window widened by ``margin``: a
command that would push it further is cut to what keeps it at the edge (back-calculation).
The controller knows ``s`` only as the integral of its own commands (a command lag or noise
moves the servo's true set-point from it by about lag × speed: 0.3 rad for 5 ms at 60 rad/s),
so the margin is wide (:data:`MARGIN`): the window acts only on a windup, never on tracking.

State order (ϑ, ϕ, ψ, x, y); rotor pair speeds (q̇1, q̇2) in rad/s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: At rest the servos' set-point error goes out over HOLD_TAU [s], at most HOLD_MAX [rad/s]
#: (:func:`setpoint_hold`).
HOLD_TAU, HOLD_MAX = 0.1, 20.0
#: Set-point error allowed beyond the torque's window [rad]: above the error a 5 ms command lag
#: puts between the controller's integral and the servo's set-point at 60 rad/s (0.3 rad).
MARGIN = 0.5


@dataclass(frozen=True)
class SetpointWindow:
    """The set-point error window of one pair's integrating servo (the module text).

    Attributes
    ----------
    damping : float
        ``kv / kp`` [s]: the error that holds a speed against the servo's damping.
    saturation : float
        ``F / kp`` [rad]: the error beyond that at which the torque reaches its range.
    margin : float
        Error allowed beyond the torque's window [rad].
    """

    damping: float
    saturation: float
    margin: float = MARGIN

    @classmethod
    def of_servo(cls, lead: tuple[float, float], force_limit: float, Jr: float,
                 margin: float = MARGIN) -> SetpointWindow | None:  # fmt: skip
        """The window of servos with the set-point lead ``(kv / kp, Jr / kp)``
        (:attr:`~sphere_rotors.simulation.robot.SimRobot.servo_lead`) and force range
        ``force_limit``; None for velocity actuators (no set-point) or an unlimited force."""
        if lead[1] <= 0.0 or not 0.0 < force_limit < float("inf"):
            return None
        return cls(damping=lead[0], saturation=force_limit * lead[1] / Jr, margin=margin)

    def command(self, u: float, setpoint: float, angle: float, speed: float, h: float) -> float:
        """The command ``u`` [rad/s] to hold for ``h`` [s], cut so that the set-point error after
        it (the set-point ``setpoint`` plus ``u h``, the rotor at ``angle`` moving at ``speed``)
        stays within the window."""
        centre = angle + speed * h + self.damping * speed - setpoint
        half = self.saturation + self.margin
        return min(max(u, (centre - half) / h), (centre + half) / h)


def setpoint_hold(
    setpoint: ArrayLike, angles: ArrayLike, lead: ArrayLike = 0.0
) -> NDArray[np.float64]:
    """The command [rad/s] that takes the servos' set-point error (``setpoint``, the integral of
    the commands, less the encoder ``angles``, less the ``lead`` a held speed needs) out over
    :data:`HOLD_TAU`, at most :data:`HOLD_MAX`. An integrating servo whose force saturated in
    the motion would turn its error off at what should be rest (a pair ran on at 27-34 rad/s
    with its command at 0)."""
    error = np.asarray(setpoint, dtype=float) - angles - lead
    return -np.clip(error / HOLD_TAU, -HOLD_MAX, HOLD_MAX)
