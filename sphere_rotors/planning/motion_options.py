"""Options of the minimum-time optimiser (:mod:`sphere_rotors.planning.optimal`), declared once:
a scenario's ``[optimal]`` table, the ``--optimal-*`` flags, the ``optimal_*`` campaign columns.

Apart from the optimiser so that reading a scenario does not import it.
"""

from __future__ import annotations

from dataclasses import dataclass

from .schema import Options, option

#: The solvers a re-plan of the real-time loop can use
#: (:mod:`sphere_rotors.planning.optimal.replan`; ``[feedback] solver``).
SOLVERS = ("ipopt", "ipopt-lbfgs", "fatrop", "sqp-qrqp", "sqp-osqp", "sqp-hpipm")


@dataclass(frozen=True)
class MotionOptions(Options):
    """Options of :func:`~sphere_rotors.planning.optimal.plan_fastest`, the minimum-time
    optimiser: a scenario's ``[optimal]`` table (the planner's ``method`` chooses whether it
    runs)."""

    intervals: int = option(16, ge=4, le=200,
                            help="collocation intervals per phase (two phases)")  # fmt: skip
    starts: int = option(4, ge=1, le=20,
                         help="guesses per round (at most the 4 cruise junctions with a cruise, "
                         "the 3 lateral bends without); two rounds (plain, perturbed) under the "
                         "time cap, then two under the cap with twice the slack; the first that "
                         "converges wins")  # fmt: skip
    time_cap: float = option(1.6, ge=1.0, le=100.0,
                             help="the total time may be at most time_cap × the rest-to-rest "
                             "lower bound + time_slack (beyond it lie detours)")  # fmt: skip
    time_slack: float = option(2.0, ge=0.0, le=1e3, unit="s",
                               help="see time_cap")  # fmt: skip
    chart_margin: float = option(0.1, gt=0.0, lt=0.5, unit="rad",
                                 help="|ϕ| ≤ π/2 − this: keeps the path off the contact chart's "
                                 "own singular points (not a margin on ϑ: ϑ = ±π/2 is crossed)")  # fmt: skip
    tol: float = option(1e-3, gt=0.0, le=1.0,
                        help="largest accepted final error per coordinate (ϑ, ψ modulo 2π)")  # fmt: skip
    stall_stop: bool = option(False,
                              help="stop IPOPT once the time stalls at an acceptable point "
                              "(the same iterates, fewer of them; optimal/transcription.py EARLY)")  # fmt: skip
