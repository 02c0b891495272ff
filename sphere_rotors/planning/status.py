"""One vocabulary for outcomes: of a steering part or plan, of a MuJoCo playback, of a closed loop
(:class:`Status`), and the verdict of a whole run (:class:`Verdict`).

Non-convergence and failed runs are results with a :class:`Status` and a message naming the
cause, never exceptions.
"""

from __future__ import annotations

import enum


class Status(enum.Enum):
    """Outcome of a planning part, a plan, a playback or a closed-loop run."""

    # Planning (Section III-B): a steering part or the whole plan.
    CONVERGED = "converged"
    MAX_ITERATIONS = "max_iterations"
    DIVERGED = "diverged"
    SINGULAR = "singular"
    # The optimal motion (planning/optimal): it could not improve on the steering plan, which
    # is kept (the plan's own status stays the steering's).
    FALLBACK = "fallback"
    # Playback in MuJoCo.
    OK = "ok"
    COMMAND_RANGE = "command_range"
    UNSTABLE = "unstable"
    SATURATED = "saturated"
    # Time planning: no timing of the path satisfies the robot's limits.
    INFEASIBLE = "infeasible"
    # Closed loop: a playback failed or a step could not be integrated.
    FAILED = "failed"
    # A re-plan (planning/optimal/replan): its compute budget ran out before it converged.
    OVER_BUDGET = "over_budget"

    @property
    def message(self) -> str:
        """A one-line explanation of the status."""
        return _MESSAGES[self]


_MESSAGES = {
    Status.CONVERGED: "reached the goal within tolerance",
    Status.MAX_ITERATIONS: "iteration cap reached before the tolerance",
    Status.DIVERGED: "the error stopped decreasing (diverging or oscillating)",
    Status.SINGULAR: "the next iteration's contact path would reach the singular line",
    Status.FALLBACK: "the optimal motion could not improve on the steering plan, which is kept",
    Status.OK: "played to the end",
    Status.COMMAND_RANGE: "rotor speed commands beyond the actuators' ctrlrange",
    Status.UNSTABLE: "the simulation became unstable",
    Status.SATURATED: "a rotor actuator reached its force limit (the servo could not follow)",
    Status.INFEASIBLE: "no timing of the path satisfies the robot's limits",
    Status.FAILED: "a playback failed or a step could not be integrated",
    Status.OVER_BUDGET: "the compute budget ran out before the solver converged",
}


class Verdict(enum.Enum):
    """The verdict of a run: the pipeline gives ``passed`` or ``failed``; a batch records a run
    that raised as ``error`` (a case whose task never returned is an ``error`` marked lost)."""

    PASSED = "passed"
    FAILED = "failed"
    ERROR = "error"
