"""The planner's ``method``: the minimum-time motion by default, the paper's steering on request.

:func:`plan_by_method` is what a scenario's plan is made with (``plan``, ``play``, ``validate``,
campaigns). The steering plan of :func:`~sphere_rotors.planning.planner.plan_motion` (Fig. 3) is
always computed: with ``method = "steering"`` it is the plan; with ``method = "optimal"`` it is
the warm start's comparison and the guaranteed fallback of
:func:`~sphere_rotors.planning.optimal.plan_fastest`, which needs the robot's limits (friction,
rotor speed and torque with their margins, from ``SimRobot.time_limits``). The result is never
slower than the steering plan: when the optimiser fails or cannot improve on it, the steering plan
is returned with ``method = "steering"``, the optimiser's status ``fallback`` and its reason in the
message, the warnings and the JSON (``optimal``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .optimal.motion import MotionOptions, MotionResult, plan_fastest
from .optimal.speculation import plan_workers
from .params import RobotParams
from .planner import AT_GOAL, PartSummary, PlanResult, plan_motion
from .planner_options import PlannerOptions
from .schema import option_named
from .status import Status
from .timing.limits import TimeLimits


def _optimal_parts(motion: MotionResult) -> tuple[PartSummary, ...]:
    """One part per segment of the optimal plan (launch phase, cruise, landing phase)."""
    out = []
    for seg in motion.plan.segments:
        name = "cruise" if seg.part == "cruise" else ("launch", "landing")[min(seg.iteration, 1)]
        out.append(PartSummary.exact(name, seg.final_state, seg.t1 - seg.t0))
    return tuple(out)


def plan_by_method(
    start: ArrayLike,
    goal: ArrayLike,
    params: RobotParams,
    options: PlannerOptions | None = None,
    limits: TimeLimits | None = None,
    *,
    motion: MotionOptions | None = None,
) -> PlanResult:
    """Plan ``start`` → ``goal`` (both at rest) with ``options.method``.

    Parameters
    ----------
    start, goal : array_like, shape (5,)
        States (ϑ, ϕ, ψ, x, y).
    params : RobotParams
        The planner's parameters.
    options : PlannerOptions, optional
        Default: ``method = "optimal"`` with the steering defaults for its fallback.
    limits : TimeLimits, optional
        The robot's limits with the timing margins; without them the minimum-time motion cannot
        be posed and the steering plan is returned (saying so).
    motion : MotionOptions, optional
        The optimiser's own options (a scenario's ``[optimal]``; default: the defaults).

    Returns
    -------
    PlanResult
        ``method`` says which plan it holds. Never raises for a hard problem.

    Raises
    ------
    ValueError
        A bad ``SPHERE_ROTORS_PLAN_WORKERS``, whatever the method
        (:func:`~sphere_rotors.planning.optimal.speculation.plan_workers`).
    """
    wall = time.perf_counter()
    plan_workers()  # read by the optimal method only, refused by every one
    options = options or PlannerOptions()
    steer = plan_motion(start, goal, params, options)
    if options.method == "steering":
        return steer
    if steer.message == AT_GOAL:  # the empty plan is the fastest too: nothing to optimise
        return replace(steer, method="optimal")
    if limits is None:
        why = "optimal motion not run: it needs the robot's limits (no robot for this scenario)"
        return replace(steer, message=f"{steer.message}; {why}",
                       warnings=(*steer.warnings, why))  # fmt: skip
    mot = plan_fastest(start, goal, params, limits, motion, steering=steer)
    seconds = time.perf_counter() - wall
    if mot.method != "optimal":
        return replace(steer, message=f"{steer.message}; {mot.message}", optimal=mot,
                       warnings=(*steer.warnings, f"optimal: {mot.message}"),
                       plan_seconds=seconds)  # fmt: skip
    return replace(
        steer, status=Status.CONVERGED, message=mot.message, plan=mot.plan,
        parts=_optimal_parts(mot), final_state=mot.final_state, errors=mot.errors,
        plan_seconds=seconds, closest_state=mot.final_state, closest_errors=mot.errors,
        closest_time=mot.plan.duration, hint="", method="optimal", optimal=mot,
    )  # fmt: skip


@dataclass(frozen=True)
class LoopPlanner:
    """The scenario's planner as the closed loop calls it: ``planner(state, target, tol)``.

    :func:`plan_by_method` with ``options`` (its ``method``: the
    minimum-time motion by default, which needs the robot's ``limits``; or the steering plan)
    and the planner's ``params``, so that the loop re-plans with the same planner as the open
    loop, with the loop's ``tol`` (at most the option's largest value).

    Attributes
    ----------
    options : PlannerOptions
    params : RobotParams
        The planner's model (possibly wrong: the plant is MuJoCo's).
    limits : TimeLimits or None
        The robot's limits with the timing margins; None plans the steering motion.
    motion : MotionOptions or None
        The minimum-time optimiser's options (the scenario's ``[optimal]``; None: the defaults).
    """

    options: PlannerOptions
    params: RobotParams
    limits: TimeLimits | None = None
    motion: MotionOptions | None = None

    @property
    def receding(self) -> bool:
        """Whether it plans the minimum-time motion: one piece to the goal, which the loop
        re-plans from the measured state after every executed part (receding horizon) instead
        of stepping towards the goal by the steering laws' step rule."""
        return self.options.method == "optimal" and self.limits is not None

    def __call__(self, x: NDArray[np.float64], target: NDArray[np.float64],
                 tol: float) -> PlanResult:  # fmt: skip
        most = option_named(type(self.options), "tol").bounds[1]
        return plan_by_method(x, target, self.params, replace(self.options, tol=min(tol, most)),
                              self.limits, motion=self.motion)  # fmt: skip

    def steering(self, x: NDArray[np.float64], target: NDArray[np.float64],
                 tol: float) -> PlanResult:  # fmt: skip
        """The steering plan with the same options (the fallback, sized by the step rule)."""
        return replace(self, options=replace(self.options, method="steering"))(x, target, tol)


def planner_for(options: PlannerOptions, params: RobotParams, limits: TimeLimits | None = None,
                motion: MotionOptions | None = None) -> LoopPlanner:  # fmt: skip
    """The scenario's planner for the closed loop (:class:`LoopPlanner`)."""
    return LoopPlanner(options, params, limits, motion)
