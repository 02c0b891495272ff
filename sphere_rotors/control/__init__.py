"""The controller layer: what runs on the robot's computer, between its sensors and its rotors.

A :class:`~sphere_rotors.control.controller.Controller` turns a measurement and the time into a
rotor speed command (``step(measurement, time) -> q̇``); it knows the planning layer and nothing
of MuJoCo, so the simulation drives it exactly as a robot would. A sketch for now (issue 33):
:class:`~sphere_rotors.control.controller.ReplanController` re-plans from the measured moving
state at a fixed period, warm-started (:mod:`~sphere_rotors.planning.optimal.replan`); the
simulation's closed loop does not use it yet.
"""

from .controller import Controller, Measurement, ReplanController, ReplanLog

__all__ = ["Controller", "Measurement", "ReplanController", "ReplanLog"]
