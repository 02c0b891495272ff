"""Closed-loop iterative steering with MuJoCo as the plant (Section III-B, one iteration at a time).

Every iteration's controls come from :func:`~sphere_rotors.steering.heading_step` or
:func:`~sphere_rotors.steering.position_step` with the *planner's* parameters (possibly wrong),
evaluated at the state MuJoCo reached at the end of the previous iteration; when that state is off
the south pole, a short geodesic roll brings it back first. State order (ϑ, ϕ, ψ, x, y).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .params import RobotParams
from .plan import Plan, Segment
from .planner import PlannerOptions, check_state, wrapped_difference
from .playback import Playback, PlaybackStatus, choose_time_scale, initial_physics_state, play_plan
from .quadrature import QuadratureError, integrate_triangular
from .steering import CirclePiece, heading_step, position_step
from .trace import Trace
from .trivial import GeodesicRoll, roll_from_south_pole, roll_to_south_pole, south_pole_image

#: Roll back to the south pole when hypot(ϑ, ϕ) measured exceeds this [rad].
POLE_TOLERANCE = 1e-4
#: Shortest roll [s of plan time], so that a tiny correction spans many control steps.
MIN_ROLL_DURATION = 0.5
#: Zero-command time after each iteration [s].
ITERATION_TAIL = 0.05


@dataclass(frozen=True)
class ClosedLoopResult:
    """Outcome of :func:`steer_closed_loop`.

    Attributes
    ----------
    status : str
        ``converged``, ``max_iterations`` or ``failed`` (a playback failed or a step was singular).
    message : str
    iterations : dict
        Steering iterations per part (``heading``, ``position``) and ``pole_rolls``.
    final_state : tuple
        MuJoCo's state at the end.
    errors : tuple
        |final_state − goal| per coordinate (ϑ, ψ modulo 2π).
    trace : Trace
        The whole run (segments in the order they were played).
    time_scale : float
    """

    status: str
    message: str
    iterations: dict
    final_state: tuple[float, ...]
    errors: tuple[float, ...]
    trace: Trace = field(repr=False)
    time_scale: float

    @property
    def converged(self) -> bool:
        return self.status == "converged"


def _min_roll(roll: GeodesicRoll, rate: float) -> GeodesicRoll:
    duration = max(abs(roll.angle) / rate, MIN_ROLL_DURATION)
    return GeodesicRoll(roll.kind, roll.start, roll.axis, roll.angle, duration, roll.R)


class _Runner:
    """Plays one segment at a time, continuing the same MuJoCo state."""

    def __init__(self, model, start, params, options, time_scale):
        self.model, self.params, self.options = model, params, options
        self.data = mujoco.MjData(model)
        self.physics, _, _ = initial_physics_state(model, start)
        self.state = np.asarray(start, dtype=float)
        self.t = 0.0
        self.traces: list[Trace] = []
        self.time_scale = time_scale
        self.failure: str | None = None

    def play(self, part: str, iteration: int, pieces: tuple) -> Playback:
        seg = Segment(part=part, iteration=iteration, t0=0.0, pieces=pieces)
        plan = Plan(self.params, tuple(map(float, self.state)), (seg,), self.options.timing)
        scale = choose_time_scale(plan, self.model) if self.time_scale is None else self.time_scale
        pb = play_plan(
            plan, self.model, time_scale=scale, tail_time=ITERATION_TAIL,
            initial_state=self.physics, t0=self.t, data=self.data,
        )  # fmt: skip
        self.traces.append(pb.trace)
        self.physics = pb.final_physics_state
        self.t = float(pb.trace.t[-1])
        # Unwrap the measured angles next to the prediction.
        pred = np.asarray(pb.trace.planned[-1])
        meas = np.asarray(pb.trace.state[-1], dtype=float)
        for j in (0, 2):
            meas[j] += 2 * math.pi * round((pred[j] - meas[j]) / (2 * math.pi))
        self.state = meas
        if pb.status is not PlaybackStatus.OK:
            self.failure = f"{part} iteration {iteration}: {pb.message}"
        return pb

    def roll_to_pole(self, iteration: int) -> None:
        roll = roll_to_south_pole(self.state, self.params, rate=self.options.trivial_rate)
        self.play("pole_roll", iteration, (_min_roll(roll, self.options.trivial_rate),))

    def trace(self) -> Trace:
        parts, iters, seg, piece, arrays = [], [], [], [], {}
        names = ("t", "state", "planned", "quat", "pos", "rotor_angle", "rotor_speed", "command")
        for i, tr in enumerate(self.traces):
            sl = slice(None) if i == 0 else slice(1, None)
            for n in names:
                arrays.setdefault(n, []).append(getattr(tr, n)[sl])
            seg.append(tr.segment[sl] + len(parts))
            piece.append(tr.piece[sl])
            parts.extend(tr.segment_part.tolist())
            iters.extend(tr.segment_iteration.tolist())
        return Trace(
            **{n: np.concatenate(v) for n, v in arrays.items()},
            segment=np.concatenate(seg).astype(np.intp), piece=np.concatenate(piece).astype(np.intp),
            segment_part=np.array(parts, dtype=np.str_), segment_iteration=np.array(iters, dtype=np.intp),
        )  # fmt: skip


def steer_closed_loop(
    start: ArrayLike,
    goal: ArrayLike,
    model: mujoco.MjModel,
    params: RobotParams,
    options: PlannerOptions | None = None,
    *,
    time_scale: float | None = None,
    max_iterations: int | None = None,
    pole_tolerance: float = POLE_TOLERANCE,
) -> ClosedLoopResult:
    """Steer the MuJoCo model from ``start`` to ``goal`` re-planning every iteration.

    Parameters
    ----------
    start, goal : array_like, shape (5,)
    model : mujoco.MjModel
        The plant.
    params : RobotParams
        The planner's parameters (k may be deliberately wrong).
    options : PlannerOptions
        η, ΔT, tol, timing and trivial_rate as for the open-loop planner.
    time_scale : float, optional
        Real time per plan time of every played segment; None chooses one per segment.
    max_iterations : int, optional
        Iteration cap per part (default ``options.max_iterations``).
    """
    options = options or PlannerOptions()
    xs, xg = check_state("start", start), check_state("goal", goal)
    cap = options.max_iterations if max_iterations is None else int(max_iterations)
    run = _Runner(model, xs, params, options, time_scale)
    counts = {"heading": 0, "position": 0, "pole_rolls": 0}
    status, message = "converged", "reached the goal within tolerance"

    def pole_ok() -> bool:
        return math.hypot(run.state[0], run.state[1]) <= pole_tolerance

    # 1. Roll to the south pole.
    if not pole_ok():
        roll = roll_to_south_pole(run.state, params, rate=options.trivial_rate)
        run.play("trivial_start", 0, (_min_roll(roll, options.trivial_rate),))

    image = south_pole_image(xg, params)

    def psi_goal() -> float:
        g = image[2]
        return g - 2 * math.pi * round((g - run.state[2]) / (2 * math.pi))

    def xy_goal() -> NDArray[np.float64]:
        pole = np.array([0.0, 0.0, run.state[2], 0.0, 0.0])
        return xg[3:5] - roll_from_south_pole(pole, xg, params, rate=1.0).end[3:5]

    def err(part: str) -> float:
        if part == "heading":
            return abs(psi_goal() - run.state[2])
        g = xy_goal()
        return math.hypot(run.state[3] - g[0], run.state[4] - g[1])

    # 2. Heading, then position, one measured iteration at a time.
    for part in ("heading", "position"):
        steering = options.steering(part)
        while run.failure is None and err(part) >= options.tol:
            if counts[part] >= cap:
                status, message = "max_iterations", f"{part}: iteration cap {cap} reached"
                break
            if not pole_ok():
                run.roll_to_pole(counts["pole_rolls"])
                counts["pole_rolls"] += 1
                if run.failure is not None:
                    break
            x = run.state.copy()
            if part == "heading":
                circles = (heading_step(x, psi_goal(), params, steering)[0],)
                kinds = ("heading",)
            else:
                a, b, _, _ = position_step(x, xy_goal(), params, steering)
                circles, kinds = (a, b), ("position_a", "position_b")
            pieces = []
            try:
                for kind, circ in zip(kinds, circles, strict=True):
                    path = integrate_triangular(circ.inputs, x, circ.duration, params)
                    pieces.append(CirclePiece(kind=kind, circle=circ, path=path))
                    x = path.end
            except QuadratureError as e:
                run.failure = f"{part} iteration {counts[part]}: {e}"
                break
            run.play(part, counts[part], tuple(pieces))
            counts[part] += 1
        if status != "converged" or run.failure is not None:
            break

    # 3. Roll to the goal's ϑ, ϕ.
    if run.failure is None and status == "converged":
        if not pole_ok():
            run.roll_to_pole(counts["pole_rolls"])
            counts["pole_rolls"] += 1
        roll = roll_from_south_pole(run.state, xg, params, rate=options.trivial_rate)
        if run.failure is None and abs(roll.angle) > 1e-12:
            run.play("trivial_end", 0, (_min_roll(roll, options.trivial_rate),))
    if run.failure is not None:
        status, message = "failed", run.failure
    final = tuple(float(v) for v in run.state)
    errors = tuple(float(abs(e)) for e in wrapped_difference(final, xg))
    if status == "converged" and max(errors) > max(options.tol, 1e-12) * 10:
        message = f"steered within tol; final roll left {max(errors):.3g}"
    return ClosedLoopResult(
        status=status, message=message, iterations=counts, final_state=final, errors=errors,
        trace=run.trace(), time_scale=float("nan") if time_scale is None else float(time_scale),
    )  # fmt: skip
