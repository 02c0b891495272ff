"""Options of the optimal refinement of a plan (:mod:`sphere_rotors.planning.refine`), declared
once: the planner's ``[planner]`` table takes four of them from here."""

from __future__ import annotations

import math
from dataclasses import dataclass

from .params import ParameterError
from .schema import Options, option

#: Measures the refinement can minimise.
OBJECTIVES = ("rotor_effort", "rolling_distance", "peak_rotor_speed")


@dataclass(frozen=True)
class RefineOptions(Options):
    """Options of :func:`refine_plan`, each declared once below. The first four are also the
    planner's (``[planner]`` keys ``optimize``, ``max_theta``, ``refine_duration`` and
    ``max_rotor_speed``); ``refine_duration`` and ``max_rotor_speed`` exclude each other."""

    objective: str = option("rotor_effort", choices=OBJECTIVES, name="optimize",
                            group="refinement", help="the measure the refinement minimises "
                            "(see the module notes)")  # fmt: skip
    max_theta: float = option(1.4, gt=0, lt=math.pi / 2, unit="rad", group="refinement",
                              help="singular-line margin: |ϑ|, |ϕ| stay at or below this "
                              "throughout the refined motion")  # fmt: skip
    duration: float | None = option(None, ge=1e-2, le=1e5, unit="s", name="refine_duration",
                                    group="refinement", help="duration of the refined motion "
                                    "(none: the steering plan's)")  # fmt: skip
    max_rotor_speed: float | None = option(None, ge=1e-2, le=1e4, unit="rad/s",
                                           group="refinement",
                                           help="rotor speed limit: the refined plan gets the "
                                           "minimum duration at which max |q̇_i| equals it")  # fmt: skip
    modes: int = option(12, ge=2, help="sine modes M per input")
    nodes: int = option(96, ge=16, help="Chebyshev-Lobatto nodes of the quadrature grid")
    coarse_modes: int = option(4, ge=1, help="modes of the coarse basis every guess is tried on")
    starts: int = option(16, ge=1, help="guesses tried: the fit of the steering plan and "
                         "starts − 1 perturbations of it")  # fmt: skip
    keep: int = option(3, ge=1, help="distinct coarse optima carried through to the full basis")
    tol: float = option(1e-3, gt=0, help="largest accepted final error per coordinate "
                        "(the planner's tol)")  # fmt: skip
    max_iterations: int = option(300, ge=1, help="SLSQP iteration cap per start")
    seed: int = option(0, help="seed of the perturbed guesses (the refinement is deterministic)")

    def check_combination(self) -> None:
        if self.max_rotor_speed is not None and self.duration is not None:
            raise ParameterError("give refine_duration or max_rotor_speed, not both")
