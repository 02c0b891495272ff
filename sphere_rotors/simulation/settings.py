"""The ``[robot]`` and ``[simulation]`` settings of a scenario, each declared once.

Mujoco-free on purpose: a scenario can be read (and its settings validated) before anything
imports MuJoCo, which reads ``MUJOCO_GL`` when it is first imported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..planning.params import ParameterError
from ..planning.schema import Options, inherit, number_text, option, subset
from ..planning.timing.options import TimingOptions
from .actuators import ACTUATOR_TYPES

#: The shipped model's shell radius [m] (``models/sphere_rotors``; a test reads it from MuJoCo):
#: the bound of ``[robot] com_offset`` when the scenario does not set ``R``.
MODEL_R = 1.0


@dataclass(frozen=True)
class RobotSettings(Options):
    """``[robot]``: values that override the MJCF model (none: take the model's)."""

    k: float | None = option(None, ge=0.0, le=1e4,
                             help="inertia ratio Jxx/Jzz (0: the hypothetical kinematic case)")  # fmt: skip
    c: float | None = option(None, ge=1e-6, le=1e2,
                             help="rotor ratio Jr/Jxx")  # fmt: skip
    R: float | None = option(None, ge=1e-3, le=1e3, unit="m",
                             help="radius of the sphere")  # fmt: skip
    mu: float | None = option(None, ge=1e-3, le=1e2, name="friction",
                              help="μ, the sliding friction coefficient of the shell-floor "
                              "contact (the model's: 1)")  # fmt: skip
    com_offset: tuple[float, float, float] = option(
        (0.0, 0.0, 0.0), ge=-1e3, le=1e3, unit="m",
        help="centre of mass of the robot relative to the shell's centre, shell frame "
        "(n1, n2, n3); inside the shell, |d| < R; non-zero: planned with the gravity model "
        "between states at rest, open loop or the real-time closed loop up to 2.5e-3 R (a "
        "plant-side offset: [faults] com_offset_*)")  # fmt: skip

    def check_combination(self) -> None:
        """The centre of mass must lie inside the shell: ``|com_offset| < R`` (R the scenario's,
        else the shipped model's :data:`MODEL_R`)."""
        d = math.sqrt(sum(x * x for x in self.com_offset))
        radius = MODEL_R if self.R is None else self.R
        if d >= radius:
            raise ParameterError(
                f"com_offset: |d| = {number_text(d)} m puts the centre of mass outside the shell "
                f"(radius R = {number_text(radius)} m); it must be < R"
            )


#: Keys that moved from one section to another: (old section, key) → (new section, key). A file
#: that still has the old spelling loads, with a deprecation message naming the new key
#: (:func:`moved_key_message`).
MOVED_KEYS: dict[tuple[str, str], tuple[str, str]] = {
    ("simulation", "friction"): ("robot", "friction")
}


def moved_key_message(old: tuple[str, str], new: tuple[str, str]) -> str:
    """The deprecation message of a key written in its old section."""
    return (f"[{old[0]}] {old[1]} is deprecated: write it as [{new[0]}] {new[1]} (it is read as "
            "that now)")  # fmt: skip


@dataclass(frozen=True)
class SimulationSettings(TimingOptions):
    """``[simulation]``: MuJoCo playback and validation settings: the timing options (inherited:
    ``time_law`` and the margins) and the ones declared below. The bars of the checks and gates
    are :class:`GateOptions` (declared here)."""

    closed_loop: bool = option(False, help="also steer closed loop: receding-horizon "
                               "re-planning from the measured state, LQR feedback within each "
                               "stretch (see [feedback])")  # fmt: skip
    track_drift: bool = option(True, help="when the open-loop run fails only by drifting off "
                               "the plan (fidelity, slip, friction and force gates passed), play "
                               "the plan again with the LQR tracking of [feedback] and judge that "
                               "run (not with closed_loop)")  # fmt: skip
    planner_k_scale: float = option(1.0, ge=1e-2, le=1e2,
                                    help="the planner uses the model's k × this (a deliberately "
                                    "wrong model)")  # fmt: skip
    tolerance: float = option(
        1e-3,
        ge=1e-12,
        le=1e3,
        unit="rad, R",
        help="largest |MuJoCo − plan| per coordinate at the end of the run",
    )
    fidelity_tolerance: float = option(1e-3, ge=1e-12, le=1e3, unit="rad, R",
                                       help="largest |MuJoCo − reduced model driven by MuJoCo's "
                                       "rotor speeds| over the run")  # fmt: skip
    actuator: str = option("intvelocity", choices=ACTUATOR_TYPES, help="rotor actuator type")
    time_scale: float | None = option(None, ge=1e-2, le=1e2,
                                      help="play the plan uniformly this many times slower "
                                      "(none: time it with time_law)")  # fmt: skip
    run_tolerance: float = option(1e-3, ge=1e-12, le=1e3, unit="rad, R", group="gates",
                                  help="largest |MuJoCo − plan| per coordinate at every sample "
                                  "of the run")  # fmt: skip
    slip_tolerance: float = option(1e-4, ge=1e-12, le=1e3, unit="m/s", group="gates",
                                   help="largest slip speed of the contact point (rolling runs "
                                   "stay near 3e-7)")  # fmt: skip
    friction_gate: float = option(0.9, ge=1e-3, le=10.0, group="gates",
                                  help="largest friction demand measured in MuJoCo, as a "
                                  "fraction of μ (MuJoCo's contact force cannot leave its cone, "
                                  "so a demand beyond μ shows as the ratio pinned at μ)")  # fmt: skip
    correction_gate: float = option(0.01, ge=1e-9, le=1e3, unit="rad/s", group="gates",
                                    help="largest LQR rotor-speed correction of a tracked run "
                                    "(the 100 m benchmark pairs need 2e-5)")  # fmt: skip
    force_gate: float = option(0.99, ge=1e-3, le=1.0, group="gates",
                               help="largest rotor actuator force measured in MuJoCo, as a "
                               "fraction of forcerange (at 1 the actuator is clamped: saturated)")  # fmt: skip


@dataclass(frozen=True)
class GateOptions(Options):
    """The bars a MuJoCo run is judged by (the ``[simulation]`` keys of the same names, declared
    there): the checks' at the end of the run and of the reduced model's fidelity, and the
    gates' at every sample (:func:`~sphere_rotors.simulation.checks.gate_run`): |MuJoCo − plan| at
    the end and the reduced model's fidelity over the run, |MuJoCo − plan| at every sample, the
    slip speed of the contact point [m/s], the measured friction demand as a fraction of μ
    (MuJoCo's contact force lies in its cone by construction, so a demand beyond μ shows as the
    ratio pinned at μ and as slip: the gate sits below μ), the measured rotor actuator force as a
    fraction of forcerange (at 1 the actuator is clamped: saturated) and the largest LQR
    correction of a tracked run [rad/s]."""

    tolerance: float = inherit(SimulationSettings, "tolerance")
    fidelity_tolerance: float = inherit(SimulationSettings, "fidelity_tolerance")
    run_tolerance: float = inherit(SimulationSettings, "run_tolerance")
    slip_tolerance: float = inherit(SimulationSettings, "slip_tolerance")
    friction_gate: float = inherit(SimulationSettings, "friction_gate")
    force_gate: float = inherit(SimulationSettings, "force_gate")
    correction_gate: float = inherit(SimulationSettings, "correction_gate")

    @classmethod
    def of(cls, settings: Any) -> GateOptions:
        """The bars of any options holding them (a scenario's ``[simulation]``)."""
        return subset(settings, cls)
