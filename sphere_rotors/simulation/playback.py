"""Open-loop playback of a plan in MuJoCo: rotor speed commands in, a :class:`Trace` out.

State order everywhere (ϑ, ϕ, ψ, x, y); quaternions in MuJoCo's order (w, x, y, z).

The reduced model is driftless, so a plan's path can be executed with any timing: only the speeds
and accelerations (friction and torque demand) change. The paper's timing (ΔT = 1 s at R = 1 m)
needs a friction coefficient of 5.9 (k = 2.5) and rotor speeds beyond the actuators' range, so by
default the playback executes the time-optimal timing of the planned path within the robot's
friction, ``ctrlrange`` and ``forcerange`` (:mod:`sphere_rotors.planning.timing`); a given
``time_scale`` is a uniform slow-down instead.

A playback samples the plan once, on the grid it needs (:class:`PlanGrid`): the commands and
the planned shell rates at the control steps' midpoints, the trace's planned states at the steps.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np
from mujoco import rollout
from numpy.typing import NDArray

from ..planning.model import angular_velocity
from ..planning.orientation import (
    contact_angles_from_quaternion,
    orientation_matrix,
    quaternion_from_matrix,
)
from ..planning.plan import Plan, PlanSample
from ..planning.state import unwrap_angles
from ..planning.status import Status
from ..planning.timing.demand import LimitUse, limit_use
from ..planning.timing.options import TimingOptions
from ..planning.timing.time_plan import TimePlan
from ..planning.timing.uniform import demand_of
from .robot import SimRobot
from .trace import Trace

#: Zero-command tail after the plan, so the servo lag dies out [s].
TAIL_TIME = 0.1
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
class Playback:
    """One MuJoCo run of a plan.

    Attributes
    ----------
    status, message : Status, str
        ``Status.OK``, ``COMMAND_RANGE`` or ``UNSTABLE``; ``message`` names the cause of a
        failure (which command, which warning, which bound).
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
        :func:`shape_commands`; empty when nothing was sent).
    push_force : (nstep, 2)
        The horizontal force a push applied to the shell at each step [N] (``xfrc_applied``;
        empty without pushes): the measured friction demand takes it out.
    correction : (nstep, 2) or None
        The LQR rotor-speed correction δq of a tracked run at each step [rad/s]
        (:func:`~sphere_rotors.simulation.tracking.play_tracked`); None for an open-loop run.
    """

    status: Status
    message: str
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

    def summary(self) -> dict:
        """The playback's figures for reports and validation rows (JSON-ready)."""
        return {
            "status": self.status.value, "message": self.message, "time_scale": self.time_scale,
            "steps": len(self.trace) - 1, "dt": self.dt, "actuator": self.actuator,
            "rest_height": self.rest_height, "actuator_peak": self.actuator_peak,
            "actuator_demand": self.actuator_demand, "tracked": self.correction is not None,
        }  # fmt: skip


# ----------------------------------------------------------------------------------------------
# The plan on the playback's grid


@dataclass(frozen=True)
class PlanGrid:
    """The plan sampled once on the grid of a playback.

    Row ``k`` of ``sample`` is the plan at plan time ``t / time_scale`` (clipped to the plan's
    duration), ``k = 0 … 2 nstep``: even rows are the control steps ``t_i`` as MuJoCo's clock
    counts them (``time += dt`` from the start time: the trace's ``t``), odd rows the midpoints
    ``(i + 1/2) dt``, where the commands are taken (so the integrated command matches ∫q̇ to
    second order).

    Attributes
    ----------
    time_scale : float
        Real time / plan time.
    dt : float
        Control step [s].
    n_plan : int
        Steps of the plan proper; ``nstep`` adds the zero-command tail.
    nstep : int
    sample : PlanSample
        The plan's states, inputs and rotor speeds (for its own c) on the grid, plan time units.
    """

    time_scale: float
    dt: float
    n_plan: int
    nstep: int
    sample: PlanSample = field(repr=False)

    @classmethod
    def of(
        cls,
        plan: Plan,
        dt: float,
        time_scale: float,
        *,
        tail_time: float = TAIL_TIME,
        start_time: float = 0.0,
    ) -> PlanGrid:
        """Sample ``plan`` for a playback from MuJoCo time ``start_time``."""
        n_plan = math.ceil(plan.duration * time_scale / dt - 1e-9)
        nstep = n_plan + round(tail_time / dt)
        t = np.empty(2 * nstep + 1)
        # The steps exactly as MuJoCo's clock reaches them (a running sum), relative to the start.
        t[0::2] = np.cumsum(np.r_[start_time, np.full(nstep, dt)]) - start_time
        t[1::2] = (np.arange(nstep) + 0.5) * dt
        return cls(time_scale, dt, n_plan, nstep, plan.sample(t / time_scale))

    def commands(self) -> NDArray[np.float64]:
        """Rotor pair speeds per control step, (nstep, 2): the plan's q̇ at the midpoints divided
        by the time scale, zero in the tail."""
        cmd = np.zeros((self.nstep, 2))
        cmd[: self.n_plan] = self.sample.rotor_speeds[1 : 2 * self.n_plan : 2] / self.time_scale
        return cmd

    def shell_rates(self, robot: SimRobot) -> NDArray[np.float64]:
        """The shell's angular velocity along its body x and y axes at the midpoints (reduced
        model with the *robot's own* k and c on the planned path), zero in the tail; (nstep, 2)."""
        out = np.zeros((self.nstep, 2))
        if self.n_plan <= 0:
            return out
        mid = slice(1, 2 * self.n_plan, 2)
        state = self.sample.state[mid]
        rot = orientation_matrix(state[:, 0], state[:, 1], state[:, 2])
        w = angular_velocity(rot, self.sample.rotor_speeds[mid], robot.params)
        out[: self.n_plan] = np.einsum("nji,nj->ni", rot, w)[:, :2] / self.time_scale
        return out

    def at_steps(self, n: int) -> tuple[NDArray[np.float64], NDArray[np.intp], NDArray[np.intp]]:
        """Planned state, segment and piece at the first ``n`` control steps."""
        rows = slice(0, 2 * n, 2)
        s = self.sample
        return s.state[rows], s.segment[rows].astype(np.intp), s.piece[rows].astype(np.intp)

    def limit_use(self, robot: SimRobot) -> tuple[LimitUse, ...]:
        """What the played commands ask of each of the robot's limits, at the step midpoints
        (:func:`~sphere_rotors.planning.timing.demand.limit_use`)."""
        if self.n_plan < 2:
            return ()
        mid = slice(1, 2 * self.n_plan, 2)
        s = self.sample
        t = (np.arange(self.n_plan, dtype=np.float64) + 0.5) * self.dt
        return limit_use(t, s.state[mid], s.rotor_speeds[mid] / self.time_scale,
                         robot.time_limits())  # fmt: skip

    def demand(self, plan: Plan, robot: SimRobot) -> dict:
        """What the played plan asks of the robot (see :func:`plan_demand`), from the grid."""
        if self.n_plan < 2:
            return demand_of(None, 1.0, plan, robot.time_limits(), 1.0)
        mid = slice(1, 2 * self.n_plan, 2)
        s = self.sample
        sub = PlanSample(s.t[mid], s.state[mid], s.inputs[mid], s.rotor_speeds[mid],
                         s.segment[mid], s.piece[mid])  # fmt: skip
        return demand_of(sub, self.dt / self.time_scale, plan, robot.time_limits(), self.time_scale)


# ----------------------------------------------------------------------------------------------
# Initial state, commands and the rollout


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


def _lead(
    robot: SimRobot,
    commands: NDArray[np.float64],
    shell_rates: NDArray[np.float64] | None,
    acceleration: bool,
) -> NDArray[np.float64]:
    """The set-point lead ``f = τ1 u + τ2 d/dt (u + ω_i)`` at the step starts t_n (nstep, 2).

    From the step midpoints' values: averages and central differences; at t_0 the speed is
    extrapolated and the derivative taken over the first step (the plan starts there, not at rest
    before it: its acceleration at t_0 is what the first step must already apply).
    """  # fmt: skip
    tau1, tau2 = robot.servo_lead
    zero = np.zeros((1, commands.shape[1]))
    u = np.vstack([zero, commands])  # u before the run is 0: it starts at rest
    lead = tau1 * 0.5 * (u[1:] + u[:-1])  # q̇ at the step starts t_n
    lead[0] = tau1 * (1.5 * commands[0] - 0.5 * commands[1])
    if acceleration:
        w = u if shell_rates is None else u + np.vstack([zero, shell_rates])
        rate = np.diff(w, axis=0) / robot.dt
        rate[0] = (w[2] - w[1]) / robot.dt
        lead = lead + tau2 * rate
    return lead


def shape_commands(
    robot: SimRobot,
    commands: NDArray[np.float64],
    shell_rates: NDArray[np.float64] | None = None,
    *,
    acceleration: bool = True,
    preload: bool = False,
    keep_end: bool = False,
) -> NDArray[np.float64]:
    """``ctrl`` that makes the ``intvelocity`` servos track the commanded rotor-angle path.

    A rotor pair obeys ``Jr (q̈ + ω̇_i) = F`` (``ω_i``: the shell's angular velocity along the
    pair axis) with the servo force ``F = kp (s − q) − kv q̇`` and the set-point ``s = ∫ctrl``.
    With ``ctrl = u`` the rotor angle lags ``∫u`` by about ``(kv u + Jr (u̇ + ω̇_i)) / kp``
    (0.23 rad at 50 rad/s). Feeding ``ctrl = u + ḟ`` with the lead
    ``f = τ1 u + τ2 d/dt (u + ω_i)``, ``τ1 = kv / kp``, ``τ2 = Jr / kp``, makes
    ``F = kp (∫u − q) + kv (u − q̇) + Jr (u̇ + ω̇_i)``: velocity and acceleration feed-forward
    within the one actuator, so its forcerange still bounds the whole pair torque. ``f`` is zero
    after the last step; at the first it is zero too (``∫ctrl = ∫u`` over the run: the final
    rotor angles are unchanged), unless ``preload``: then the set-point must start at the lead
    ``f(t_0)`` (:func:`servo_preload`, which :func:`play_plan` adds to the servo state ``act``), so
    the first step already applies the planned torque instead of building it up over the first
    steps (a transient that overshot the force margin, 0.954 of forcerange at step 0 against the
    0.8 planned, and the friction demand to 0.58 μ). ``velocity`` actuators get ``u`` unchanged.

    Parameters
    ----------
    commands : (nstep, 2)
        Pair speeds ``u`` held over each step (the plan's q̇ at the step midpoints).
    shell_rates : (nstep, 2), optional
        ``ω_i`` (body frame, x and y) at the same midpoints; None leaves out ``ω̇_i``.
    acceleration : bool
        False keeps only the velocity term ``τ1 u``.
    preload : bool
        Keep the lead at the first step (the set-point is pre-loaded with it).
    keep_end : bool
        Keep the lead after the last step (:func:`servo_lead_ends`): the servos go on at the
        last speed. Removing a lead ``τ1 u`` in one step is a force step ``kv u``: a rotor pair
        holding a push's momentum at 0.4 rad/s saturates its actuator for that step.
    """
    tau1, tau2 = robot.servo_lead
    if commands.shape[0] < 2 or (tau1 == 0.0 and tau2 == 0.0):
        return commands
    lead = _lead(robot, commands, shell_rates, acceleration)
    if not preload:
        lead[0] = 0.0
    end = lead[-1:] if keep_end else np.zeros((1, commands.shape[1]))
    return commands + np.diff(np.vstack([lead, end]), axis=0) / robot.dt


def servo_preload(
    robot: SimRobot,
    commands: NDArray[np.float64],
    shell_rates: NDArray[np.float64] | None = None,
    *,
    acceleration: bool = True,
) -> NDArray[np.float64]:
    """The set-point lead ``f(t_0)`` (2,) the ``intvelocity`` servos start from with
    ``shape_commands(..., preload=True)``; zeros for ``velocity`` actuators."""
    return servo_lead_ends(robot, commands, shell_rates, acceleration=acceleration)[0]


def servo_lead_ends(
    robot: SimRobot,
    commands: NDArray[np.float64],
    shell_rates: NDArray[np.float64] | None = None,
    *,
    acceleration: bool = True,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The set-point lead (2,) at the first step (:func:`servo_preload`) and the one that
    ``shape_commands(..., keep_end=True)`` leaves in the servos after the last step; zeros for
    ``velocity`` actuators."""
    tau1, tau2 = robot.servo_lead
    if commands.shape[0] < 2 or (tau1 == 0.0 and tau2 == 0.0):
        return np.zeros(commands.shape[1]), np.zeros(commands.shape[1])
    lead = _lead(robot, commands, shell_rates, acceleration)
    return lead[0].copy(), lead[-1].copy()


def with_setpoint(robot: SimRobot, state: NDArray[np.float64], lead: NDArray[np.float64]):
    """The full physics ``state`` with ``lead`` added to the rotor servos' set-points ``act``."""
    model = robot.model
    out = np.array(state, dtype=float, copy=True)
    if model.na == 0 or not np.any(lead):
        return out
    offset = 1 + model.nq + model.nv  # mjSTATE_FULLPHYSICS: time, qpos, qvel, act, ...
    for pair, a in enumerate(robot.actuator_ids):
        adr = int(model.actuator_actadr[a])
        if adr >= 0:
            out[offset + adr] += lead[pair]
    return out


def actuator_forces(
    robot: SimRobot, states: NDArray[np.float64], ctrl: NDArray[np.float64]
) -> tuple[NDArray[np.float64], float]:
    """Force of the two rotor pair actuators at every state (N, 2), as MuJoCo computes it
    (``gain · (act or ctrl) + bias0 + bias1 · length + bias2 · velocity``, clamped to
    ``forcerange``), and the largest unclamped |force| / forcerange.

    The actuators drive the pair tendons, whose length and velocity are the pair's mean angle
    and speed (coefficients ½, ½). ``ctrl`` (N − 1, 2) is the control of each step (the state
    before the last one has it; the last state gets force 0). Cross-checked against
    ``data.actuator_force`` in the tests.
    """
    model = robot.model
    n = states.shape[0]
    out = np.zeros((n, 2))
    if n < 2:
        return out, 0.0
    nq, nv = model.nq, model.nv
    qpos, qvel = states[:-1, 1 : 1 + nq], states[:-1, 1 + nq : 1 + nq + nv]
    peak = 0.0
    for pair, a in enumerate(robot.actuator_ids):
        length = qpos[:, robot.rotor_qpos[pair]].mean(axis=1)
        speed = qvel[:, robot.rotor_dof[pair]].mean(axis=1)
        adr = int(model.actuator_actadr[a])
        drive = states[:-1, 1 + nq + nv + adr] if adr >= 0 else ctrl[: n - 1, pair]
        g, b = model.actuator_gainprm[a], model.actuator_biasprm[a]
        force = g[0] * drive + b[0] + b[1] * length + b[2] * speed
        if model.actuator_forcelimited[a]:
            lo, hi = model.actuator_forcerange[a]
            peak = max(peak, float(np.max(np.maximum(force / hi, force / lo))))
            force = np.clip(force, lo, hi)
        out[:-1, pair] = force
    return out, peak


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
    ``initial_state`` (full physics); :func:`play_plan` shapes them with :func:`shape_commands`.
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
        (:func:`shape_commands`, with the planned shell rates); ``trace.command`` stays the plan's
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
