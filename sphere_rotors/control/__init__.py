"""The controller layer: what runs on the robot's computer, between its sensors and its rotors.

A :class:`~sphere_rotors.control.controller.Controller` turns a measurement and the time into a
rotor speed command (``step(measurement, time) -> q̇``); it knows the planning layer and nothing
of MuJoCo, so the simulation drives it exactly as a robot would (issue 33):

- :class:`~sphere_rotors.control.controller.ReplanController` re-plans from the measured moving
  state at a fixed period, warm-started (:mod:`~sphere_rotors.planning.optimal.replan`), and
  plays the plan's speeds;
- :class:`~sphere_rotors.control.realtime.RealtimeController` adds the compute budget charged as
  latency and time-varying LQR along the current plan: the controller of ``[feedback] loop =
  "realtime"`` (:func:`~sphere_rotors.simulation.realtime.steer_realtime`).
"""

from .controller import Controller, Measurement, ReplanController, ReplanLog
from .realtime import RealtimeController, ReplanRecord

__all__ = [
    "Controller",
    "Measurement",
    "RealtimeController",
    "ReplanController",
    "ReplanLog",
    "ReplanRecord",
]
