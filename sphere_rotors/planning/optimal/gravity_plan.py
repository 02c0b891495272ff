r"""A rest-to-rest plan that is exact for the gravity model: the driftless plan, polished (issue 34).

With the centre of mass at ``d`` from the centre, the momentum about the contact point is a
state (:mod:`~sphere_rotors.planning.gravity_model`): ``L̇ = m g e3 × r − m v_P × v_G``. A plan
for the driftless model, played on that robot, misses its goal by centimetres (0.03-0.18 R at
1-5 mm, docs/guide/gravity.md) and ends with the shell still turning (``L(T) ≠ 0``).

Between two states of the rest set (``gravity.rest_attitude(d)``: the centre of mass straight
below the centre, ψ, x and y free) the rotor speeds come from the minimum-time problem with the
momentum as a state (:func:`nlp_legs`, :mod:`~sphere_rotors.planning.optimal.transcription_gravity`,
seeded with the driftless minimum-time plan) and are polished (:func:`polish_for_gravity`):
Gauss-Newton with min-norm steps on sine modes of both rotor pairs (the ends kept, so the rotors
start and stop at rest; a cruise's constant speeds kept), on the residual of the gravity model's
end

.. math:: r = (2\,\mathrm{vec}(q_g^{-1} ⊗ q(T)),\; (p(T) − p_g)/R,\; L(T)/J_{xx} · 1\,\mathrm{s}),

the pose's 5 numbers of :func:`~sphere_rotors.planning.optimal.motion._residuals` and the
momentum as the shell's angular velocity it leaves (rad/s, over one second): at the goal with the
rotors stopped, ``L(T) = 0`` is rest (``ω = 0`` and, on the rest set, no torque). The whole plan
(every phase, the cruise included) is integrated with the gravity model, by classical Runge-Kutta
on a grid of at most :data:`STEP` that holds the knots (the rotor speeds are linear on every
step, so the inputs are exact; the perturbations of the Jacobian in one batched integration).
The NLP's speeds end 1e-6 to 3e-3 from that (its collocation), so 1-4 steps do.

A driftless plan's cruise is collocated with its phases (:func:`_two_phases`): it is exact
only without a torque. When the NLP gives no speeds (IPOPT failed) or their polish fails, the
driftless plan's own speeds are polished. The rotors cannot change L, only gravity's impulse can, and it
and the rotors' authority over it both scale with ``|d|``: removing L(T) from the driftless
path needs a change of the attitude history of order 1 at any offset. A polished plan beyond the
limits is therefore polished again on the same path uniformly slower (:data:`SLOWDOWNS`):
measured 1.4-3.0× the minimum-time plan's duration for the driftless speeds, 1.17-1.56× for the
NLP's (docs/guide/gravity.md).

The pieces of the plan are :class:`~sphere_rotors.planning.optimal.gravity_path.GravityPath`: their ``state(t)`` is that integration (a cubic
Hermite interpolant of the nodes with the model's rates), so the plan's final state is the goal
and the playback's error-to-plan checks compare MuJoCo with the gravity model's motion. The
polished plan is checked against the limits the planner used (friction cone, rotor speed and
torque, with the gravity model's ``ω̇``) as ``motion._excess`` does.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..gravity import rest_attitude
from ..gravity_model import GravityModel
from ..motion_options import MotionOptions
from ..params import ParameterError
from ..plan import Plan, Segment
from ..planner import AT_GOAL, PartSummary, PlanResult
from ..state import SINGULAR_MARGIN, check_state, wrapped_difference
from ..status import Status
from ..timing.limits import TimeLimits
from .gravity_path import (
    GravityPath,
    _batch_end,
    _grid,
    _rollout,
    _state_of,
    orientation_of,
)
from .motion import DEMAND_SLACK, _residuals
from .posing import pose_motion, scaled_pose
from .rotor_path import RotorPath
from .transcription_gravity import gravity_scaling, seed_of_plan, solve_gravity

#: Sine modes per rotor pair on a polished phase; Gauss-Newton iterations; residual tolerance.
MODES = 6
ITERATIONS = 40
TOL = 1e-11
#: Largest end residual the polish takes on (rad, R, rad/s).
POLISH_MAX = 0.6
#: The momentum residual's time: L(T)/J_xx is the shell's rate after the end; times 1 s, rad.
MOMENTUM_TIME = 1.0
#: Uniform slow-downs of the driftless path tried when the polished plan breaks a limit.
SLOWDOWNS = 5
#: The demand the next slow-down aims at, and one close enough to stop (of the bound × slack).
TARGET = 0.95
CLOSE = 0.85
#: A step that leaves more than this of the residual gets a new Jacobian (else Broyden's update).
REFRESH = 0.5
#: The Jacobian's Runge-Kutta step [s] (O(h⁴): its columns to about 1e-6 relative).
JACOBIAN_STEP = 1e-2
#: The gravity NLP's cap on the total time, in driftless minimum-time plans.
NLP_CAP = 3.0


@dataclass(frozen=True)
class GravityPolish:
    """Outcome of :func:`polish_for_gravity`.

    Attributes
    ----------
    plan : Plan or None
        The plan of :class:`GravityPath` pieces (None: not polished, ``message`` says why).
    message : str
    residual : float
        The largest end residual before the polish (rad, R, rad/s): the driftless plan's miss.
    final_residual : float
        The same after it.
    iterations : int
        Gauss-Newton iterations.
    end_momentum : float
        |L(T)| of the polished plan [kg m²/s].
    time_scale : float
        How much slower than the minimum-time plan the polished path was taken (1: not).
    """

    plan: Plan | None
    message: str
    residual: float
    final_residual: float
    iterations: int
    end_momentum: float
    time_scale: float


def _end_residual(y: NDArray, q_goal: NDArray, p_goal: NDArray, model: GravityModel) -> NDArray:
    """Residuals (B, 8) of end states (B, 9): pose (5) and ``L / J_xx · MOMENTUM_TIME`` (3)."""
    pose = _residuals(y[:, :6], q_goal, p_goal, model.params.R)
    return np.concatenate([pose, y[:, 6:] * (MOMENTUM_TIME / model.Jxx)], axis=1)


def _legs(plan: Plan) -> list[tuple[str, NDArray, NDArray]]:
    """(kind, knots, speeds) of every piece of a minimum-time plan (one piece per segment)."""
    legs = []
    for seg in plan.segments:
        for piece in seg.pieces:
            if not isinstance(piece, RotorPath):
                raise TypeError(f"the gravity polish needs a minimum-time plan, got a "
                                f"{type(piece).__name__} piece")  # fmt: skip
            legs.append((piece.kind, piece.knots, piece.speeds))
    return legs


def _polish_legs(model: GravityModel, y0: NDArray, legs: list[tuple[str, NDArray, NDArray]],
                 free: list[int], goal: NDArray, scale: float) -> tuple[list | None, int, float, float]:  # fmt: skip
    """Speeds of ``legs`` (integrated in order from ``y0``) with the interior knots of the legs
    ``free`` moved by sine modes (the ends kept), such that the gravity model's end is the goal
    at rest (None when it does not converge), the iterations, and the largest end residual after
    and before the polish."""
    q_goal, p_goal = scaled_pose(goal, 1.0)
    grids, coarse, offsets, t0 = [], [], [], 0.0
    for _, knots, _ in legs:
        grids.append(t0 + _grid(knots)[:-1])
        coarse.append(t0 + _grid(knots, JACOBIAN_STEP)[:-1])
        offsets.append(t0)
        t0 += float(knots[-1])
    t, t_jac = np.concatenate([*grids, [t0]]), np.concatenate([*coarse, [t0]])
    bases = []
    for j in free:
        m = legs[j][1].size - 1
        i = np.arange(m + 1)
        bases.append(np.stack([np.sin((k + 1) * np.pi * i / m) for k in range(MODES)], -1))
    nc = 2 * MODES * len(free)

    def speeds_of(c: NDArray) -> list[NDArray]:  # (B, nc) -> per leg (B, m + 1, 2)
        out = [np.broadcast_to(s, (c.shape[0], *s.shape)) for _, _, s in legs]
        for n, (j, basis) in enumerate(zip(free, bases, strict=True)):
            cc = c[:, 2 * MODES * n : 2 * MODES * (n + 1)]
            delta = np.stack([cc[:, :MODES] @ basis.T, cc[:, MODES:] @ basis.T], -1)
            out[j] = out[j] + scale * delta
        return out

    knots_all = np.concatenate([o + k[:-1] for o, (_, k, _) in zip(offsets, legs, strict=True)]
                               + [[t0]])  # fmt: skip

    def on_grid(sp: list[NDArray], t: NDArray) -> NDArray:  # -> (B, N, 2)
        vals = np.concatenate([s[:, :-1] for s in sp] + [sp[-1][:, -1:]], axis=1)
        return np.stack([np.stack([np.interp(t, knots_all, v[:, k]) for k in range(2)], -1)
                         for v in vals])  # fmt: skip

    def ends(c: NDArray) -> NDArray:
        if c.shape[0] == 1:  # one history: the plain-float steps (10× faster than arrays)
            return _rollout(model, t, on_grid(speeds_of(c), t)[0], y0)[-1:]
        # The Jacobian's columns on the coarse grid (it steers the steps, the residual is fine)
        return _batch_end(model, t_jac, on_grid(speeds_of(c), t_jac), y0)

    first = _end_residual(ends(np.zeros((1, nc))), q_goal, p_goal, model)[0]
    before = float(np.abs(first).max())
    if not before <= POLISH_MAX:
        return None, 0, before, before
    c, r, jac, total = np.zeros(nc), first, None, 0
    while total < ITERATIONS and not np.abs(r).max() <= TOL:
        total += 1
        if jac is None:
            eps = 1e-5
            base = _end_residual(ends(np.vstack([c, c + eps * np.eye(nc)])), q_goal, p_goal, model)
            jac = ((base[1:] - base[0]) / eps).T
        step = np.linalg.lstsq(jac, -r, rcond=None)[0]
        step *= min(1.0, 10.0 / max(float(np.abs(step).max()), 1e-300))  # a trust region
        r_new = _end_residual(ends((c + step)[None]), q_goal, p_goal, model)[0]
        if not np.all(np.isfinite(r_new)):
            return None, total, math.inf, before
        if np.abs(r_new).max() > REFRESH * np.abs(r).max():
            jac = None  # a step that contracted slowly: a new Jacobian
        else:  # Broyden's rank-one update along the step's secant
            jac = jac + np.outer(r_new - r - jac @ step, step) / float(step @ step)
        c, r = c + step, r_new
    ok = np.abs(r).max() <= TOL
    out = [s[0] for s in speeds_of(c[None])] if ok else None
    return out, total, float(np.abs(r).max()), before


def gravity_excess(plan: Plan, limits: TimeLimits, model: GravityModel) -> tuple[float, str]:
    """The largest demand over ``DEMAND_SLACK`` times its bound of a plan of
    :class:`GravityPath` pieces (sampled on its integration grid, with the gravity model's ``ω``
    differentiated), and the limits it exceeds (friction, rotor speed, torque: the limit classes
    the planner uses, as ``motion._excess`` does), or ""."""
    worst = {lim.name: 0.0 for lim in limits}
    for seg in plan.segments:
        for piece in seg.pieces:
            t, y = piece._t, piece._y
            if t.size < 3:
                continue
            q = piece.rotor_speeds(t, model.params.c)
            rot = np.stack([orientation_of(v) for v in y[:, :4]])
            w = model.angular_velocity(rot, y[:, 6:], q)
            wd, qd = np.gradient(w, t, axis=0), np.gradient(q, t, axis=0)
            for lim in limits:
                worst[lim.name] = max(worst[lim.name], lim.demand(q, qd, wd, 1.0))
    ratio = {lim.name: worst[lim.name] / (DEMAND_SLACK * lim.bound) for lim in limits}
    over = [f"{lim.name} {worst[lim.name]:.3g} > {lim.bound:.3g}" for lim in limits
            if not ratio[lim.name] <= 1.0]  # fmt: skip
    return max(ratio.values()), ", ".join(over)


def polish_for_gravity(plan: Plan, goal: ArrayLike, model: GravityModel, limits: TimeLimits,
                       legs: list | None = None) -> GravityPolish:  # fmt: skip
    """The minimum-time ``plan`` (driftless, rest to rest) made exact for the gravity ``model``:
    every phase integrated with it, the last phase's speeds polished so that the end is
    ``goal`` with ``L(T) = 0`` (module notes), then checked against ``limits``.

    Parameters
    ----------
    plan : Plan
        A minimum-time plan (:class:`RotorPath` pieces) from its start to ``goal``, both at rest.
    goal : array_like, shape (5,)
    model : GravityModel
    limits : TimeLimits
        The planner's limits with their margins.
    legs : list of (kind, knots, speeds), optional
        The speeds to polish instead of ``plan``'s (the gravity NLP's, :func:`nlp_legs`: the
        same segments); ``plan`` then gives the start and the segments' names.

    Returns
    -------
    GravityPolish
        ``plan`` None when the polish does not converge or the polished plan breaks a limit
        (``message`` names it); never raises for a hard problem.
    """
    legs = _legs(plan) if legs is None else legs
    if not legs:
        return GravityPolish(plan, "an empty plan: nothing to polish", 0.0, 0.0, 0, 0.0, 1.0)
    goal = np.asarray(goal, dtype=float)
    scale, tried, best, last = 1.0, [], None, None
    for _ in range(SLOWDOWNS):
        result, ratio = _polished(plan, legs, goal, model, limits, scale)
        tried.append(f"{scale:.3g}")
        if result.plan is not None:
            best = result
            if not 0.0 < ratio < CLOSE:
                break
        elif not (math.isfinite(ratio) and ratio > 1.0):
            break  # the polish did not converge: no time scale is the cure
        # The next scale from demand ∝ s^−p (the same path slower: an acceleration demand
        # falls as 1/s², and the shape the polish needs changes with s): p from the last two
        # scales, 2 at first, towards TARGET of the bound.
        p = 2.0
        if last is not None and scale != last[0]:
            p = max(1.0, -math.log(ratio / last[1]) / math.log(scale / last[0]))
        last, scale = (scale, ratio), scale * (ratio / TARGET) ** (1.0 / p)
        if best is not None and scale >= best.time_scale:
            break
    if best is not None:
        return replace(best, message=f"{best.message} (time scales tried: {', '.join(tried)})")
    return replace(result, message=f"{result.message} (time scales tried: {', '.join(tried)})")


def _polished(plan: Plan, legs: list[tuple[str, NDArray, NDArray]], goal: NDArray,
              model: GravityModel, limits: TimeLimits,
              scale: float) -> tuple[GravityPolish, float]:  # fmt: skip
    """:func:`polish_for_gravity` at one uniform time scale of the driftless plan (its path
    ``scale`` times slower: knots × s, speeds / s): the result and its limits' ratio."""
    legs = [(kind, knots * scale, speeds / scale) for kind, knots, speeds in legs]
    qmax = float(np.abs(np.concatenate([s for _, _, s in legs])).max())
    free = [j for j, (kind, _, _) in enumerate(legs) if kind != "cruise"]
    start = _state_of(plan.start)
    polished, its, final, before = _polish_legs(model, start, legs, free, goal,
                                                0.01 * max(qmax, 1e-9))  # fmt: skip
    if polished is None:
        return GravityPolish(None, f"the gravity polish did not converge (end residual "
                             f"{before:.2e} before, {final:.2e} after {its} iterations)",
                             before, final, its, math.nan, scale), math.nan  # fmt: skip
    pieces, y, ref = [], start, np.asarray(plan.start[:3], float)
    for (kind, knots, _), speeds in zip(legs, polished, strict=True):
        piece = GravityPath(kind, knots, speeds, model, y, ref)
        pieces.append(piece)
        y, ref = piece.end, piece.end_angles
    segments, t0 = [], 0.0
    named = [(seg.part, seg.iteration) for seg in plan.segments]
    if len(named) != len(pieces):  # the NLP's two phases in place of launch, cruise, landing
        named = [("optimal", 0), ("optimal", 1)]
    for (part, it), piece in zip(named, pieces, strict=True):
        segments.append(Segment(part=part, iteration=it, t0=t0, pieces=(piece,)))
        t0 += piece.duration
    out = Plan(params=plan.params, start=plan.start, segments=tuple(segments), timing=plan.timing)
    l_end = float(np.linalg.norm(y[6:]))
    ratio, excess = gravity_excess(out, limits, model)
    slow = f", the path {scale:.3g}× slower" if scale != 1.0 else ""
    msg = (f"gravity polish: end residual {before:.2e} → {final:.2e} in {its} iterations"
           f"{slow}, |L(T)| {l_end:.1e} kg m²/s")  # fmt: skip
    if excess:
        return GravityPolish(None, f"{msg}; the polished plan exceeds the limits ({excess})",
                             before, final, its, l_end, scale), ratio  # fmt: skip
    return GravityPolish(out, msg, before, final, its, l_end, scale), ratio


def _two_phases(legs: list, n: int) -> list:
    """Launch, cruise and landing as two phases of ``n`` uniform intervals, each taking half of
    the cruise: the NLP collocates the roll that the driftless plan cruises (exact only without a
    torque), its speeds sampled at the new knots (a seed)."""
    offsets = np.cumsum([0.0] + [float(k[-1]) for _, k, _ in legs])
    t = np.concatenate([o + k[:-1] for o, (_, k, _) in zip(offsets, legs, strict=False)]
                       + [offsets[-1:]])  # fmt: skip
    v = np.concatenate([sp[:-1] for _, _, sp in legs] + [legs[-1][2][-1:]])
    half = offsets[1] + 0.5 * float(legs[1][1][-1])
    out = []
    for a, b in ((0.0, half), (half, offsets[-1])):
        knots = np.linspace(a, b, n + 1)
        out.append(("optimal", knots - a, np.stack([np.interp(knots, t, v[:, i])
                                                      for i in range(2)], -1)))  # fmt: skip
    return out


def nlp_legs(plan: Plan, goal: ArrayLike, model: GravityModel, limits: TimeLimits,
             options: MotionOptions | None = None) -> tuple[list | None, str]:  # fmt: skip
    """The legs (kind, knots, speeds) of the minimum-time problem with the momentum as a state
    (:mod:`~sphere_rotors.planning.optimal.transcription_gravity`), seeded with the driftless
    minimum-time ``plan`` (its speeds integrated on the gravity model; a cruise split between
    the two phases, :func:`_two_phases`), or None and why not (IPOPT did not converge)."""
    legs = _legs(plan)
    if len(legs) == 3 and legs[1][0] == "cruise":
        legs = _two_phases(legs, legs[0][1].size - 1)
    if len(legs) != 2 or any(kind == "cruise" for kind, _, _ in legs):
        return None, "the driftless plan is neither two phases nor launch, cruise and landing"
    start, goal = check_state("start", plan.start), check_state("goal", goal)
    posed = pose_motion(start, goal, model.params, limits, options or MotionOptions())
    pb, sc = posed.problem, posed.problem.scaling
    if any(k.size != pb.n + 1 for _, k, _ in legs):
        return None, "the driftless plan is not the gravity NLP's grid"
    phases, y, ref = [], _state_of(plan.start), np.asarray(plan.start[:3], float)
    for kind, knots, speeds in legs:
        phases.append(GravityPath(kind, knots, speeds, model, y, ref))
        y, ref = phases[-1].end, phases[-1].end_angles
    seed = seed_of_plan(phases, sc.rate, pb.qmax, sc.accel, float(model.params.Jr))
    grid = np.concatenate([np.diff(k) / k[-1] for _, k, _ in legs])
    robot = np.concatenate([sc.vector(), gravity_scaling(model, sc.rate).vector()])
    sol = solve_gravity(pb.n, pb.boundary.vector(0), robot, seed, grid,
                        time_cap=NLP_CAP * plan.duration, phase_min=posed.phase_min)  # fmt: skip
    if not sol.success:
        return None, f"the gravity NLP did not converge (IPOPT: {sol.status})"
    out = []
    for (kind, _, _), T, v, w in zip(legs, sol.durations, sol.speeds, (grid[: pb.n], grid[pb.n :]),
                                     strict=True):  # fmt: skip
        knots = T * np.concatenate([[0.0], np.cumsum(w)])
        knots[-1] = T
        out.append((kind, knots, v * pb.qmax))
    out[0][2][0] = out[1][2][-1] = 0.0
    out[1][2][0] = out[0][2][-1]  # continuity through the junction (to IPOPT's tolerance)
    return out, (f"gravity NLP: {sol.durations[0] + sol.durations[1]:.3g} s in "
                 f"{sol.iterations} IPOPT iterations ({sol.seconds:.1f} s)")  # fmt: skip


#: How far (rad) a start's or goal's ϑ, ϕ may be from ``rest_attitude(d)`` and count as at rest.
REST_TOL = 1e-9


def off_rest_set(name: str, state: ArrayLike, offset: ArrayLike) -> str:
    """Empty when ``state`` (ϑ, ϕ, ψ, x, y) is on the rest set of the offset (within
    :data:`REST_TOL`), else why not, naming the nearest state at rest (its ψ, x, y; ϑ on its
    branch); ``name`` is "start" or "goal"."""
    s = np.asarray(state, dtype=float)
    theta, phi = rest_attitude(offset, reference=float(s[0]))
    if abs(theta - s[0]) <= REST_TOL and abs(phi - s[1]) <= REST_TOL:
        return ""
    rest = ", ".join(f"{v:.12g}" for v in (theta, phi, *s[2:5]))
    # With no component along n3 the rest attitude is on the singular line: nothing to name.
    singular = abs(math.cos(theta) * math.cos(phi)) < SINGULAR_MARGIN
    if singular:
        return (f"[robot] com_offset = {[float(v) for v in offset]} m lies in the rotors' plane "
                "(no component along n3): the robot rests only with its contact point in that "
                "plane, on the singular line ϑ = ±π/2 or ϕ = ±π/2, where no plan can start or "
                f"end, so the {name} cannot be at rest (an offset the planner is not told is the "
                "plant fault [faults] com_offset_x/_y/_z)")  # fmt: skip
    return (f"[robot] com_offset = {[float(v) for v in offset]} m: the {name} is not at rest "
            "under this offset (its gravity torque turns the shell there), and the planner's "
            "gravity model plans between states at rest only (an offset the planner is not told "
            "is the plant fault [faults] com_offset_x/_y/_z). Under this offset the robot rests "
            f"only with the centre of mass below the centre: the nearest {name} at rest is "
            f"(ϑ, ϕ, ψ, x, y) = ({rest})")  # fmt: skip


def plan_with_gravity(result: PlanResult, model: GravityModel, limits: TimeLimits | None,
                      options: MotionOptions | None = None) -> PlanResult:  # fmt: skip
    """``result`` (the driftless planner's, from a start on the rest set to a goal on it) with
    its plan made exact for the gravity ``model``, or marked not converged saying why (a
    steering fallback, no limits, the polish failed or broke a limit).

    The minimum-time problem with the momentum as a state (:func:`nlp_legs`, posed with
    ``options``, the scenario's ``[optimal]``) gives the speeds, which the gravity polish
    (:func:`polish_for_gravity`) puts exactly on the goal with ``L(T) = 0`` and checks against
    the limits. When it gives none (IPOPT failed) or its polish fails, the driftless
    plan is polished instead (slowed uniformly until it fits). The message says which ran.

    Raises
    ------
    ParameterError
        The start or the goal is off the rest set (the message names the nearest goal at rest).
    """
    for name, state in (("goal", result.goal), ("start", result.start)):
        if why := off_rest_set(name, state, model.offset):
            raise ParameterError(why)
    if result.message == AT_GOAL or not result.plan.segments:
        return result  # on the rest set, with nothing to do, the robot stays (no torque)

    def failed(why: str) -> PlanResult:
        return replace(result, status=Status.FAILED, message=f"{result.message}; {why}",
                       warnings=(*result.warnings, why))  # fmt: skip

    if limits is None or result.method != "optimal":
        return failed("the gravity polish of a centre-of-mass offset needs the minimum-time "
                      "plan (method optimal, with the robot's limits), which did not run or "
                      "fell back")  # fmt: skip
    wall = time.perf_counter()
    legs, how = nlp_legs(result.plan, result.goal, model, limits, options)
    pol = polish_for_gravity(result.plan, result.goal, model, limits, legs) if legs else None
    if pol is None or pol.plan is None:  # today's path: the driftless plan polished
        if pol is not None:
            how = f"{how}, its polish failed: {pol.message}"
        how = f"gravity NLP not used ({how})"
        pol = polish_for_gravity(result.plan, result.goal, model, limits)
    pol = replace(pol, message=f"{how}; {pol.message}")
    seconds = result.plan_seconds + time.perf_counter() - wall
    if pol.plan is None:
        return replace(failed(pol.message), plan_seconds=seconds)
    final = pol.plan.final_state
    errors = tuple(float(abs(e)) for e in wrapped_difference(final, result.goal))
    names = result.parts if len(result.parts) == len(pol.plan.segments) else result.parts[::2]
    parts = tuple(PartSummary.exact(p.name, seg.final_state, seg.duration)
                  for p, seg in zip(names, pol.plan.segments, strict=True))  # fmt: skip
    return replace(result, message=f"{result.message}; {pol.message}", plan=pol.plan,
                   parts=parts, final_state=final, errors=errors, closest_state=final,
                   closest_errors=errors, closest_time=pol.plan.duration,
                   plan_seconds=seconds)  # fmt: skip
