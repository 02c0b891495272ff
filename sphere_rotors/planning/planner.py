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
from typing import ClassVar, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .angles import nearest_branch
from .params import RobotParams
from .plan import Plan, Segment
from .planner_options import CONSTANT_LAW_DEFAULTS, PlannerOptions
from .quality import PlanQuality, plan_quality
from .refine import RefineResult, refine_plan
from .results import Ended, Figure, Outcome, figure_of, figures_dict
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
class PartSummary(Ended):
    """One part of the plan, in order: how it ended (:class:`Ended`: ``status``, ``message``),
    its name, iteration count, end state and plan time; the steering part's result, if any."""

    name: str
    iterations: int
    end_state: tuple[float, ...]
    duration: float
    steering: PartResult | None = field(default=None, repr=False)

    @classmethod
    def exact(cls, name: str, end_state: tuple[float, ...], duration: float) -> PartSummary:
        """A part without iterations (a roll, a segment of the optimal plan): it ends where it
        was computed to, converged."""
        return cls(name=name, iterations=0, end_state=end_state, status=Status.CONVERGED,
                   message=Status.CONVERGED.message, duration=duration)  # fmt: skip

    @property
    def step_errors(self) -> list[float]:
        """The part error after each steering iteration (empty for a roll)."""
        return [it.error for it in self.steering.iterations] if self.steering else []

    @property
    def budget(self) -> int | None:
        return self.steering.budget if self.steering else None

    @property
    def rejected(self) -> int | None:
        return self.steering.rejected if self.steering else None

    FIGURES: ClassVar[tuple[Figure, ...]] = (
        Figure("name", help="trivial_start, heading, position or trivial_end"),
        Figure("iterations", "iterations", "steering iterations"),
        Figure("end_state", "rad, m", "state at the part's end"),
        Figure("status", help="how the part ended"),
        Figure("duration", "s", "plan time of the part"),
        Figure("errors", "rad or m", "part error after each iteration", source="step_errors"),
        Figure("budget", "iterations", "iteration cap the part ran with"),
        Figure("rejected", "iterations", "candidate iterations integrated and rejected"),
    )


@dataclass(frozen=True)
class PlanResult(Outcome):
    """Outcome of :func:`plan_motion`; its plain data (:meth:`to_dict`) is its :data:`FIGURES`.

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

    start: tuple[float, ...]
    goal: tuple[float, ...]
    plan: Plan = field(repr=False)
    parts: tuple[PartSummary, ...]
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
    def planner(self) -> str:
        """``"steering"`` (the paper's strategy, Fig. 3, refined or not) or ``"minimum_time"``
        (:data:`PLANNERS`): the plan's maker, under the name the reports use."""
        return PLANNERS.get(self.method, self.method)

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

    @property
    def part_iterations(self) -> dict[str, int]:
        """Steering iterations per part, by name."""
        return {p.name: p.iterations for p in self.parts}

    @property
    def params_figures(self) -> dict[str, float]:
        """The plan's R, k and c."""
        return {"R": self.plan.params.R, "k": self.plan.params.k, "c": self.plan.params.c}

    @property
    def closest(self) -> dict:
        """Where the plan came closest to the goal: state, errors, largest error, position
        distance and plan time."""
        return {
            "state": list(self.closest_state), "errors": list(self.closest_errors),
            "error": self.closest_error,
            "position_distance": math.hypot(*self.closest_errors[3:5])
            if self.closest_errors else self.position_error,
            "time": self.closest_time,
        }  # fmt: skip

    @property
    def echoed_options(self) -> dict:
        """The options the plan was made with, as the scenario file has them."""
        return to_dict(self.options, echo_only=True)

    @property
    def optimal_record(self) -> dict | None:
        """The optimiser's figures without its wall times (a reproducible record)."""
        return None if self.optimal is None else self.optimal.to_dict(clock=False)

    #: The ``plan --json`` output, in order.
    FIGURES: ClassVar[tuple[Figure, ...]] = (
        figure_of(Outcome, "status"), figure_of(Outcome, "converged"),
        Figure("method", help="what made the plan: steering or optimal"),
        Figure("planner", help="the plan's maker under the reports' name"),
        figure_of(Outcome, "message"),
        Figure("start", "rad, m", "start state"), Figure("goal", "rad, m", "goal state"),
        figure_of(Outcome, "final_state"), figure_of(Outcome, "final_error"),
        figure_of(Outcome, "errors"),
        Figure("duration", "s", "plan time of the motion"),
        Figure("plan_seconds", "s", "wall time of planning", clock=True),
        Figure("params", help="the plan's R, k and c", source="params_figures"),
        Figure("hint", help="an option that would help (empty when converged)"),
        Figure("closest", help="where the plan came closest to the goal"),
        Figure("options", help="the planner's options", source="echoed_options"),
        Figure("parts", help="the plan's parts, in order"),
        Figure("warnings", help="what the planner warned of"),
        Figure("quality", help="quality measures of the plan", source="quality()"),
        Figure("refinement", help="the refinement, when it ran"),
        Figure("optimal", help="the minimum-time optimiser, when it ran"),
    )  # fmt: skip
    _F: ClassVar[dict[str, Figure]] = {f.key: f for f in FIGURES}
    #: The plan in a run's record (report.json's ``plan``), in order.
    RECORD: ClassVar[tuple[Figure, ...]] = (
        _F["status"], _F["method"], _F["planner"], _F["message"], _F["final_state"],
        _F["final_error"], Figure("position_error", "m", "distance to the goal's position"),
        _F["duration"], Figure("iterations", "iterations", "steering iterations per part",
                               source="part_iterations"),
        _F["warnings"], Figure("optimal", help=_F["optimal"].help, source="optimal_record"),
    )  # fmt: skip
    del _F

    def to_dict(self) -> dict:
        """JSON-ready summary (the ``plan --json`` output, :data:`FIGURES`)."""
        return figures_dict(self)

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
    parts.append(PartSummary.exact("trivial_start", tuple(map(float, state)), t))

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
        done = PartSummary(name=name, iterations=len(res.iterations), end_state=res.end_state,
                           status=res.status, message=res.message, duration=t - t_part,
                           steering=res)  # fmt: skip
        parts.append(done)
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
        parts.append(PartSummary.exact("trivial_end", tuple(map(float, state)), t - t_part))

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
