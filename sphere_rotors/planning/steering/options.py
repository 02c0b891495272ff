"""Options of the iterative steering (Section III-B): one declaration per option."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..schema import Options, option

HALF_PI = 0.5 * math.pi
#: Step laws of :class:`SteeringOptions` (``eta_law``).
ETA_LAWS = ("auto", "constant")


@dataclass(frozen=True)
class SteeringOptions(Options):
    """Options of the iterative steering (Section III-B), each declared once below (type,
    default, range, unit, help).

    Two step laws choose the ratio η of the sub-goal ``x_i + η (x_f − x_i)``: ``"auto"`` (the
    default, globally convergent, see :func:`~sphere_rotors.planning.steering.steering_iteration`)
    bounds every circle radius r/ω by ρ ≤ ``max_radius`` (below π/4, so every circle stays off the
    singular line) and accepts a step when the original model removes at least ``contraction`` of
    the decrease η_k · e the nilpotent approximation predicts, ``e_{k+1} ≤ (1 − contraction ·
    η_k) e_k``; ``"constant"`` is the paper's constant η, with ``max_iterations``, the stall and
    divergence tests and the optional step cap ``max_step``. The automatic law derives its
    iteration budget from the distance (:func:`~sphere_rotors.planning.steering.iteration_budget`).
    """

    eta: float = option(0.6, gt=0, le=1, group="constant law",
                        help="step ratio η of the sub-goal x_i + η (x_f − x_i)")  # fmt: skip
    dT: float = option(1.0, ge=1e-2, le=1e2, unit="s",
                       help="time ΔT of one circle (ω = 2π/ΔT); a heading iteration lasts ΔT, "
                       "a position one 2 ΔT")  # fmt: skip
    tol: float = option(1e-3, ge=1e-9, le=0.1, unit="rad, R",
                        help="stopping tolerance: |ψ − ψf| in the heading part, the distance "
                        "to the goal in the position part")  # fmt: skip
    max_iterations: int = option(100, ge=1, le=10_000, group="constant law",
                                 help="iteration cap per part")  # fmt: skip
    stall_iterations: int = option(8, ge=1, le=10_000, group="constant law", echo=False,
                                   help="divergence when the error has not reached a new "
                                   "minimum for this many iterations")  # fmt: skip
    divergence_factor: float = option(10.0, gt=1, le=1e6, group="constant law", echo=False,
                                      help="divergence at once when the error exceeds this "
                                      "multiple of the initial error")  # fmt: skip
    max_step: float | None = option(None, ge=1e-6, le=1e3, unit="m", group="constant law",
                                    help="cap on the length of one step towards the sub-goal "
                                    "(the position part's; none: the paper's law)")  # fmt: skip
    eta_law: str = option(
        "auto",
        choices=ETA_LAWS,
        help="step law: auto (globally convergent) or the paper's constant η",
    )
    eta_max: float = option(1.0, gt=0, le=1, group="automatic law",
                            help="largest step ratio η_k (1: aim at the goal itself once it is "
                            "within the step bound)")  # fmt: skip
    max_radius: float = option(0.5, gt=0, lt=0.5 * HALF_PI, unit="rad", group="automatic law",
                               help="largest step bound ρ, the circle radius r/ω in the (ϑ, ϕ) "
                               "plane")  # fmt: skip
    contraction: float = option(0.5, gt=0, lt=1, group="automatic law",
                                help="share of the predicted error decrease a step must "
                                "deliver on the original model")  # fmt: skip

    @property
    def omega(self) -> float:
        return 2.0 * math.pi / self.dT

    def step_ratio(self, distance: float) -> float:
        """η of the constant law, reduced where ``max_step`` caps the step η · distance."""
        if self.max_step is None or self.eta * distance <= self.max_step:
            return self.eta
        return self.max_step / distance
