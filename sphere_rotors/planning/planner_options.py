"""Options of the full planner: the flat ``[planner]`` table of a scenario file.

:class:`PlannerOptions` is the steering's options (inherited, not repeated) plus what the whole
strategy of Fig. 3 adds: the planning method (the minimum-time motion or the steering strategy
alone), a separate η and step cap per part, the timing law of remark 2, the rate
of the trivial manoeuvres, and the optimal refinement (declared once in
:class:`~sphere_rotors.planning.refine.RefineOptions`).
"""

from __future__ import annotations

from dataclasses import dataclass

from .plan import TIMING_LAWS
from .refine_options import RefineOptions
from .schema import inherit, option, options_of, subset
from .steering.options import SteeringOptions

#: Planning methods: the minimum-time motion through the singular line (planning/optimal, with
#: the steering plan as its warm start and fallback), or the paper's steering strategy alone.
METHODS = ("optimal", "steering")


@dataclass(frozen=True)
class PlannerOptions(SteeringOptions):
    """Options of :func:`~sphere_rotors.planning.planner.plan_motion`: those of
    :class:`~sphere_rotors.planning.steering.SteeringOptions` (shared by both parts, as in
    Section III-C; ``max_step`` caps the position part) and the ones declared below."""

    method: str = option("optimal", choices=METHODS,
                         help="optimal: the minimum-time motion through the singular line under "
                         "the robot's limits (the steering plan is its fallback, kept when it "
                         "cannot improve on it); steering: the paper's strategy of Fig. 3 alone")  # fmt: skip
    eta_position: float | None = option(None, gt=0, le=1, group="constant law",
                                        help="η of the position part (none: eta)")  # fmt: skip
    max_heading_step: float | None = option(None, ge=1e-6, le=1e3, unit="rad",
                                            group="constant law",
                                            help="cap on one step of the heading part")  # fmt: skip
    timing: str = option("linear", choices=TIMING_LAWS,
                         help="timing law: the paper's constant-speed laws, or quintic "
                         "(remark 2: the same path, rotor speeds start and end every iteration "
                         "at 0)")  # fmt: skip
    trivial_rate: float = option(0.5, ge=1e-3, le=1e2, unit="rad/s", echo=False,
                                 help="mean rolling rate of the trivial manoeuvres")  # fmt: skip
    wrap_heading: bool = option(True, echo=False,
                                help="steer ψ to the goal's heading modulo 2π by the shortest "
                                "turn")  # fmt: skip
    optimize: str | None = inherit(RefineOptions, "objective", default=None,
                                   help="refine the converged plan for this measure "
                                   "(none: keep the steering plan)")  # fmt: skip
    max_theta: float = inherit(RefineOptions, "max_theta")
    refine_duration: float | None = inherit(RefineOptions, "duration")
    max_rotor_speed: float | None = inherit(RefineOptions, "max_rotor_speed")

    def check_combination(self) -> None:
        if self.optimize is not None:  # the refinement's own rule (duration or speed limit)
            self.refine_options()

    def refine_options(self) -> RefineOptions:
        """The refinement's options: ``optimize`` with its margin, duration and rotor speed
        limit, and the planner's ``tol``."""
        return RefineOptions(
            objective=self.optimize or "rotor_effort", max_theta=self.max_theta,
            duration=self.refine_duration, max_rotor_speed=self.max_rotor_speed, tol=self.tol,
        )  # fmt: skip

    def steering(self, part: str) -> SteeringOptions:
        """The :class:`~sphere_rotors.planning.steering.SteeringOptions` of one part: these
        options, with ``eta_position`` and ``max_heading_step`` applied to their part."""
        if part == "position":
            eta = self.eta if self.eta_position is None else self.eta_position
            return subset(self, SteeringOptions, eta=eta)
        return subset(self, SteeringOptions, max_step=self.max_heading_step)


#: Options that only the constant law reads, with their defaults (a warning names the ones set
#: to something else under the automatic law).
CONSTANT_LAW_DEFAULTS = {o.name: o.default for o in options_of(PlannerOptions)
                         if o.group == "constant law"}  # fmt: skip
