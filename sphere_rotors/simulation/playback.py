"""Open-loop playback of a plan in MuJoCo: rotor speed commands in, a :class:`Trace` out.

State order everywhere (ϑ, ϕ, ψ, x, y); quaternions in MuJoCo's order (w, x, y, z).

The reduced model is driftless, so a plan's path can be executed with any timing: only the speeds
and accelerations (friction and torque demand) change. The paper's timing (ΔT = 1 s at R = 1 m)
needs a friction coefficient of 5.9 (k = 2.5) and rotor speeds beyond the actuators' range, so by
default the playback executes the time-optimal timing of the planned path within the robot's
friction, ``ctrlrange`` and ``forcerange`` (:mod:`sphere_rotors.planning.timing`); a given
``time_scale`` is a uniform slow-down instead.

A playback samples the plan once, on the grid it needs
(:class:`~sphere_rotors.simulation.commands.PlanGrid`): the commands and the planned shell rates
at the control steps' midpoints, the trace's planned states at the steps; it shapes the commands
for the servos there too (:mod:`sphere_rotors.simulation.commands`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar

import mujoco
import numpy as np
from mujoco import rollout
from numpy.typing import NDArray

from ..planning.orientation import (
    contact_angles_from_quaternion,
    orientation_matrix,
    quaternion_from_matrix,
)
from ..planning.plan import Plan
from ..planning.results import Ended, Figure, figures_dict
from ..planning.state import unwrap_angles
from ..planning.status import Status
from ..planning.timing.demand import LimitUse
from ..planning.timing.options import TimingOptions
from ..planning.timing.time_plan import TimePlan
from .commands import (
    TAIL_TIME,
    PlanGrid,
    actuator_forces,
    servo_preload,
    shape_commands,
    with_setpoint,
)
from .robot import SimRobot
from .trace import Trace, concatenate

#: Steps per rollout call (progress granularity; chunking does not change the result).
ROLLOUT_CHUNK = 5000
#: Longest simulation a playback runs [steps] (33 min of simulated time at the shipped 0.5 ms):
#: the trace of a longer one would not fit in memory comfortably.
MAX_STEPS = 4_000_000
#: Blow-up bounds: shell speed [m/s per m of radius], angular speed [rad/s], height drift [R].
MAX_SHELL_SPEED = 100.0
MAX_ANGULAR_SPEED = 1.0e3
MAX_HEIGHT_DRIFT = 0.1

_FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS
_WARNINGS = ("mjWARN_BADQACC", "mjWARN_BADQPOS", "mjWARN_BADQVEL", "mjWARN_BADCTRL",
             "mjWARN_CONTACTFULL", "mjWARN_CNSTRFULL")  # fmt: skip


@dataclass(frozen=True)
class Playback(Ended):
    """One MuJoCo run of a plan.

    Attributes
    ----------
    status, message : Status, str
        How it ended (:class:`~sphere_rotors.planning.results.Ended`): ``Status.OK``,
        ``COMMAND_RANGE`` or ``UNSTABLE``; ``message`` names the cause of a failure (which
        command, which warning, which bound).
    trace : Trace
        Samples at every control step, including t = 0 (N = nstep + 1). ``command[i]`` is the
        control held over ``[t[i], t[i+1])`` (0 for the last sample). ``planned`` is the plan at
        plan time ``t / time_scale``.
    qpos, qvel : (N, nq), (N, nv)
        MuJoCo's full state at the same samples (for the checks).
    time_scale : float
        Real time / plan time.
    dt : float
        Control step (= the model's timestep) [s].
    actuator : str
        ``intvelocity`` or ``velocity``.
    rest_height : float
        Measured resting height of the centre [m].
    demand : dict
        What the (stretched) plan asks of the model: ``friction`` (required μ), ``speed`` [rad/s],
        ``force`` (tendon force estimate), with the limits ``ctrlrange``, ``forcerange``, ``mu``.
    final_physics_state : ndarray
        ``mjSTATE_FULLPHYSICS`` after the last step (to continue a closed loop).
    wall_seconds : float
        Time spent simulating (rollout only).
    time_plan : TimePlan or None
        The execution timing when ``time_scale`` was not given; ``trace.planned`` is then its
        (re-timed) plan.
    actuator_force : (N, 2)
        Force of the (x, y) rotor pair actuators at every sample [N m] (MuJoCo's actuator force
        at the state the step starts from: ``gain · act + bias``, clamped to ``forcerange``;
        0 at the last sample).
    actuator_demand : float
        Largest unclamped |force| / forcerange of the run: at 1 or above the actuator saturated
        (status ``saturated``).
    limits : tuple of LimitUse
        What the played commands ask of each limit of the robot, against the limit itself
        (:func:`~sphere_rotors.planning.timing.demand.limit_use`): the cause when a run fails.
    ctrl : (nstep, 2)
        The actuator controls sent at each step (the commands shaped by
        :func:`~sphere_rotors.simulation.commands.shape_commands`; empty when nothing was sent).
    push_force : (nstep, 2)
        The horizontal force a push applied to the shell at each step [N] (``xfrc_applied``;
        empty without pushes): the measured friction demand takes it out.
    correction : (nstep, 2) or None
        The LQR rotor-speed correction δq of a tracked run at each step [rad/s]
        (:func:`~sphere_rotors.simulation.tracking.play_tracked`); None for an open-loop run.
    """

    trace: Trace = field(repr=False)
    qpos: NDArray[np.float64] = field(repr=False)
    qvel: NDArray[np.float64] = field(repr=False)
    time_scale: float
    dt: float
    actuator: str
    rest_height: float
    demand: dict = field(repr=False)
    final_physics_state: NDArray[np.float64] = field(repr=False)
    wall_seconds: float = 0.0
    time_plan: TimePlan | None = field(default=None, repr=False)
    actuator_force: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)),
                                                repr=False)  # fmt: skip
    actuator_demand: float = 0.0
    limits: tuple[LimitUse, ...] = field(default=(), repr=False)
    ctrl: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)), repr=False)
    push_force: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2)),
                                            repr=False)  # fmt: skip
    correction: NDArray[np.float64] | None = field(default=None, repr=False)

    @property
    def actuator_peak(self) -> float:
        """Largest |actuator force| / forcerange over the run (clamped, so at most 1)."""
        if not self.actuator_force.size or not math.isfinite(self.force_limit):
            return 0.0
        return float(np.abs(self.actuator_force).max() / self.force_limit)

    @property
    def force_limit(self) -> float:
        return float(self.demand.get("forcerange", math.inf))

    @property
    def ok(self) -> bool:
        return self.status is Status.OK

    @property
    def exceeded_limits(self) -> tuple[LimitUse, ...]:
        """The limits the played commands ask more of than the robot has."""
        return tuple(u for u in self.limits if u.exceeded)

    @property
    def final_state(self) -> tuple[float, ...]:
        return tuple(float(v) for v in self.trace.state[-1])

    @property
    def executed_duration(self) -> float:
        """Seconds simulated (the plan's motion and the zero-command tail)."""
        return (len(self.trace) - 1) * self.dt

    @property
    def steps(self) -> int:
        """Control steps simulated."""
        return len(self.trace) - 1

    @property
    def tracked(self) -> bool:
        """An LQR-tracked run (not the open loop)."""
        return self.correction is not None

    #: The playback's figures, for reports and validation rows.
    FIGURES: ClassVar[tuple[Figure, ...]] = (
        Figure("status", help="ok, command_range, unstable or saturated"),
        Figure("message", help="the cause of a failure"),
        Figure("time_scale", "1", "real time / plan time"),
        Figure("steps", "steps", "control steps simulated"),
        Figure("dt", "s", "control step"),
        Figure("actuator", help="intvelocity or velocity"),
        Figure("rest_height", "m", "measured resting height of the centre"),
        Figure("actuator_peak", "1", "largest |actuator force| / forcerange (clamped)"),
        Figure("actuator_demand", "1", "largest unclamped |force| / forcerange"),
        Figure("tracked", help="the run was tracked by LQR (the open loop drifted)"),
    )

    def summary(self) -> dict:
        """The playback's figures (:data:`FIGURES`), JSON-ready."""
        return figures_dict(self)


# ----------------------------------------------------------------------------------------------
# Initial state and the rollout


def initial_physics_state(
    robot: SimRobot, start: tuple[float, ...] | NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Full physics state at rest at ``start`` (ϑ, ϕ, ψ, x, y), rotors at zero, at the robot's
    resting height; also the warm-start accelerations of the resting contact."""
    model, a, z = robot.model, robot.free_qpos, robot.rest_height
    data = mujoco.MjData(model)
    s = np.asarray(start, dtype=float)
    quat = quaternion_from_matrix(orientation_matrix(s[0], s[1], s[2]))
    data.qpos[:] = model.qpos0
    data.qpos[a : a + 3] = [s[3], s[4], z]
    data.qpos[a + 3 : a + 7] = quat
    data.qvel[:] = 0.0
    data.act[:] = 0.0
    mujoco.mj_forward(model, data)
    # A few steps at rest converge the warm start of the contact solver.
    for _ in range(20):
        mujoco.mj_step(model, data)
    warm = data.qacc_warmstart.copy()
    data.qpos[a : a + 3] = [s[3], s[4], z]
    data.qpos[a + 3 : a + 7] = quat
    data.qpos[[i for i in range(model.nq) if i < a or i >= a + 7]] = 0.0
    data.qvel[:] = 0.0
    data.act[:] = 0.0
    data.time = 0.0
    mujoco.mj_forward(model, data)
    state = np.empty(mujoco.mj_stateSize(model, _FULL))
    mujoco.mj_getState(model, data, state, _FULL)
    return state, warm


def _read_warnings(data: mujoco.MjData) -> list[str]:
    out = []
    for name in _WARNINGS:
        w = data.warning[getattr(mujoco.mjtWarning, name)]
        if w.number > 0:
            out.append(f"MuJoCo warning {name[7:]} ({w.number}×, info {w.lastinfo})")
    return out


def simulate(
    robot: SimRobot,
    initial_state: NDArray[np.float64],
    commands: NDArray[np.float64],
    *,
    data: mujoco.MjData | None = None,
    initial_warmstart: NDArray[np.float64] | None = None,
    progress: Callable[[int], None] | None = None,
) -> tuple[NDArray[np.float64], list[str], float]:
    """Roll out the actuator ``commands`` (nstep, 2), the ``ctrl`` of the two rotor pairs, from
    ``initial_state`` (full physics); :func:`play_plan` shapes them with :func:`~sphere_rotors.simulation.commands.shape_commands`.
    The rollout runs in chunks of ``ROLLOUT_CHUNK`` steps, each continuing from the last state and
    solver warm start of the previous one (bit-identical to one rollout), calling
    ``progress(steps_done)`` after each.

    Returns the states (nstep + 1, nstate) including the initial one, MuJoCo's warnings, and the
    wall time.
    """
    model = robot.model
    data = mujoco.MjData(model) if data is None else data
    ids = robot.actuator_ids
    ctrl = np.zeros((commands.shape[0], model.nu))
    ctrl[:, ids[0]] = commands[:, 0]
    ctrl[:, ids[1]] = commands[:, 1]
    for w in data.warning:
        w.number = 0
    wall = time.perf_counter()
    chunks = [initial_state[None]]
    state, warm = initial_state, initial_warmstart
    for i in range(0, commands.shape[0], ROLLOUT_CHUNK):
        part, _ = rollout.rollout(
            model, data, state[None], ctrl[None, i : i + ROLLOUT_CHUNK], initial_warmstart=warm
        )
        chunks.append(part[0])
        state, warm = part[0, -1], data.qacc_warmstart.copy()
        if progress is not None:
            progress(i + part.shape[1])
        if not np.all(np.isfinite(state)):
            break  # unstable: the rest would only propagate NaN
    return np.concatenate(chunks), _read_warnings(data), time.perf_counter() - wall


def _stability(robot: SimRobot, states: NDArray[np.float64], dt: float) -> str | None:
    """Why the run is not trustworthy, or None."""
    nq, nv = robot.model.nq, robot.model.nv
    bad = ~np.all(np.isfinite(states), axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        return f"non-finite state at t = {i * dt:.4f} s (step {i})"
    tcol = states[:, 0]
    jumps = np.abs(np.diff(tcol) - dt) > 1e-6 * max(dt, 1e-9) + 1e-12
    if jumps.any():
        i = int(np.argmax(jumps)) + 1
        return f"MuJoCo reset the state (bad accelerations) at step {i}"
    a, v = robot.free_qpos, robot.free_dof
    qvel = states[:, 1 + nq : 1 + nq + nv]
    drift = np.abs(states[:, 1 + a + 2] - robot.rest_height)
    lin = np.linalg.norm(qvel[:, v : v + 3], axis=1)
    ang = np.abs(qvel).max(axis=1)
    checks = (
        (lin > MAX_SHELL_SPEED * robot.R, "shell speed", lin, "m/s"),
        (ang > MAX_ANGULAR_SPEED, "joint speed", ang, "rad/s"),
        (drift > MAX_HEIGHT_DRIFT * robot.R, "centre height drift", drift, "m"),
    )
    for mask, what, values, unit in checks:
        if mask.any():
            i = int(np.argmax(mask))
            return (
                f"{what} {values[i]:.3g} {unit} at t = {i * dt:.4f} s exceeds its bound (blow-up)"
            )
    return None


def trace_from_states(
    robot: SimRobot,
    plan: Plan,
    grid: PlanGrid,
    states: NDArray[np.float64],
    commands: NDArray[np.float64],
    *,
    t0: float = 0.0,
) -> tuple[Trace, NDArray[np.float64], NDArray[np.float64]]:
    """Build the :class:`Trace` (and qpos, qvel arrays) of a run from its full physics states."""
    nq, nv = robot.model.nq, robot.model.nv
    qpos = states[:, 1 : 1 + nq]
    qvel = states[:, 1 + nq : 1 + nq + nv]
    t = states[:, 0] - states[0, 0] + t0
    a = robot.free_qpos
    quat = qpos[:, a + 3 : a + 7]
    pos = qpos[:, a : a + 3]
    ang = unwrap_angles(contact_angles_from_quaternion(quat), reference=plan.start)
    n = t.shape[0]
    planned, segment, piece = grid.at_steps(n)
    command = np.zeros((n, 2))
    command[: commands.shape[0]] = commands[:n]
    trace = Trace(
        t=t, state=np.concatenate([ang, pos[:, :2]], axis=1), planned=planned,
        quat=quat.copy(), pos=pos.copy(),
        rotor_angle=qpos[:, robot.rotor_qpos].mean(axis=2),
        rotor_speed=qvel[:, robot.rotor_dof].mean(axis=2), command=command,
        segment=segment, piece=piece,
        segment_part=np.array([s.part for s in plan.segments], dtype=np.str_),
        segment_iteration=np.array([s.iteration for s in plan.segments], dtype=np.intp),
    )  # fmt: skip
    return trace, qpos, qvel


# ----------------------------------------------------------------------------------------------
# Playing a plan


def _range_violation(robot: SimRobot, ctrl: NDArray[np.float64], scale: float) -> str | None:
    """Why ``ctrl`` cannot be sent (beyond the ctrlrange, which MuJoCo would clip silently)."""
    if not ctrl.size or float(np.abs(ctrl).max()) <= robot.ctrl_limit * (1 + 1e-9):
        return None
    i, j = np.unravel_index(int(np.argmax(np.abs(ctrl))), ctrl.shape)
    return (
        f"rotor pair {'xy'[j]} command {ctrl[i, j]:.4g} rad/s at t = {(i + 0.5) * robot.dt:.4f} s"
        f" is beyond the actuator ctrlrange ±{robot.ctrl_limit:g} rad/s (time scale {scale:g})"
    )


def _judge(robot: SimRobot, states: NDArray[np.float64], warnings: list[str]) -> tuple:
    """Status, message and the trustworthy states of a completed rollout."""
    cause = _stability(robot, states, robot.dt)
    if cause is None and any(k in w for w in warnings for k in ("BADQACC", "BADQPOS", "BADQVEL")):
        cause = "; ".join(warnings)
    if cause is None:
        return Status.OK, Status.OK.message, states
    bad = ~np.all(np.isfinite(states), axis=1)
    if bad.any():
        states = states[: int(np.argmax(bad))]
    return Status.UNSTABLE, f"unstable simulation: {cause}", states


def play_plan(
    plan: Plan,
    robot: SimRobot,
    *,
    time_scale: float | None = None,
    tail_time: float = TAIL_TIME,
    initial_state: NDArray[np.float64] | None = None,
    t0: float = 0.0,
    data: mujoco.MjData | None = None,
    progress: Callable[[int, int], None] | None = None,
    feedforward: bool = True,
    timing: TimingOptions | None = None,
) -> Playback:
    """Play ``plan`` open loop in MuJoCo (``mujoco.rollout``), one command per control step.

    Parameters
    ----------
    plan : Plan
        The plan; its rotor speeds (for its own c) are the commands.
    robot : SimRobot
        The simulated robot (``intvelocity`` or ``velocity`` actuators).
    time_scale : float, optional
        Real time per plan time (a uniform slow-down); None times the plan with
        :func:`~sphere_rotors.planning.timing.time_plan` and ``timing``.
    tail_time : float
        Zero-command time after the plan [s].
    initial_state : ndarray, optional
        Full physics state to start from (continuing a run); by default the plan's start at rest
        on the floor at the robot's resting height.
    t0 : float
        Time of the first sample in the trace [s].
    progress : callable, optional
        ``progress(steps_done, steps_total)`` during the rollout.
    feedforward : bool
        Velocity and acceleration feed-forward through the servo set-point
        (:func:`~sphere_rotors.simulation.commands.shape_commands`, with the planned shell rates); ``trace.command`` stays the plan's
        pair speed either way.
    timing : TimingOptions, optional
        Time law and margins when ``time_scale`` is None (default: time-optimal). An infeasible
        time plan is the status ``infeasible`` naming the binding limit; the plan is then still
        played, at the largest uniform factor.

    Returns
    -------
    Playback
        Never raises for a bad run: commands beyond ``ctrlrange`` and instabilities are a status
        whose message names the cause (the trace then holds what was simulated, or the start).
    """
    if not isinstance(plan, Plan):
        raise TypeError(f"plan must be a Plan, got {type(plan).__name__}")
    tplan = None
    if time_scale is None:
        tplan = robot.time_plan(plan, timing)
        plan, time_scale = tplan.plan, tplan.time_scale
    scale = float(time_scale)
    if not math.isfinite(scale) or scale <= 0:
        raise ValueError(f"time_scale must be positive, got {time_scale!r}")
    steps = plan.duration * scale / robot.dt
    if steps > MAX_STEPS:
        raise ValueError(
            f"the playback would simulate {plan.duration * scale:.4g} s ({steps:.3g} steps: plan "
            f"duration {plan.duration:.4g} s × time scale {scale:g}), more than the limit of "
            f"{MAX_STEPS * robot.dt:g} s"
        )
    warm = None
    if initial_state is None:
        initial_state, warm = initial_physics_state(robot, plan.start)
    grid = PlanGrid.of(plan, robot.dt, scale, tail_time=tail_time, start_time=initial_state[0])
    commands = grid.commands()
    status, message = Status.OK, Status.OK.message
    if tplan is not None and not tplan.ok:  # the cause of what follows, named
        status, message = Status.INFEASIBLE, f"time plan {tplan.law}: {tplan.message}"
    if not np.all(np.isfinite(commands)):
        status, message = Status.UNSTABLE, "the plan's rotor speeds are not finite"
        commands = commands[:0]
    ctrl = commands
    if feedforward and commands.size:
        rates = grid.shell_rates(robot)
        ctrl = shape_commands(robot, commands, rates, preload=True)
        initial_state = with_setpoint(robot, initial_state, servo_preload(robot, commands, rates))
    violation = _range_violation(robot, ctrl, scale)
    if violation is not None:
        status, message = Status.COMMAND_RANGE, violation
        commands = ctrl = commands[:0]
    total = ctrl.shape[0]
    states, warnings, wall = simulate(
        robot, initial_state, ctrl, data=data, initial_warmstart=warm,
        progress=None if progress is None else (lambda done: progress(done, total)),
    )  # fmt: skip
    if status in (Status.OK, Status.INFEASIBLE):
        judged, why, states = _judge(robot, states, warnings)
        if status is Status.OK or judged is Status.UNSTABLE:
            status, message = judged, why
    elif warnings:
        message += "; " + "; ".join(warnings)
    forces, demand = actuator_forces(robot, states, ctrl)
    if status is Status.OK and demand >= 1.0:
        i, j = np.unravel_index(int(np.argmax(np.abs(forces))), forces.shape)
        status = Status.SATURATED
        message = (f"rotor pair {'xy'[j]} actuator saturated: asked for {demand:.3g} × forcerange "
                   f"±{robot.force_limit:.4g} N m (first at the clamp t = {i * robot.dt:.4f} s)")  # fmt: skip
    trace, qpos, qvel = trace_from_states(robot, plan, grid, states, commands, t0=t0)
    return Playback(
        status=status, message=message, trace=trace, qpos=qpos, qvel=qvel, time_scale=scale,
        dt=robot.dt, actuator=robot.actuator, rest_height=robot.rest_height,
        demand=grid.demand(plan, robot), final_physics_state=states[-1].copy(), wall_seconds=wall,
        time_plan=tplan, actuator_force=forces, actuator_demand=demand,
        limits=grid.limit_use(robot), ctrl=ctrl,
    )  # fmt: skip


def join_playbacks(playbacks: list[Playback]) -> Playback:
    """Consecutive playbacks of one MuJoCo run (each starting where the previous ended) as one;
    its status is the first that is not ``ok``."""
    first, last = playbacks[0], playbacks[-1]
    bad = next((p for p in playbacks if not p.ok), None)
    return Playback(
        status=first.status if bad is None else bad.status,
        message=first.message if bad is None else bad.message,
        trace=concatenate([p.trace for p in playbacks]),
        qpos=np.concatenate([p.qpos[(i > 0):] for i, p in enumerate(playbacks)]),
        qvel=np.concatenate([p.qvel[(i > 0):] for i, p in enumerate(playbacks)]),
        time_scale=math.nan, dt=first.dt, actuator=first.actuator, rest_height=first.rest_height,
        demand=first.demand, final_physics_state=last.final_physics_state,
        wall_seconds=sum(p.wall_seconds for p in playbacks),
        actuator_force=np.concatenate([p.actuator_force[(i > 0):] for i, p in enumerate(playbacks)]),
        actuator_demand=max(p.actuator_demand for p in playbacks),
        push_force=(np.concatenate([p.push_force if p.push_force.size
                                    else np.zeros((len(p.trace) - 1, 2)) for p in playbacks])
                    if any(p.push_force.size for p in playbacks) else np.zeros((0, 2))),
    )  # fmt: skip
