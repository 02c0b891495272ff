"""The full motion planning strategy of Section III (Fig. 3): trivial, nontrivial, trivial.

1. Roll along the geodesic to the south pole (ϑ = ϕ = 0), Appendix.
2. Nontrivial manoeuvre by iterative steering: heading ψ first, then the position (x, y), towards
   the south-pole image of the goal, eqs. (60)-(65).
3. Roll from the south pole to the goal's ϑf, ϕf.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .angles import nearest_branch
from .params import RobotParams
from .plan import Plan, Segment
from .planner_options import CONSTANT_LAW_DEFAULTS, PlannerOptions
from .quality import PlanQuality, plan_quality
from .refine import RefineResult, refine_plan
from .schema import to_dict
from .state import check_state, in_radii, wrapped_difference
from .status import Status
from .steering.loop import PartResult, steer_heading, steer_position
from .trivial import (
    GeodesicRoll,
    pole_target_xy,
    roll_from_south_pole,
    roll_to_south_pole,
    south_pole_image,
)

#: Rolls shorter than this [rad] are skipped.
MIN_ROLL = 1e-12
#: The planner that made a plan, by the result's ``method``: its name in every report, JSON
#: object and campaign row (``planner``), and how a reader is told which it is.
PLANNERS = {"steering": "steering", "optimal": "minimum_time"}
PLANNER_LABELS = {"steering": "the paper's steering planner (Fig. 3)",
                  "minimum_time": "the minimum-time planner"}  # fmt: skip


class MotionReport(Protocol):
    """What a plan result records of the minimum-time optimiser that ran for it
    (:class:`sphere_rotors.planning.optimal.MotionResult`, which imports this module for its
    warm start, hence a protocol here)."""

    @property
    def status(self) -> Status: ...

    @property
    def method(self) -> str: ...

    @property
    def message(self) -> str: ...

    def to_dict(self, *, clock: bool = True) -> dict: ...


@dataclass(frozen=True)
class PartSummary:
    """One part of the plan, in order: its name, iteration count, end state and status."""

    name: str
    iterations: int
    end_state: tuple[float, ...]
    status: Status
    duration: float
    steering: PartResult | None = field(default=None, repr=False)


@dataclass(frozen=True)
class PlanResult:
    """Outcome of :func:`plan_motion`.

    ``final_error`` is the largest per-coordinate difference to the goal (ϑ and ψ compared modulo
    2π); ``errors`` has the five of them in state order. Best effort on failure: ``closest_state``
    is the state of the plan, among the ends of its segments, with the smallest such error
    (``closest_errors``, reached at plan time ``closest_time``), and ``hint`` names an option
    that would help (empty when converged).

    ``method`` names what made ``plan``: ``"steering"`` (this module) or ``"optimal"`` (the
    minimum-time motion of :mod:`sphere_rotors.planning.optimal`, chosen by
    :func:`sphere_rotors.planning.methods.plan_by_method`); ``optimal`` is the optimiser's
    result whenever it ran (with ``method = "steering"`` it says why the steering plan was kept).
    """

    status: Status
    message: str
    start: tuple[float, ...]
    goal: tuple[float, ...]
    plan: Plan = field(repr=False)
    parts: tuple[PartSummary, ...]
    final_state: tuple[float, ...]
    errors: tuple[float, ...]
    plan_seconds: float
    options: PlannerOptions
    warnings: tuple[str, ...] = ()
    closest_state: tuple[float, ...] = ()
    closest_errors: tuple[float, ...] = ()
    closest_time: float = 0.0
    hint: str = ""
    refinement: RefineResult | None = field(default=None, repr=False)
    method: str = "steering"
    optimal: MotionReport | None = field(default=None, repr=False)

    @property
    def converged(self) -> bool:
        return self.status is Status.CONVERGED

    @property
    def planner(self) -> str:
        """``"steering"`` (the paper's strategy, Fig. 3, refined or not) or ``"minimum_time"``
        (:data:`PLANNERS`): the plan's maker, under the name the reports use."""
        return PLANNERS.get(self.method, self.method)

    @property
    def final_error(self) -> float:
        return max(self.errors)

    @property
    def position_error(self) -> float:
        return math.hypot(self.errors[3], self.errors[4])

    @property
    def duration(self) -> float:
        return self.plan.duration

    @property
    def closest_error(self) -> float:
        """Largest per-coordinate difference of ``closest_state`` to the goal."""
        return max(self.closest_errors) if self.closest_errors else self.final_error

    @property
    def iterations(self) -> int:
        """Steering iterations of the plan (both parts)."""
        return sum(p.iterations for p in self.parts)

    def to_dict(self) -> dict:
        """JSON-ready summary (the ``plan --json`` output)."""
        return {
            "status": self.status.value,
            "converged": self.converged,
            "method": self.method,
            "planner": self.planner,
            "message": self.message,
            "start": list(self.start),
            "goal": list(self.goal),
            "final_state": list(self.final_state),
            "final_error": self.final_error,
            "errors": list(self.errors),
            "duration": self.duration,
            "plan_seconds": self.plan_seconds,
            "params": {"R": self.plan.params.R, "k": self.plan.params.k, "c": self.plan.params.c},
            "hint": self.hint,
            "closest": {
                "state": list(self.closest_state),
                "errors": list(self.closest_errors),
                "error": self.closest_error,
                "position_distance": math.hypot(*self.closest_errors[3:5])
                if self.closest_errors
                else self.position_error,
                "time": self.closest_time,
            },
            "options": to_dict(self.options, echo_only=True),
            "parts": [
                {
                    "name": p.name,
                    "iterations": p.iterations,
                    "end_state": list(p.end_state),
                    "status": p.status.value,
                    "duration": p.duration,
                    "errors": [it.error for it in p.steering.iterations] if p.steering else [],
                    "budget": p.steering.budget if p.steering else None,
                    "rejected": p.steering.rejected if p.steering else None,
                }
                for p in self.parts
            ],
            "warnings": list(self.warnings),
            "quality": self.quality().to_dict(),
            "refinement": None if self.refinement is None else self.refinement.to_dict(),
            "optimal": None if self.optimal is None else self.optimal.to_dict(),
        }

    def quality(self) -> PlanQuality:
        """Quality measures of the plan (:func:`~sphere_rotors.planning.quality.plan_quality`)."""
        if self.refinement is not None and self.refinement.plan is self.plan:
            return self.refinement.quality
        return plan_quality(self.plan)


def _roll_segment(roll: GeodesicRoll, part: str, t0: float) -> Segment:
    return Segment(part=part, iteration=0, t0=t0, pieces=(roll,))


def plan_motion(
    start: ArrayLike,
    goal: ArrayLike,
    params: RobotParams,
    options: PlannerOptions | None = None,
) -> PlanResult:
    """Plan a state-to-state motion with the strategy of Fig. 3.

    Parameters
    ----------
    start, goal : array_like, shape (5,)
        States (ϑ, ϕ, ψ, x, y), off the singular line.
    params : RobotParams
        Robot parameters (k and R shape the path; c only scales the rotor speeds).
    options : PlannerOptions, optional
        Default: the automatic step law (``eta_law = "auto"``); ``eta_law = "constant"`` is the
        paper's constant-η law of Section III-C.

    Returns
    -------
    PlanResult
        Always returned; non-convergence is a status, with the plan of what was done so far,
        the closest state it reached and a hint (``PlanResult.hint``). Deterministic: only
        ``plan_seconds`` depends on the clock.
    """
    wall = time.perf_counter()
    options = options or PlannerOptions()
    xs, xg = check_state("start", start), check_state("goal", goal)
    segments: list[Segment] = []
    parts: list[PartSummary] = []
    warnings: list[str] = []
    if options.eta_law == "auto":
        unused = [
            f"{name} = {getattr(options, name)!r}"
            for name, default in CONSTANT_LAW_DEFAULTS.items()
            if getattr(options, name) != default
        ]
        if unused:
            warnings.append(
                f"{', '.join(unused)}: used by eta_law = 'constant' only (the automatic law "
                "chooses η at every iteration; see eta_max, max_radius, contraction)"
            )
    if max(in_radii(np.abs(wrapped_difference(xs, xg)), params.R)) <= options.tol:
        return at_goal(xs, xg, params, options, warnings=tuple(warnings), wall=wall)
    t = 0.0

    # 1. First trivial manoeuvre.
    state = xs
    roll = roll_to_south_pole(xs, params, rate=options.trivial_rate)
    if abs(roll.angle) > MIN_ROLL:
        segments.append(_roll_segment(roll, "trivial_start", t))
        t += roll.duration
        state = roll.end
    parts.append(PartSummary("trivial_start", 0, tuple(map(float, state)), Status.CONVERGED, t))

    # 2. Nontrivial manoeuvre towards the south-pole image of the goal.
    image = south_pole_image(xg, params)
    psi_goal = image[2]
    if options.wrap_heading:
        psi_goal = float(nearest_branch(psi_goal, state[2]))
    status = Status.CONVERGED

    def position_goal(s: NDArray[np.float64]) -> NDArray[np.float64]:
        # Aim the position part where the final roll, started with the heading actually reached
        # (within tol of the image's), lands on the goal: the roll's displacement depends on ψ.
        return pole_target_xy(xg, s[2], params)

    for name, run in (
        ("heading", lambda s: steer_heading(s, psi_goal, params, options.steering("heading"))),
        (
            "position",
            lambda s: steer_position(s, position_goal(s), params, options.steering("position")),
        ),
    ):
        res = run(state)
        t_part = t
        for log in res.iterations:
            seg = Segment(part=name, iteration=log.index, t0=t, pieces=log.pieces)
            segments.append(seg)
            t = seg.t1
        state = np.asarray(res.end_state)
        warnings.extend(f"{name}: {w}" for w in res.warnings)
        parts.append(
            PartSummary(name, len(res.iterations), res.end_state, res.status, t - t_part, res)
        )
        if not res.converged:
            status = res.status
            break

    # 3. Second trivial manoeuvre (only after a converged nontrivial manoeuvre).
    if status is Status.CONVERGED:
        t_part = t
        roll = roll_from_south_pole(state, xg, params, rate=options.trivial_rate)
        if abs(roll.angle) > MIN_ROLL:
            segments.append(_roll_segment(roll, "trivial_end", t))
            t += roll.duration
            state = roll.end
        parts.append(
            PartSummary("trivial_end", 0, tuple(map(float, state)), Status.CONVERGED, t - t_part)
        )

    plan = Plan(params=params, start=tuple(map(float, xs)), segments=tuple(segments),
                timing=options.timing)  # fmt: skip
    final = plan.final_state
    errors = tuple(float(abs(e)) for e in wrapped_difference(final, xg))
    closest, closest_errors, closest_t = _closest(plan, xg)
    hint = "" if status is Status.CONVERGED else failure_hint(parts[-1], options)
    worst = max(in_radii(errors, params.R))  # tol is in radians and radii
    if status is Status.CONVERGED and not worst <= options.tol:
        # Honest status: "converged" only when the recomputed final state is within tol.
        status = Status.DIVERGED
        message = (
            f"the parts converged but the final state misses the goal by {worst:.3g} "
            f"(rad or radii; > tol {options.tol:g})"
        )
    elif status is Status.CONVERGED:
        message = status.message
    else:
        part = parts[-1].steering
        message = f"{parts[-1].name}: {part.message if part else status.message}"
        message += f"; closest to the goal: {max(closest_errors):.3g} at t = {closest_t:.6g} s"
        if hint:
            message += f"; hint: {hint}"
    result = PlanResult(
        status=status, message=message, start=tuple(map(float, xs)), goal=tuple(map(float, xg)),
        plan=plan, parts=tuple(parts), final_state=final, errors=errors,
        plan_seconds=time.perf_counter() - wall, options=options, warnings=tuple(warnings),
        closest_state=closest, closest_errors=closest_errors, closest_time=closest_t, hint=hint,
    )  # fmt: skip
    if options.optimize is not None and result.converged:
        result = _refined(result, wall)
    return result


#: The message of a plan whose start is its goal (:func:`at_goal`).
AT_GOAL = "the start is the goal (within tol): the plan is empty, of zero length"


def at_goal(
    start: NDArray[np.float64],
    goal: NDArray[np.float64],
    params: RobotParams,
    options: PlannerOptions,
    *,
    warnings: tuple[str, ...] = (),
    wall: float | None = None,
    method: str = "steering",
) -> PlanResult:
    """The converged result of a start that is its goal within ``tol`` (radians and radii, as
    the planner's convergence test): an empty plan of zero length (no segment, nothing to
    execute), whatever the method; no part is listed (none ran)."""
    plan = Plan(params=params, start=tuple(map(float, start)), segments=(), timing=options.timing)
    errors = tuple(float(abs(e)) for e in wrapped_difference(plan.final_state, goal))
    return PlanResult(
        status=Status.CONVERGED, message=AT_GOAL, start=plan.start,
        goal=tuple(map(float, goal)), plan=plan, parts=(), final_state=plan.final_state,
        errors=errors, options=options, warnings=warnings, closest_state=plan.start,
        closest_errors=errors, closest_time=0.0, method=method,
        plan_seconds=0.0 if wall is None else time.perf_counter() - wall,
    )  # fmt: skip


def _closest(plan: Plan, goal: NDArray[np.float64]) -> tuple[tuple, tuple, float]:
    """The segment end (or the start) of ``plan`` closest to ``goal`` (largest per-coordinate
    difference, ϑ and ψ modulo 2π)."""
    cands = [(0.0, np.asarray(plan.start, dtype=float))]
    for seg in plan.segments:
        cands.append((seg.t1, np.asarray(seg.final_state, dtype=float)))
    errs = [np.abs(wrapped_difference(x, goal)) for _, x in cands]
    j = min(range(len(cands)), key=lambda i: (float(errs[i].max()), -i))
    return (tuple(map(float, cands[j][1])), tuple(map(float, errs[j])), float(cands[j][0]))


def failure_hint(part: PartSummary, options: PlannerOptions) -> str:
    """An option that would help a part that did not converge (empty if none is known)."""
    res = part.steering
    if res is None:
        return ""
    if options.eta_law == "constant":
        if res.status is Status.SINGULAR:
            return (
                'eta_law = "auto" (bounds every circle below the singular line), or a smaller eta'
            )
        return 'eta_law = "auto" (the automatic step law converges from any distance)' + (
            ", or max_step = 1.0" if part.name == "position" and options.max_step is None else ""
        )
    if res.status is Status.DIVERGED:
        return (
            f"a smaller contraction (now {options.contraction:g}) accepts steps the original "
            f"model follows less closely; a larger tol (now {options.tol:g}) stops earlier"
        )
    if res.status is Status.MAX_ITERATIONS:
        return (
            f"a larger max_radius (now {options.max_radius:g}, below π/4) takes longer steps; "
            f"a smaller contraction (now {options.contraction:g}) accepts more of them"
        )
    return ""


def _refined(result: PlanResult, wall: float) -> PlanResult:
    """The result with its plan refined for ``options.optimize`` (:mod:`sphere_rotors.planning.refine`).

    On failure the steering plan is kept, the refinement's status and message are recorded and a
    warning is added; the planner's status stays what the steering achieved.
    """
    ref = refine_plan(result.plan, result.goal, result.options.refine_options())
    seconds = time.perf_counter() - wall
    if not ref.converged:
        return replace(result, refinement=ref, plan_seconds=seconds,
                       warnings=(*result.warnings, f"refinement: {ref.message}"))  # fmt: skip
    final = ref.plan.final_state
    errors = tuple(float(abs(e)) for e in wrapped_difference(final, result.goal))
    return replace(
        result, plan=ref.plan, final_state=final, errors=errors, refinement=ref,
        plan_seconds=seconds, message=f"{result.message}; {ref.message}",
    )  # fmt: skip
