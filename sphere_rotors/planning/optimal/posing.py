"""A minimum-time motion posed for the optimiser, and the guesses it is solved from, in order.

:func:`pose_motion` gives the problem :func:`~sphere_rotors.planning.optimal.motion.plan_fastest`
solves: the units of the transcription (:func:`scaling_of`), the rest-to-rest lower bound
(:func:`bang_coast_bang`), the cruise's whole turns, the phases' least duration and the time caps.
:func:`guess_rounds` lists the guesses in the order they are tried (the first guess, the
neighbouring splits of the cruise, the perturbed copies, the others; then again under the relaxed
cap), each built from the boundary poses (:mod:`~sphere_rotors.planning.optimal.seeds`).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from ..motion_options import MotionOptions
from ..orientation import orientation_matrix, quaternion_from_matrix
from ..params import RobotParams
from ..timing.limits import TimeLimits
from .seeds import Boundary, cruise_pose, phase_guess
from .transcription import Scaling

#: Fraction of the top rotor speed the cruise of a guess runs at.
CRUISE_SPEED = 0.95
#: Largest rotation of the shell per collocation interval [rad]: Hermite-Simpson's error grows
#: as its fifth power, and the polish corrects only what stays small.
INTERVAL_TURN = 1.0
#: Distance the two phases around a cruise keep, as a multiple of the distance needed to reach
#: the cruise speed and stop at the friction limit.
LAUNCH_ROOM = 1.5
#: Least share of the rest-to-rest lower bound each phase lasts (without a cruise).
PHASE_SHARE = 0.25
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


def bang_coast_bang(distance: float, accel: float, speed: float) -> float:
    """Least time to move ``distance`` from rest to rest with |a| ≤ ``accel``, |v| ≤ ``speed``."""
    if distance <= 0.0:
        return 0.0
    if distance <= speed * speed / accel:
        return 2.0 * math.sqrt(distance / accel)
    return distance / speed + speed / accel


def scaling_of(params: RobotParams, limits: TimeLimits, chart_margin: float) -> Scaling:
    """The problem's units from the planner's parameters and the bounds the limit classes give
    (with margins): q̇max, A0 and the friction disc (:mod:`~sphere_rotors.planning.timing.limits`)."""
    qmax, a0 = limits.speed.bound, limits.torque.accel
    return Scaling(
        k=params.k, rate=params.c * qmax, accel=a0 / qmax,
        roll_accel=limits.friction.roll_accel(params.R), inv_torque=1.0 / a0,
        chart_cos2=math.cos(chart_margin) ** 2, turn=INTERVAL_TURN,
    )  # fmt: skip


def scaled_pose(state: NDArray[np.float64], R: float) -> tuple[NDArray, NDArray]:
    return quaternion_from_matrix(orientation_matrix(*state[:3])), state[3:5] / R


@dataclass(frozen=True)
class Problem:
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


def _guesses(pb: Problem, count: int):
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


def _rounds(pb: Problem, count: int, neighbours: bool = False):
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


def _with_turns(pb: Problem, turns: int) -> Problem:
    """The same motion with another number of whole cruise turns (the phases cover the rest)."""
    return replace(pb, turns=turns, local=pb.local + 2.0 * math.pi * (pb.turns - turns))


def guess_rounds(pb: Problem, count: int, relaxed: float, in_place: bool):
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


@dataclass(frozen=True)
class PosedMotion:
    """A motion posed for the optimiser (:func:`pose_motion`).

    Attributes
    ----------
    problem : Problem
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

    problem: Problem = field(repr=False)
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
    """The problem :func:`~sphere_rotors.planning.optimal.motion.plan_fastest` solves from
    ``start`` to ``goal`` (checked states): the scaling, the lower bound, the cruise's whole turns
    and the time caps."""
    sc = scaling_of(params, limits, opts.chart_margin)
    R = params.R
    qs, ps = scaled_pose(start, R)
    qg, pg = scaled_pose(goal, R)
    span = pg - ps
    L = float(np.linalg.norm(span)) * R
    direction = span / np.linalg.norm(span) if L > 1e-12 else np.array([1.0, 0.0])
    accel_true = limits.friction.centre_accel  # [m/s²], the polygon's largest
    top = math.sqrt(2.0) * sc.rate * R  # centre speed bound [m/s]
    lower = bang_coast_bang(L, accel_true, top)
    cruise_speed = CRUISE_SPEED * top
    # Whole turns: the phases keep what they need to reach the cruise speed and stop again, with
    # room to turn the orientation on the way (LAUNCH_ROOM × the bang-bang distance); the free
    # fraction δ ∈ [−π, π] of the cruise takes up the rest.
    room = LAUNCH_ROOM * cruise_speed**2 / (sc.roll_accel * R)
    turns = max(0, math.floor((L - room) / (2 * math.pi * R)))
    pb = Problem(start, goal, params, sc, limits.speed.bound, Boundary(qs, ps, qg, pg), turns,
                  L / R - 2 * math.pi * turns, direction, opts.time_cap * lower + opts.time_slack,
                  opts.intervals)  # fmt: skip
    # Without a cruise the junction is any node of one rest-to-rest motion, so both phases may
    # be asked to last a quarter of the lower bound without excluding the optimum; it keeps a
    # phase from shrinking to a few milliseconds, where the end's polish would ask for
    # accelerations far beyond the limits.
    phase_min = PHASE_SHARE * lower if turns == 0 else 1e-3
    relaxed = opts.time_cap * lower + RELAXED_SLACK * opts.time_slack
    return PosedMotion(pb, L, lower, accel_true, top, phase_min, relaxed)
