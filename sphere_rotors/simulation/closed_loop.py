"""Closed-loop iterative steering with MuJoCo as the plant (Section III-B, one iteration at a time).

Every iteration is the open-loop planner's own (:func:`~sphere_rotors.planning.steering.steering_iteration`,
either step law) with the *planner's* parameters (possibly wrong), started from the state MuJoCo
reached at the end of the previous iteration; the automatic law's acceptance test therefore runs
on the planner's model, and MuJoCo executes the accepted step. When the measured state is off the
south pole, a short geodesic roll brings it back first. State order (ϑ, ϕ, ψ, x, y).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..planning.angles import nearest_branch
from ..planning.params import RobotParams
from ..planning.plan import Plan, Segment
from ..planning.planner_options import PlannerOptions
from ..planning.quadrature import MIN_DEGREE
from ..planning.state import check_state, in_radii, wrapped_difference
from ..planning.status import Status
from ..planning.steering.laws import steering_iteration
from ..planning.steering.loop import iteration_budget
from ..planning.timing.uniform import uniform_choice
from ..planning.trivial import (
    GeodesicRoll,
    pole_target_xy,
    roll_from_south_pole,
    roll_to_south_pole,
    south_pole_image,
)
from .playback import Playback, initial_physics_state, play_plan
from .robot import SimRobot
from .trace import Trace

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
    status : Status
        ``CONVERGED``, ``MAX_ITERATIONS`` or ``FAILED`` (a playback failed or a step could not be
        integrated).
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

    status: Status
    message: str
    iterations: dict
    final_state: tuple[float, ...]
    errors: tuple[float, ...]
    trace: Trace = field(repr=False)
    time_scale: float

    @property
    def converged(self) -> bool:
        return self.status is Status.CONVERGED


def _min_roll(roll: GeodesicRoll, rate: float) -> GeodesicRoll:
    duration = max(abs(roll.angle) / rate, MIN_ROLL_DURATION)
    return GeodesicRoll(roll.kind, roll.start, roll.axis, roll.angle, duration, roll.R)


class _Runner:
    """Plays one segment at a time, continuing the same MuJoCo state."""

    def __init__(
        self,
        robot: SimRobot,
        start: NDArray[np.float64],
        goal: NDArray[np.float64],
        params: RobotParams,
        options: PlannerOptions,
        time_scale: float | None,
    ) -> None:
        self.robot, self.params, self.options = robot, params, options
        self.goal = goal
        self.image = south_pole_image(goal, params)
        self.data = mujoco.MjData(robot.model)
        self.physics, _ = initial_physics_state(robot, start)
        self.state = np.asarray(start, dtype=float)
        self.t = 0.0
        self.traces: list[Trace] = []
        self.time_scale = time_scale
        self.failure: str | None = None
        self.counts = {"heading": 0, "position": 0, "pole_rolls": 0}
        self.rho: float | None = None  # the automatic law's step bound, carried across steps
        self.degree = MIN_DEGREE

    # -- goals of the two parts, from the measured state

    def psi_goal(self) -> float:
        return float(nearest_branch(self.image[2], self.state[2]))

    def xy_goal(self) -> NDArray[np.float64]:
        return pole_target_xy(self.goal, self.state[2], self.params)

    def error(self, part: str) -> float:
        if part == "heading":
            return abs(self.psi_goal() - self.state[2])
        g = self.xy_goal()
        return math.hypot(self.state[3] - g[0], self.state[4] - g[1])

    def at_pole(self, tolerance: float) -> bool:
        return math.hypot(self.state[0], self.state[1]) <= tolerance

    # -- playing

    def play(self, part: str, iteration: int, pieces: tuple) -> Playback:
        seg = Segment(part=part, iteration=iteration, t0=0.0, pieces=pieces)
        plan = Plan(self.params, tuple(map(float, self.state)), (seg,), self.options.timing)
        scale = self.time_scale
        if scale is None:  # each segment at the smallest uniform factor that fits
            choice = uniform_choice(plan, self.robot.time_limits())
            if not choice.fits:
                self.failure = f"{part} iteration {iteration}: {choice.message}"
            scale = choice.scale
        pb = play_plan(
            plan, self.robot, time_scale=scale, tail_time=ITERATION_TAIL,
            initial_state=self.physics, t0=self.t, data=self.data,
        )  # fmt: skip
        self.traces.append(pb.trace)
        self.physics = pb.final_physics_state
        self.t = float(pb.trace.t[-1])
        # Unwrap the measured angles next to the prediction.
        meas = np.asarray(pb.trace.state[-1], dtype=float).copy()
        pred = np.asarray(pb.trace.planned[-1])
        for j in (0, 2):
            meas[j] = nearest_branch(meas[j], pred[j])
        self.state = meas
        if pb.status is not Status.OK and self.failure is None:
            self.failure = f"{part} iteration {iteration}: {pb.message}"
        return pb

    def roll(self, kind: str, roll: GeodesicRoll, iteration: int = 0) -> None:
        self.play(kind, iteration, (_min_roll(roll, self.options.trivial_rate),))

    def roll_to_pole(self) -> None:
        roll = roll_to_south_pole(self.state, self.params, rate=self.options.trivial_rate)
        self.roll("pole_roll", roll, self.counts["pole_rolls"])
        self.counts["pole_rolls"] += 1

    def iterate(self, part: str) -> float | None:
        """One measured steering iteration of ``part``, planned on the planner's model, played
        in MuJoCo; returns the error the planner's model predicted (None when none was
        accepted)."""
        steering = self.options.steering(part)
        goal = self.psi_goal() if part == "heading" else self.xy_goal()
        it = steering_iteration(self.state.copy(), goal, part, self.params, steering,
                                rho=self.rho, degree=self.degree)  # fmt: skip
        if not it.accepted:
            self.failure = f"{part} iteration {self.counts[part]}: {it.message}"
            return None
        self.play(part, self.counts[part], it.pieces)
        self.rho, self.degree = it.next_rho, it.degree
        self.counts[part] += 1
        return it.error

    def steer(self, part: str, cap: int, pole_tolerance: float) -> tuple[Status, str] | None:
        """Iterate ``part`` until its error is within tol; the cap's status when it is hit.

        ``cap`` is the constant law's; the automatic law's budget is derived from its first step
        (:func:`~sphere_rotors.planning.steering.iteration_budget`), as in the open-loop planner.
        """
        steering = self.options.steering(part)
        self.rho = None
        err0 = self.error(part)
        tol = self.options.tol * (self.params.R if part == "position" else 1.0)  # radii
        while self.failure is None and self.error(part) >= tol:
            if self.counts[part] >= cap:
                return Status.MAX_ITERATIONS, f"{part}: iteration cap {cap} reached"
            if not self.at_pole(pole_tolerance):
                self.roll_to_pole()
                if self.failure is not None:
                    break
            predicted = self.iterate(part)
            if steering.eta_law == "auto" and self.counts[part] == 1 and predicted is not None:
                cap = 1 + iteration_budget(predicted, err0 - predicted, steering)
        return None

    def trace(self) -> Trace:
        parts: list[str] = []
        iters: list[int] = []
        seg: list[np.ndarray] = []
        piece: list[np.ndarray] = []
        arrays: dict[str, list[np.ndarray]] = {}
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
    robot: SimRobot,
    params: RobotParams | None = None,
    options: PlannerOptions | None = None,
    *,
    time_scale: float | None = None,
    max_iterations: int | None = None,
    pole_tolerance: float = POLE_TOLERANCE,
) -> ClosedLoopResult:
    """Steer the MuJoCo robot from ``start`` to ``goal`` re-planning every iteration.

    Parameters
    ----------
    start, goal : array_like, shape (5,)
    robot : SimRobot
        The plant.
    params : RobotParams, optional
        The planner's parameters (k may be deliberately wrong); default ``robot.planner_params``.
    options : PlannerOptions
        η, ΔT, tol, timing and trivial_rate as for the open-loop planner.
    time_scale : float, optional
        Real time per plan time of every played segment; None chooses one per segment.
    max_iterations : int, optional
        Iteration cap per part (default ``options.max_iterations``).
    """
    options = options or PlannerOptions()
    params = robot.planner_params if params is None else params
    xs, xg = check_state("start", start), check_state("goal", goal)
    cap = options.max_iterations if max_iterations is None else int(max_iterations)
    run = _Runner(robot, xs, xg, params, options, time_scale)
    status, message = Status.CONVERGED, Status.CONVERGED.message

    # 1. Roll to the south pole; 2. heading, then position, one measured iteration at a time.
    if not run.at_pole(pole_tolerance):
        run.roll("trivial_start", roll_to_south_pole(run.state, params, rate=options.trivial_rate))
    for part in ("heading", "position"):
        capped = run.steer(part, cap, pole_tolerance)
        if capped is not None:
            status, message = capped
        if capped is not None or run.failure is not None:
            break

    # 3. Roll to the goal's ϑ, ϕ.
    if run.failure is None and status is Status.CONVERGED:
        if not run.at_pole(pole_tolerance):
            run.roll_to_pole()
        roll = roll_from_south_pole(run.state, xg, params, rate=options.trivial_rate)
        if run.failure is None and abs(roll.angle) > 1e-12:
            run.roll("trivial_end", roll)
    if run.failure is not None:
        status, message = Status.FAILED, run.failure
    final = tuple(float(v) for v in run.state)
    errors = tuple(float(abs(e)) for e in wrapped_difference(final, xg))
    if (
        status is Status.CONVERGED
        and max(in_radii(errors, params.R)) > max(options.tol, 1e-12) * 10
    ):
        message = f"steered within tol; final roll left {max(errors):.3g}"
    return ClosedLoopResult(
        status=status, message=message, iterations=dict(run.counts), final_state=final,
        errors=errors, trace=run.trace(),
        time_scale=float("nan") if time_scale is None else float(time_scale),
    )  # fmt: skip
