r"""The fastest realisable motion between two states: a minimum-time plan through the singular line.

:func:`plan_fastest` poses the motion on the chart-free model (orientation as a quaternion, rotor
speeds as the controls, :mod:`~sphere_rotors.planning.optimal.rotor_path`), so the contact point crosses the
singular line ϑ = ±π/2 wherever that is faster; the physics itself excludes motion *along* it (the
rotors cannot produce ϕ̇ there). The time is minimised under the limits playback will respect:
the friction cone ``R |ω̇_h| / g ≤ friction_margin μ``, rotor speed
``|q̇_i| ≤ speed_margin ctrlrange`` and rotor torque ``Jr |q̈_i + ω̇_i| ≤ force_margin forcerange``.

A motion of any length is the same small problem (:mod:`~sphere_rotors.planning.optimal.transcription`):
two optimised phases joined by a *cruise*, a straight roll at the rotor speed limit by whole turns
(plus a free fraction), which is exact (a trivial manoeuvre of the Appendix: the momentum
horizontal, constant rotor speeds) and leaves the orientation unchanged, so 100 m cost the same
as 10. IPOPT solves the collocation from deterministic guesses
(:mod:`~sphere_rotors.planning.optimal.seeds`); a cap on the total time keeps it from long
detours (loosened once when no guess converges under it: a reorientation in place needs more
than the cap); the first guess that gives a plan is taken, while the next one is solved ahead
in a second process (:mod:`~sphere_rotors.planning.optimal.speculation`: the same plan, sooner,
when a guess fails). Its rotor speeds (linear between knots) are then integrated exactly, and Newton
steps on the last phase's speeds put the end on the goal (the plan's states *are* the model's
solution). The steering plan of :func:`~sphere_rotors.planning.planner.plan_motion` is computed
first: it is the fallback when the optimiser fails or cannot be shown to be faster, and the
result says which ran and why.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..motion_options import MotionOptions
from ..orientation import orientation_matrix
from ..params import RobotParams
from ..plan import Plan, Segment
from ..planner import PlanResult, plan_motion
from ..results import Figure, Outcome, figures_dict
from ..state import check_state, wrapped_difference
from ..status import Status
from ..timing.limits import TimeLimits
from ..timing.retime import retime
from ..timing.uniform import plan_demand
from .posing import Problem, bang_coast_bang, guess_rounds, pose_motion, scaled_pose
from .rotor_path import Pose, RotorPath, RotorPathError, end_poses, link, qmul
from .speculation import plan_workers, solved_in_order
from .transcription import Solution, _problem, solve

#: Newton polish of the end: residual tolerance (state units), sine modes per rotor, iterations.
POLISH_TOL = 1e-12
POLISH_MODES = 4
POLISH_ITERATIONS = 12
#: Largest residual the polish takes on (a larger one means the transcription was too coarse).
POLISH_MAX = 0.5
#: Largest demand of a built plan over its limits (friction, rotor speed), sampled between the
#: knots: the transcription holds the limits at the knots only, and the polish moves the speeds.
#: Playback re-times the path within the limits anyway (TOPP-RA), so a few per cent between the
#: knots (up to 8 % measured) cost nothing; a plan far beyond them (26× once, a 45 ms phase)
#: has a path TOPP can only follow by chattering, and is refused.
DEMAND_SLACK = 1.25


@dataclass(frozen=True)
class MotionResult(Outcome):
    """Outcome of :func:`plan_fastest`; its plain data (:meth:`to_dict`) is its :data:`FIGURES`.

    Attributes
    ----------
    status : Status
        ``converged`` when the minimum-time plan was found and taken; ``fallback`` when the
        steering plan is kept (``message`` says why: no guess converged, the end could not be
        polished onto the goal, or it was not faster).
    method : str
        ``"optimal"`` (the minimum-time plan) or ``"steering"`` (the fallback).
    message : str
        What ran; with the steering plan, why the optimal one was not taken.
    plan : Plan
    steering : PlanResult
        The steering plan (fallback and comparison).
    final_state, errors : tuple
        End of ``plan`` and its difference to the goal per coordinate (ϑ, ψ modulo 2π).
    duration : float
        Duration of the optimal plan's own timing [s] (nan when none was found).
    lower_bound : float
        Rest-to-rest time over the distance at the friction and speed limits [s].
    turns : int
        Whole turns of the cruise (0: no cruise).
    starts : int
        Guesses tried.
    iterations : int
        IPOPT iterations over all guesses.
    solver_seconds, plan_seconds : float
        Wall time in IPOPT (summed over the guesses tried; those solved ahead overlap, so it
        can exceed ``plan_seconds``) and in all of :func:`plan_fastest`.
    """

    method: str
    plan: Plan = field(repr=False)
    steering: PlanResult = field(repr=False)
    duration: float
    lower_bound: float
    turns: int
    starts: int
    iterations: int
    solver_seconds: float
    plan_seconds: float

    FIGURES: ClassVar[tuple[Figure, ...]] = (
        Figure("status", help="converged: the minimum-time plan; fallback: the steering plan"),
        Figure("method", help="the plan kept: optimal or steering"),
        Figure("message", help="what ran, or why the optimal plan was not taken"),
        Figure("final_state", "rad, m", "end of the plan"),
        Figure("errors", "rad, m", "|end − goal| per coordinate"),
        Figure("final_error", "rad, m", "largest error per coordinate"),
        Figure("duration", "s", "duration of the optimal plan's own timing"),
        Figure("lower_bound", "s", "rest-to-rest time over the distance at the limits"),
        Figure("turns", help="whole turns of the cruise"),
        Figure("starts", help="guesses tried"),
        Figure("iterations", help="IPOPT iterations over all guesses"),
        Figure("solver_seconds", "s", "wall time in IPOPT", clock=True),
        Figure("plan_seconds", "s", "wall time of plan_fastest", clock=True),
    )  # fmt: skip

    def to_dict(self, *, clock: bool = True) -> dict:
        """JSON-ready summary (:data:`FIGURES`); ``clock=False`` leaves out the wall times (a
        reproducible record)."""
        return figures_dict(self, clock=clock)


def _residuals(ends: NDArray, q_goal: NDArray, p_goal: NDArray, R: float) -> NDArray[np.float64]:
    """Rotation vectors (small angle) and centre offsets / R of end poses (B, 6) from the goal:
    (B, 5)."""
    e = qmul(q_goal * np.array([1.0, -1.0, -1.0, -1.0]), ends[:, :4])
    e = e * np.where(e[:, :1] < 0, -1.0, 1.0)
    return np.concatenate([2.0 * e[:, 1:], (ends[:, 4:6] - p_goal) / R], axis=1)


def _polish(
    start: Pose,
    knots: NDArray,
    speeds: NDArray,
    q_goal: NDArray,
    p_goal: NDArray,
    params: RobotParams,
    scale: float,
) -> NDArray[np.float64] | None:
    """Speeds of a phase (interior knots moved by sine modes, the ends kept) whose exact end is
    the goal pose, or None: Newton on a finite-difference Jacobian (all perturbations in one
    batched integration), min-norm steps inside a trust region."""  # fmt: skip
    m = knots.size - 1
    i = np.arange(m + 1)
    basis = np.stack([np.sin((j + 1) * np.pi * i / m) for j in range(POLISH_MODES)], -1)
    nc = 2 * POLISH_MODES

    def speeds_of(c: NDArray) -> NDArray:  # c (B, nc) -> speeds (B, m + 1, 2)
        delta = np.stack([c[:, :POLISH_MODES] @ basis.T, c[:, POLISH_MODES:] @ basis.T], -1)
        return speeds[None] + scale * delta

    def res(c: NDArray) -> NDArray:
        ends = end_poses(start, knots, speeds_of(c), params)
        return _residuals(ends, q_goal, p_goal, params.R)

    c = np.zeros(nc)
    r = res(c[None])[0]
    if not np.abs(r).max() <= POLISH_MAX:
        return None
    jac = None
    for _ in range(POLISH_ITERATIONS):
        if np.abs(r).max() <= POLISH_TOL:
            return speeds_of(c[None])[0]
        if jac is None:
            eps = 1e-4
            jac = ((res(c[None] + eps * np.eye(nc)) - r) / eps).T
        step = np.linalg.lstsq(jac, -r, rcond=None)[0]
        step *= min(1.0, 10.0 / max(float(np.abs(step).max()), 1e-300))  # a trust region
        r_new = res((c + step)[None])[0]
        if np.abs(r_new).max() > 0.1 * np.abs(r).max():
            jac = None  # a chord step that contracted slowly: refresh the Jacobian
        c, r = c + step, r_new
        if not np.all(np.isfinite(r)):
            return None
    return speeds_of(c[None])[0] if np.abs(r).max() <= POLISH_TOL else None


def _build(pb: Problem, sol: Solution) -> Plan | None:
    """The exact plan of a solution, or None: phase A polished onto the solution's junction pose
    (so the cruise leaves where and how the solution assumed), the cruise, phase B polished onto
    the goal."""
    n, p, qmax = pb.n, pb.params, pb.qmax
    TA, TB = sol.durations
    vA, vB = sol.nodes[: n + 1, 6:8] * qmax, sol.nodes[n + 1 :, 6:8] * qmax
    vA[0] = vB[-1] = 0.0
    vB[0] = vA[-1]  # continuity through the junction (equal in the solution up to its tolerance)
    start = Pose.of_matrix(orientation_matrix(*pb.start[:3]), pb.start[3:5])
    qj = sol.nodes[n, :4] / np.linalg.norm(sol.nodes[n, :4])
    grid = pb.grid
    knots_a = TA * np.concatenate([[0.0], np.cumsum(grid[:n])])
    knots_a[-1] = TA
    polished = _polish(start, knots_a, vA, qj, sol.nodes[n, 4:6] * p.R, p, 0.01 * qmax)
    if polished is None:
        return None
    vA = polished
    pieces = [link(pb.start, RotorPath("optimal", knots_a, vA, p, start))]
    if pb.turns > 0:
        angle = 2.0 * math.pi * pb.turns + sol.delta
        Tc = angle / (pb.scaling.rate * float(np.linalg.norm(sol.nodes[n, 6:8])))
        if not (math.isfinite(Tc) and Tc > 0):
            return None
        cruise = RotorPath("cruise", np.array([0.0, Tc]), np.stack([vA[-1], vA[-1]]), p,
                           pieces[-1].end)  # fmt: skip
        pieces.append(link(pieces[-1].end_angles, cruise))
    knots = TB * np.concatenate([[0.0], np.cumsum(grid[n:])])
    knots[-1] = TB
    q_goal, p_goal = scaled_pose(pb.goal, 1.0)
    polished = _polish(pieces[-1].end, knots, vB, q_goal, p_goal, p, 0.01 * qmax)
    if polished is None:
        return None
    pieces.append(link(pieces[-1].end_angles, RotorPath("optimal", knots, polished, p,
                                                        pieces[-1].end)))  # fmt: skip
    segments, t = [], 0.0
    for piece, (part, it) in zip(pieces, (("optimal", 0), ("cruise", 0), ("optimal", 1))
                                 if pb.turns else (("optimal", 0), ("optimal", 1)), strict=True):  # fmt: skip
        segments.append(Segment(part=part, iteration=it, t0=t, pieces=(piece,)))
        t += piece.duration
    return Plan(params=p, start=tuple(map(float, pb.start)), segments=tuple(segments))


def _steering_bound(plan: Plan, accel: float, speed: float, enough: float) -> float:
    """A lower bound on the executed time of ``plan`` under the limits, or the first partial
    sum above ``enough``.

    The time plan stops wherever the rotor speeds jump between pieces (between steering
    iterations), so every stretch between such stops is driven from rest to rest; its centre
    path is longer than the chords through a few samples of each piece, so each stretch takes at
    least the rest-to-rest time over those chords at ``accel`` and ``speed``. Stretches are added
    in order until the sum passes ``enough`` (the rest can only add time)."""
    c = plan.params.c
    total = chord = 0.0
    prev: NDArray[np.float64] | None = None
    for seg in plan.segments:
        for piece in seg.pieces:
            if piece.duration <= 0:
                continue
            q0 = piece.rotor_speeds(np.array([0.0]), c)[0]
            if prev is not None and not np.abs(q0 - prev).max() <= 1e-6 * max(
                np.abs(q0).max(), np.abs(prev).max(), 1e-12
            ):
                total += bang_coast_bang(chord, accel, speed)  # a stop: the stretch ends
                chord = 0.0
                if total > enough:
                    return total
            xy = piece.state(np.linspace(0.0, piece.duration, 9))[:, 3:5]
            chord += float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())
            prev = piece.rotor_speeds(np.array([piece.duration]), c)[0]
    return total + bang_coast_bang(chord, accel, speed)


def _excess(plan: Plan, limits: TimeLimits) -> str:
    """The limits a built plan exceeds by more than :data:`DEMAND_SLACK` between the knots
    (friction and rotor speed sampled every few milliseconds: ``timing.plan_demand``), or ""."""
    demand = plan_demand(plan, limits)
    over = [f"{lim.name} {demand[lim.setting]:.3g} > {lim.bound:.3g}"
            for lim in (limits.friction, limits.speed)
            if not demand[lim.setting] <= DEMAND_SLACK * lim.bound]  # fmt: skip
    return ", ".join(over)


def attempt(
    problem: Problem,
    seed: tuple[NDArray, NDArray, NDArray, NDArray],
    cap: float,
    phase_min: float,
    limits: TimeLimits,
) -> tuple[Solution, Plan | None, str]:
    """One guess of :func:`plan_fastest`: IPOPT from ``seed`` under the time ``cap``
    (:func:`solve_guess`), then the exact plan within the limits (:func:`finish`). Returns the
    solution, the plan (None when this guess gives none) and why not."""
    sol = solve_guess(problem, seed, cap, phase_min)
    return (sol, *finish(problem, sol, limits))


def solve_guess(
    problem: Problem,
    seed: tuple[NDArray, NDArray, NDArray, NDArray],
    cap: float,
    phase_min: float,
    early: bool = False,
) -> Solution:
    """IPOPT on the transcription of ``problem`` from ``seed`` under the time ``cap``
    (``early``: ``MotionOptions.stall_stop``)."""
    return solve(problem.n, problem.boundary.vector(problem.turns), problem.scaling, seed,
                 cruise=problem.turns > 0, time_cap=cap, phase_cap=cap, phase_min=phase_min,
                 grid=problem.grid, early=early)  # fmt: skip


def finish(problem: Problem, sol: Solution, limits: TimeLimits) -> tuple[Plan | None, str]:
    """The exact plan of a solution (:func:`_build`) within the limits (:func:`_excess`), or
    None and why not."""
    if not sol.success:
        return None, f"no guess converged within the time cap (IPOPT: {sol.status})"
    try:
        plan = _build(problem, sol)
    except RotorPathError as e:
        return None, f"the optimal plan could not be integrated: {e}"
    if plan is None:
        return None, "the end of the optimal plan could not be polished onto the goal"
    excess = _excess(plan, limits)
    if excess:
        return None, f"the polished plan exceeds the limits ({excess})"
    return plan, ""


def plan_fastest(
    start: ArrayLike,
    goal: ArrayLike,
    params: RobotParams,
    limits: TimeLimits,
    options: MotionOptions | None = None,
    *,
    steering: PlanResult | None = None,
) -> MotionResult:
    """The minimum-time motion from ``start`` to ``goal`` (both at rest), or the steering plan.

    Parameters
    ----------
    start, goal : array_like, shape (5,)
        States (ϑ, ϕ, ψ, x, y), off the singular line; ϑ and ψ of the goal count modulo 2π.
    params : RobotParams
        The planner's parameters (k, c, R).
    limits : Limits
        The limits with their margins (``SimRobot.time_limits(timing)`` in the simulation layer).
    options : MotionOptions, optional
    steering : PlanResult, optional
        The steering plan, if already computed (default: :func:`plan_motion` with its defaults).

    Returns
    -------
    MotionResult
        Never raises for a hard problem: when no guess converges, the end cannot be polished, or
        the optimal plan is not faster, the steering plan is returned with the reason.

    Raises
    ------
    ValueError
        A bad start or goal, or a bad ``SPHERE_ROTORS_PLAN_WORKERS``
        (:func:`~sphere_rotors.planning.optimal.speculation.plan_workers`).
    """
    wall = time.perf_counter()
    opts = options or MotionOptions()
    xs, xg = check_state("start", start), check_state("goal", goal)
    workers = plan_workers()  # a bad SPHERE_ROTORS_PLAN_WORKERS is refused before any work
    steer = steering if steering is not None else plan_motion(xs, xg, params)
    posed = pose_motion(xs, xg, params, limits, opts)
    pb, L, lower, turns = posed.problem, posed.distance, posed.lower_bound, posed.problem.turns
    tried = iterations = 0
    solver_seconds = 0.0
    plan: Plan | None = None
    duration = math.nan
    why = "no guess converged within the time cap"
    seeds = guess_rounds(pb, opts.starts, posed.relaxed_cap, in_place=L == 0.0)
    _problem(pb.n, opts.stall_stop)  # the solver (built once per process) before a guess is forked

    def solve_one(task: tuple[Problem, tuple, float]) -> Solution:
        problem, seed, cap = task
        return solve_guess(problem, seed, cap, posed.phase_min, opts.stall_stop)

    # The guesses in order, the next solved ahead in a second process while one runs: the
    # first that gives a plan is taken, as if they were solved one after another.
    with contextlib.closing(solved_in_order(seeds, solve_one, workers)) as solved:
        for (problem, _seed, _cap), sol in solved:
            tried += 1
            iterations += sol.iterations
            solver_seconds += sol.seconds
            plan, failure = finish(problem, sol, limits)
            if plan is None:
                why = failure
                continue
            duration, turns = plan.duration, problem.turns
            break

    def result(status: Status, method: str, message: str, chosen: Plan) -> MotionResult:
        final = chosen.final_state
        errs = tuple(float(abs(e)) for e in wrapped_difference(final, xg))
        return MotionResult(status=status, method=method, message=message, plan=chosen,
                            steering=steer, final_state=final, errors=errs, duration=duration,
                            lower_bound=lower, turns=turns, starts=tried, iterations=iterations,
                            solver_seconds=solver_seconds,
                            plan_seconds=time.perf_counter() - wall)  # fmt: skip

    def fallback(reason: str) -> MotionResult:
        return result(Status.FALLBACK, "steering", f"steering plan kept: {reason}", steer.plan)

    if plan is None:
        return fallback(why)
    errs = np.abs(wrapped_difference(plan.final_state, xg))
    if not float(errs.max()) <= opts.tol:
        return fallback(f"the optimal plan ends {float(errs.max()):.2e} from the goal (> tol)")
    if steer.converged:
        bound = _steering_bound(steer.plan, posed.accel, posed.top, duration)
        if duration > bound:  # not certain from the bound: time the steering plan itself
            timed, _, _ = retime(steer.plan, limits)
            if timed is not None and timed.duration <= duration:
                return fallback(f"the optimal plan ({duration:.3g} s) is not faster than the "
                                f"steering plan ({timed.duration:.3g} s)")  # fmt: skip
    # An in-place motion (start and goal centres equal) has a zero rest-to-rest bound.
    ratio = f"{duration / lower:.2f}× " if lower > 0 else ""
    msg = (f"minimum-time plan: {duration:.3g} s of motion ({ratio}the rest-to-rest bound "
           f"{lower:.3g} s over {L:.3g} m), {turns} cruise turns, guess {tried}, "
           f"{iterations} IPOPT iterations")  # fmt: skip
    return result(Status.CONVERGED, "optimal", msg, plan)
