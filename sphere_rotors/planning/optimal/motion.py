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
import itertools
import math
import time
from dataclasses import dataclass, field, replace
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..motion_options import MotionOptions
from ..orientation import orientation_matrix, quaternion_from_matrix
from ..params import ParameterError, RobotParams
from ..plan import Plan, Segment
from ..planner import PlanResult, plan_motion
from ..results import Figure, Outcome, figures_dict
from ..state import check_state, wrapped_difference
from ..status import Status
from ..timing.limits import CONE_FACETS, TimeLimits
from ..timing.retime import retime
from ..timing.uniform import plan_demand
from .rotor_path import Pose, RotorPath, RotorPathError, end_poses, link, qmul
from .seeds import Boundary, cruise_pose, phase_guess
from .speculation import plan_workers, solved_in_order
from .transcription import Scaling, Solution, _problem, solve

#: The friction disc inside the time planner's polygon (timing.CONE_FACETS): the plan must fit it.
DISC = math.cos(math.pi / CONE_FACETS)
#: Fraction of the top rotor speed the cruise of a guess runs at.
CRUISE_SPEED = 0.95
#: Newton polish of the end: residual tolerance (state units), sine modes per rotor, iterations.
POLISH_TOL = 1e-12
POLISH_MODES = 4
POLISH_ITERATIONS = 12
#: Largest residual the polish takes on (a larger one means the transcription was too coarse).
POLISH_MAX = 0.5
#: Largest rotation of the shell per collocation interval [rad]: Hermite-Simpson's error grows
#: as its fifth power, and the polish corrects only what stays small.
INTERVAL_TURN = 1.0
#: Distance the two phases around a cruise keep, as a multiple of the distance needed to reach
#: the cruise speed and stop at the friction limit.
LAUNCH_ROOM = 1.5
#: Least share of the rest-to-rest lower bound each phase lasts (without a cruise).
PHASE_SHARE = 0.25
#: Largest demand of a built plan over its limits (friction, rotor speed), sampled between the
#: knots: the transcription holds the limits at the knots only, and the polish moves the speeds.
#: Playback re-times the path within the limits anyway (TOPP-RA), so a few per cent between the
#: knots (up to 8 % measured) cost nothing; a plan far beyond them (26× once, a 45 ms phase)
#: has a path TOPP can only follow by chattering, and is refused.
DEMAND_SLACK = 1.25
#: Perturbation (scaled rotor speed) and generator seed of the perturbed guesses.
SEED_PERTURBATION, SEED_PERTURBATION_SEED = 1e-2, 0
#: Least distance [R] the two phases around a cruise roll for the split of a turn more to be
#: tried (at k = 2.5 the room the phases keep is 6.26 R, so a turn more can leave them nothing).
NEIGHBOUR_LOCAL = math.pi
#: The relaxed rounds' cap: the time slack times this. A reorientation in place (or nearly) has a
#: rest-to-rest bound near 0, so its cap is about the slack (2 s), while it needs 2.2 - 2.9 s
#: (measured on five in-place goals with the slack at 8 s): under the plain cap every guess fails.
RELAXED_SLACK = 2.0
#: Grading of a phase's intervals next to a cruise: lengths ∝ 1 / (GRADING + τ) (τ from the rest
#: end), the last one 0.6 of a uniform interval.
GRADING = 0.5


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


def bang_coast_bang(distance: float, accel: float, speed: float) -> float:
    """Least time to move ``distance`` from rest to rest with |a| ≤ ``accel``, |v| ≤ ``speed``."""
    if distance <= 0.0:
        return 0.0
    if distance <= speed * speed / accel:
        return 2.0 * math.sqrt(distance / accel)
    return distance / speed + speed / accel


def scaling_of(params: RobotParams, limits: TimeLimits, chart_margin: float) -> Scaling:
    """The problem's units from the planner's parameters and the limits (with margins)."""
    Jr = limits.robot.Jr
    if Jr is None or not Jr > 0:
        raise ParameterError("the limits' robot has no rotor inertia Jr (needed for the torque)")
    a0 = limits.torque.bound / Jr
    return Scaling(
        k=params.k, rate=params.c * limits.speed.bound, accel=a0 / limits.speed.bound,
        roll_accel=limits.friction.bound * limits.friction.g / params.R * DISC, inv_torque=1.0 / a0,
        chart_cos2=math.cos(chart_margin) ** 2, turn=INTERVAL_TURN,
    )  # fmt: skip


def _pose(state: NDArray[np.float64], R: float) -> tuple[NDArray, NDArray]:
    return quaternion_from_matrix(orientation_matrix(*state[:3])), state[3:5] / R


@dataclass(frozen=True)
class _Problem:
    """One motion's problem data."""

    start: NDArray[np.float64]
    goal: NDArray[np.float64]
    params: RobotParams
    scaling: Scaling
    qmax: float
    boundary: Boundary
    turns: int
    local: float  # distance the phases cover around the cruise [R]
    direction: NDArray[np.float64]
    time_cap: float
    n: int

    @property
    def grid(self) -> NDArray[np.float64]:
        """Interval lengths as fractions of their phase: uniform without a cruise; with one,
        graded so that intervals are shortest where the shell rolls fastest (next to the
        cruise), the collocation's error growing with the turn per interval."""
        n = self.n
        if self.turns == 0:
            return np.full(2 * n, 1.0 / n)
        tau = (np.arange(n) + 0.5) / n
        a = 1.0 / (GRADING + tau)
        a /= a.sum()
        return np.concatenate([a, a[::-1]])


def _guesses(pb: _Problem, count: int):
    """Up to ``count`` deterministic guesses (nodes, midpoints, accelerations, z)."""
    n, sc, b = pb.n, pb.scaling, pb.boundary
    zero = np.zeros(2)
    if pb.turns == 0:
        length = float(np.linalg.norm(b.p_goal - b.p_start)) * pb.params.R
        T = min(1.0 + 2.0 * math.sqrt(length / (sc.roll_accel * pb.params.R)), 0.9 * pb.time_cap)
        for lateral in (0.0, 0.3, -0.3)[:count]:
            nodes, mids, acc = phase_guess(b.q_start, b.p_start, zero, b.q_goal, b.p_goal, zero,
                                           T, np.full(2 * n, 0.5 / n), sc, profile="rest",
                                           lateral=lateral)  # fmt: skip
            # Split the 2n intervals into the two phases (the joint node repeated).
            yield (np.vstack([nodes[: n + 1], nodes[n:]]), mids, acc, np.array([T / 2, T / 2, 0.0]))
        return
    quats, dirs = cruise_pose(pb.direction, b)
    speed = CRUISE_SPEED * sc.rate * math.sqrt(2.0)  # [R/s]
    half = 0.5 * pb.local
    T = 2.0 * half / speed
    for qj, dj in list(zip(quats, dirs, strict=True))[:count]:
        vj = CRUISE_SPEED * dj
        pj = b.p_start + half * pb.direction
        nA, mA, aA = phase_guess(b.q_start, b.p_start, zero, qj, pj, vj, T, pb.grid[:n], sc,
                                 profile="launch")  # fmt: skip
        pk = pj + 2.0 * math.pi * pb.turns * pb.direction
        nB, mB, aB = phase_guess(qj, pk, vj, b.q_goal, b.p_goal, zero, T, pb.grid[n:], sc,
                                 profile="land")  # fmt: skip
        yield (np.vstack([nA, nB]), np.vstack([mA, mB]), np.vstack([aA, aB]),
               np.array([T, T, 0.0]))  # fmt: skip


def _perturbed(guesses):
    """The guesses with their interior rotor speeds perturbed (fixed seed, 0.01 of the limit):
    an exactly symmetric motion (a straight roll from the pole along x, say) gives guesses on
    which IPOPT can stall (under the direct transcription all three did, 3 × 250 iterations), and
    a perturbation of them converges."""
    rng = np.random.default_rng(SEED_PERTURBATION_SEED)
    for nodes, mids, acc, z in guesses:
        nodes = nodes.copy()
        nodes[1:-1, 6:8] += SEED_PERTURBATION * rng.standard_normal(nodes[1:-1, 6:8].shape)
        yield nodes, mids, acc, z


def _rounds(pb: _Problem, count: int, neighbours: bool = False):
    """(problem, guess) pairs: the first guess of :func:`_guesses`, its perturbed copy, then the
    other guesses and their perturbed copies.

    With ``neighbours`` and a cruise, the first guesses of the neighbouring splits come between
    the first guess and its perturbed copy: that of a turn more (when it leaves the phases at
    least :data:`NEIGHBOUR_LOCAL` of rolling), then that of a turn fewer (with two turns or
    more). Whether IPOPT converges depends on how the distance is split between the cruise and
    the phases more than on the guess's details. Measured on the 72 pairs at 30 and 100 m of
    bench_motion (seed 16, twelve per cell), first guesses only: 62 splits with a turn fewer
    converge and 68 with a turn more; a turn fewer gives the faster motion (median 0.7 % faster
    than the first guess's, a turn more 2.8 % slower), but the time to plan is what a failed
    guess costs (250 iterations). On the 15 pairs of seeds 16, 18 and 19 (``study_guesses.py``)
    with a cruise whose first guess gives no plan, a turn more gives one on 14 and a turn fewer
    on 10: tried second, it takes the four pairs that needed three guesses (470-625 iterations)
    to two (324-394). Without a cruise, on the 73 pairs at 3 and
    10 m, trying the perturbed copy second instead of after the two lateral bends took the
    worst pair's solver time from 3.9 s to 1.6 s. Each guess is built once, when first asked
    for (the perturbed copies are made from the same guesses: :func:`_perturbed` copies the
    nodes it moves)."""
    guesses, again = itertools.tee(_guesses(pb, count))
    first = next(guesses)  # count >= 1: every round has a first guess
    yield pb, first
    more = _with_turns(pb, pb.turns + 1)
    if neighbours and pb.turns >= 1 and more.local >= NEIGHBOUR_LOCAL:
        yield more, next(_guesses(more, 1))
    if neighbours and pb.turns >= 2:
        fewer = _with_turns(pb, pb.turns - 1)
        yield fewer, next(_guesses(fewer, 1))
    perturbed = _perturbed(again)
    yield pb, next(perturbed)
    for seed in guesses:
        yield pb, seed
    for seed in perturbed:
        yield pb, seed


def _with_turns(pb: _Problem, turns: int) -> _Problem:
    """The same motion with another number of whole cruise turns (the phases cover the rest)."""
    return replace(pb, turns=turns, local=pb.local + 2.0 * math.pi * (pb.turns - turns))


def _seeds(pb: _Problem, count: int, relaxed: float, in_place: bool):
    """(problem, guess, time cap) triples: the round of :func:`_rounds` (with the neighbouring
    splits) under the problem's cap, then again under the ``relaxed`` cap (a reorientation in
    place needs more than the plain cap allows). The caller stops at the first guess that
    converges, so a motion that converges under the plain cap is planned exactly as without the
    relaxed round. ``in_place`` (start and goal centres equal: the plain cap is the slack alone,
    shorter than any reorientation measured) goes to the relaxed round at once."""
    if not in_place:
        for problem, seed in _rounds(pb, count, neighbours=True):
            yield problem, seed, problem.time_cap
    loose = replace(pb, time_cap=relaxed)
    for problem, seed in _rounds(loose, count):
        yield problem, seed, relaxed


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


def _build(pb: _Problem, sol: Solution) -> Plan | None:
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
    q_goal, p_goal = _pose(pb.goal, 1.0)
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


@dataclass(frozen=True)
class PosedMotion:
    """A motion posed for the optimiser (:func:`pose_motion`).

    Attributes
    ----------
    problem : _Problem
        The transcription's data: boundary, whole cruise turns, the phases' distance, time cap.
    distance : float
        Centre distance ``L`` [m].
    lower_bound : float
        Rest-to-rest time over ``L`` at the friction and speed limits [s].
    accel, top : float
        The friction polygon's largest centre acceleration [m/s²] and the centre speed bound
        [m/s] the lower bound uses.
    phase_min : float
        Least duration of a phase [s].
    relaxed_cap : float
        The time cap of the relaxed rounds [s].
    """

    problem: _Problem = field(repr=False)
    distance: float
    lower_bound: float
    accel: float
    top: float
    phase_min: float
    relaxed_cap: float


def pose_motion(
    start: NDArray[np.float64],
    goal: NDArray[np.float64],
    params: RobotParams,
    limits: TimeLimits,
    opts: MotionOptions,
) -> PosedMotion:
    """The problem :func:`plan_fastest` solves from ``start`` to ``goal`` (checked states): the
    scaling, the lower bound, the cruise's whole turns and the time caps."""
    sc = scaling_of(params, limits, opts.chart_margin)
    R = params.R
    qs, ps = _pose(start, R)
    qg, pg = _pose(goal, R)
    span = pg - ps
    L = float(np.linalg.norm(span)) * R
    direction = span / np.linalg.norm(span) if L > 1e-12 else np.array([1.0, 0.0])
    accel_true = limits.friction.bound * limits.friction.g  # [m/s²], the polygon's largest
    top = math.sqrt(2.0) * sc.rate * R  # centre speed bound [m/s]
    lower = bang_coast_bang(L, accel_true, top)
    cruise_speed = CRUISE_SPEED * top
    # Whole turns: the phases keep what they need to reach the cruise speed and stop again, with
    # room to turn the orientation on the way (LAUNCH_ROOM × the bang-bang distance); the free
    # fraction δ ∈ [−π, π] of the cruise takes up the rest.
    room = LAUNCH_ROOM * cruise_speed**2 / (sc.roll_accel * R)
    turns = max(0, math.floor((L - room) / (2 * math.pi * R)))
    pb = _Problem(start, goal, params, sc, limits.speed.bound, Boundary(qs, ps, qg, pg), turns,
                  L / R - 2 * math.pi * turns, direction, opts.time_cap * lower + opts.time_slack,
                  opts.intervals)  # fmt: skip
    # Without a cruise the junction is any node of one rest-to-rest motion, so both phases may
    # be asked to last a quarter of the lower bound without excluding the optimum; it keeps a
    # phase from shrinking to a few milliseconds, where the end's polish would ask for
    # accelerations far beyond the limits.
    phase_min = PHASE_SHARE * lower if turns == 0 else 1e-3
    relaxed = opts.time_cap * lower + RELAXED_SLACK * opts.time_slack
    return PosedMotion(pb, L, lower, accel_true, top, phase_min, relaxed)


def attempt(
    problem: _Problem,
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
    problem: _Problem,
    seed: tuple[NDArray, NDArray, NDArray, NDArray],
    cap: float,
    phase_min: float,
) -> Solution:
    """IPOPT on the transcription of ``problem`` from ``seed`` under the time ``cap``."""
    return solve(problem.n, problem.boundary.vector(problem.turns), problem.scaling, seed,
                 cruise=problem.turns > 0, time_cap=cap, phase_cap=cap, phase_min=phase_min,
                 grid=problem.grid)  # fmt: skip


def finish(problem: _Problem, sol: Solution, limits: TimeLimits) -> tuple[Plan | None, str]:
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
    seeds = _seeds(pb, opts.starts, posed.relaxed_cap, in_place=L == 0.0)
    _problem(pb.n)  # the solver (built once per process) before a guess is forked off

    def solve_one(task: tuple[_Problem, tuple, float]) -> Solution:
        problem, seed, cap = task
        return solve_guess(problem, seed, cap, posed.phase_min)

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
