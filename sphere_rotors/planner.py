"""The full motion planning strategy of Section III (Fig. 3): trivial, nontrivial, trivial.

1. Roll along the geodesic to the south pole (ϑ = ϕ = 0), Appendix.
2. Nontrivial manoeuvre by iterative steering: heading ψ first, then the position (x, y), towards
   the south-pole image of the goal, eqs. (60)-(65).
3. Roll from the south pole to the goal's ϑf, ϕf.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .params import ParameterError, RobotParams, check_finite
from .plan import TIMING_LAWS, Plan, Segment
from .steering import PartResult, Status, SteeringOptions, steer_heading, steer_position
from .trivial import GeodesicRoll, roll_from_south_pole, roll_to_south_pole, south_pole_image

if TYPE_CHECKING:
    from .quality import PlanQuality
    from .refine import RefineResult

#: A start or goal closer than this to the singular line (|cos ϑ cos ϕ| below it) is rejected.
SINGULAR_MARGIN = 1e-6
#: Rolls shorter than this [rad] are skipped.
MIN_ROLL = 1e-12


@dataclass(frozen=True)
class PlannerOptions:
    """Options of the full planner.

    Attributes
    ----------
    eta, dT, tol, max_iterations, stall_iterations, divergence_factor
        Iterative steering options, see :class:`~sphere_rotors.steering.SteeringOptions`
        (η and the tolerance are shared by the two parts as in Section III-C).
    eta_position : float, optional
        A separate η for the second part (defaults to ``eta``).
    max_step, max_heading_step : float, optional
        Caps on one step of the position part [m] and of the heading part [rad]; ``None`` is the
        paper's constant-η law (see :class:`~sphere_rotors.steering.SteeringOptions`).
    timing : str
        ``"linear"`` (the paper's constant-speed laws) or ``"quintic"`` (remark 2).
    trivial_rate : float
        Mean rolling rate of the trivial manoeuvres [rad/s].
    wrap_heading : bool
        Steer ψ to the goal's heading modulo 2π by the shortest turn.
    optimize : str, optional
        Optimal refinement of the converged plan (:mod:`~sphere_rotors.refine`):
        ``"rotor_effort"``, ``"rolling_distance"`` or ``"peak_rotor_speed"``; ``None`` keeps the
        steering plan.
    max_theta : float
        Singular-line margin of the refinement: |ϑ|, |ϕ| ≤ this throughout [rad].
    refine_duration, max_rotor_speed : float, optional
        Duration of the refined motion [s] (default: the steering plan's), or instead the rotor
        speed limit [rad/s] that sets its minimum duration.
    """

    eta: float = 0.6
    dT: float = 1.0
    tol: float = 1e-3
    max_iterations: int = 100
    stall_iterations: int = 8
    divergence_factor: float = 10.0
    eta_position: float | None = None
    max_step: float | None = None
    max_heading_step: float | None = None
    timing: str = "linear"
    trivial_rate: float = 0.5
    wrap_heading: bool = True
    optimize: str | None = None
    max_theta: float = 1.4
    refine_duration: float | None = None
    max_rotor_speed: float | None = None

    def __post_init__(self) -> None:
        self.steering("heading")  # validates the options of both parts
        self.steering("position")
        if self.timing not in TIMING_LAWS:
            raise ParameterError(f"timing must be one of {TIMING_LAWS}, got {self.timing!r}")
        if check_finite("trivial_rate", self.trivial_rate) <= 0.0:
            raise ParameterError(f"trivial_rate must be positive, got {self.trivial_rate}")
        if self.optimize is not None:  # validates the refinement options
            from .refine import refine_options

            refine_options(self)

    def steering(self, part: str) -> SteeringOptions:
        eta = (
            self.eta_position if part == "position" and self.eta_position is not None else self.eta
        )
        return SteeringOptions(
            eta=eta, dT=self.dT, tol=self.tol, max_iterations=self.max_iterations,
            stall_iterations=self.stall_iterations, divergence_factor=self.divergence_factor,
            max_step=self.max_step if part == "position" else self.max_heading_step,
        )  # fmt: skip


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
    2π); ``errors`` has the five of them in state order.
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
    refinement: RefineResult | None = field(default=None, repr=False)

    @property
    def converged(self) -> bool:
        return self.status is Status.CONVERGED

    @property
    def final_error(self) -> float:
        return max(self.errors)

    @property
    def position_error(self) -> float:
        return math.hypot(self.errors[3], self.errors[4])

    @property
    def duration(self) -> float:
        return self.plan.duration

    def to_dict(self) -> dict:
        """JSON-ready summary (the ``plan --json`` output)."""
        return {
            "status": self.status.value,
            "converged": self.converged,
            "message": self.message,
            "start": list(self.start),
            "goal": list(self.goal),
            "final_state": list(self.final_state),
            "final_error": self.final_error,
            "errors": list(self.errors),
            "duration": self.duration,
            "plan_seconds": self.plan_seconds,
            "params": {"R": self.plan.params.R, "k": self.plan.params.k, "c": self.plan.params.c},
            "options": {
                "eta": self.options.eta,
                "eta_position": self.options.eta_position,
                "dT": self.options.dT,
                "tol": self.options.tol,
                "max_iterations": self.options.max_iterations,
                "timing": self.options.timing,
                "max_step": self.options.max_step,
                "max_heading_step": self.options.max_heading_step,
                "optimize": self.options.optimize,
                "max_theta": self.options.max_theta,
                "refine_duration": self.options.refine_duration,
                "max_rotor_speed": self.options.max_rotor_speed,
            },
            "parts": [
                {
                    "name": p.name,
                    "iterations": p.iterations,
                    "end_state": list(p.end_state),
                    "status": p.status.value,
                    "duration": p.duration,
                }
                for p in self.parts
            ],
            "warnings": list(self.warnings),
            "quality": self.quality().to_dict(),
            "refinement": None if self.refinement is None else self.refinement.to_dict(),
        }

    def quality(self) -> PlanQuality:
        """Quality measures of the plan (:func:`~sphere_rotors.quality.plan_quality`)."""
        if self.refinement is not None and self.refinement.plan is self.plan:
            return self.refinement.quality
        from .quality import plan_quality

        return plan_quality(self.plan)


def wrapped_difference(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """``a − b`` per coordinate with ϑ and ψ taken modulo 2π into (−π, π]."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    for j in (0, 2):
        d[..., j] = (d[..., j] + math.pi) % (2 * math.pi) - math.pi
    return d


def check_state(name: str, state: ArrayLike) -> NDArray[np.float64]:
    """Validate a start or goal: five finite numbers, off the singular line ϑ = ±π/2 (and off the
    chart singularity ϕ = ±π/2, which lies on the same great circle of the shell)."""
    try:
        s = np.asarray(state, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be 5 numbers (ϑ, ϕ, ψ, x, y), got {state!r}") from None
    if s.shape != (5,):
        raise ParameterError(f"{name} must be 5 numbers (ϑ, ϕ, ψ, x, y), got shape {s.shape}")
    for label, v in zip(("ϑ", "ϕ", "ψ", "x", "y"), s, strict=True):
        if not math.isfinite(v):
            raise ParameterError(f"{name} {label} must be finite, got {v}")
    if abs(math.cos(s[0]) * math.cos(s[1])) < SINGULAR_MARGIN:
        raise ParameterError(
            f"{name} is on the singular line: cos ϑ cos ϕ = {math.cos(s[0]) * math.cos(s[1]):.2e} "
            "(ϑ = ±π/2 or ϕ = ±π/2, contact point in the rotors' plane)"
        )
    return s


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

    Returns
    -------
    PlanResult
        Always returned; non-convergence is a status, with the plan of what was done so far.
    """
    wall = time.perf_counter()
    options = options or PlannerOptions()
    xs, xg = check_state("start", start), check_state("goal", goal)
    segments: list[Segment] = []
    parts: list[PartSummary] = []
    warnings: list[str] = []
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
        psi_goal -= 2 * math.pi * round((psi_goal - state[2]) / (2 * math.pi))
    status = Status.CONVERGED

    def position_goal(s: NDArray[np.float64]) -> NDArray[np.float64]:
        # Aim the position part where the final roll, started with the heading actually reached
        # (within tol of the image's), lands on the goal: the roll's displacement depends on ψ.
        pole = np.array([0.0, 0.0, s[2], 0.0, 0.0])
        return xg[3:5] - roll_from_south_pole(pole, xg, params, rate=1.0).end[3:5]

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
    message = (
        status.message if status is Status.CONVERGED else f"{parts[-1].name}: {status.message}"
    )
    result = PlanResult(
        status=status, message=message, start=tuple(map(float, xs)), goal=tuple(map(float, xg)),
        plan=plan, parts=tuple(parts), final_state=final, errors=errors,
        plan_seconds=time.perf_counter() - wall, options=options, warnings=tuple(warnings),
    )  # fmt: skip
    if options.optimize is not None and result.converged:  # optimal refinement (refine.py)
        from .refine import refine_result

        result = refine_result(result, wall)
    return result
