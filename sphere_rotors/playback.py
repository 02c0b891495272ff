"""Open-loop playback of a plan in MuJoCo: rotor speed commands in, a :class:`Trace` out.

State order everywhere (ϑ, ϕ, ψ, x, y); quaternions in MuJoCo's order (w, x, y, z).

The reduced model is driftless, so a plan played ``time_scale`` times slower (rotor speeds divided
by it) follows exactly the same path; only the accelerations (friction and torque demand, which
scale with ``1 / time_scale²``) and the speeds change. The paper's timing (ΔT = 1 s at R = 1 m)
needs a friction coefficient of 4-6 and rotor speeds at the actuators' limit, so by default the
playback stretches time until the plan fits the model's friction, ``ctrlrange`` and
``forcerange`` with a margin (see :func:`choose_time_scale`).
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np
from mujoco import rollout
from numpy.typing import NDArray

from .mjcf import (
    ROTOR_BODIES,
    SHELL_GEOM,
    actuator_ids,
    params_from_model,
    shell_dof_adr,
    shell_qpos_adr,
)
from .model import angular_velocity
from .orientation import (
    contact_angles_from_quaternion,
    orientation_matrix,
    quaternion_from_matrix,
    unwrap_angles,
)
from .plan import Plan
from .trace import Trace

GRAVITY_FALLBACK = 9.81
#: Default margins of :func:`choose_time_scale`: fractions of the friction cone, ctrlrange and
#: forcerange the stretched plan may use.
FRICTION_MARGIN = 0.5
SPEED_MARGIN = 0.8
FORCE_MARGIN = 0.8
#: Candidate time scales (the smallest that fits is taken).
TIME_SCALES = (1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0)
#: Settling time at rest before the run, used to measure the resting height [s].
SETTLE_TIME = 0.3
#: Zero-command tail after the plan, so the servo lag dies out [s].
TAIL_TIME = 0.1
#: Steps per rollout call (progress granularity; chunking does not change the result).
ROLLOUT_CHUNK = 5000
#: Blow-up bounds: shell speed [m/s per m of radius], angular speed [rad/s], height drift [R].
MAX_SHELL_SPEED = 100.0
MAX_ANGULAR_SPEED = 1.0e3
MAX_HEIGHT_DRIFT = 0.1

_FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS
_WARNINGS = ("mjWARN_BADQACC", "mjWARN_BADQPOS", "mjWARN_BADQVEL", "mjWARN_BADCTRL",
             "mjWARN_CONTACTFULL", "mjWARN_CNSTRFULL")  # fmt: skip


class PlaybackStatus(enum.Enum):
    """Outcome of a playback."""

    OK = "ok"
    COMMAND_RANGE = "command_range"
    UNSTABLE = "unstable"

    @property
    def message(self) -> str:
        return _MESSAGES[self]


_MESSAGES = {
    PlaybackStatus.OK: "played to the end",
    PlaybackStatus.COMMAND_RANGE: "rotor speed commands beyond the actuators' ctrlrange",
    PlaybackStatus.UNSTABLE: "the simulation became unstable",
}


@dataclass(frozen=True)
class Playback:
    """One MuJoCo run of a plan.

    Attributes
    ----------
    status, message : PlaybackStatus, str
        ``message`` names the cause of a failure (which command, which warning, which bound).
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
        ``intvelocity`` or ``velocity`` (read from the model).
    rest_height : float
        Measured resting height of the centre [m].
    demand : dict
        What the (stretched) plan asks of the model: ``friction`` (required μ), ``speed`` [rad/s],
        ``force`` (tendon force estimate), with the limits ``ctrlrange``, ``forcerange``, ``mu``.
    final_physics_state : ndarray
        ``mjSTATE_FULLPHYSICS`` after the last step (to continue a closed loop).
    wall_seconds : float
        Time spent simulating (rollout only).
    """

    status: PlaybackStatus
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

    @property
    def ok(self) -> bool:
        return self.status is PlaybackStatus.OK

    @property
    def final_state(self) -> tuple[float, ...]:
        return tuple(float(v) for v in self.trace.state[-1])


# ----------------------------------------------------------------------------------------------
# Model helpers


def actuator_kind(model: mujoco.MjModel) -> str:
    """``intvelocity`` when the rotor actuators integrate the command (they have activation)."""
    a = actuator_ids(model)[0]
    return (
        "intvelocity" if model.actuator_dyntype[a] == mujoco.mjtDyn.mjDYN_INTEGRATOR else "velocity"
    )


def _pair_adr(model: mujoco.MjModel) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """qpos and dof addresses of the rotor joints, shape (2 pairs, 2 rotors)."""
    qa = [[int(model.joint(n).qposadr[0]) for n in names] for names in ROTOR_BODIES.values()]
    da = [[int(model.joint(n).dofadr[0]) for n in names] for names in ROTOR_BODIES.values()]
    return np.array(qa), np.array(da)


def _gravity(model: mujoco.MjModel) -> float:
    g = float(np.linalg.norm(model.opt.gravity))
    return g if g > 0 else GRAVITY_FALLBACK


def _friction(model: mujoco.MjModel) -> float:
    """Sliding friction of the shell-floor contact (the shell's geom has priority)."""
    return float(model.geom_friction[model.geom(SHELL_GEOM).id][0])


def _limits(model: mujoco.MjModel) -> tuple[float, float]:
    ids = actuator_ids(model)
    ctrl = min(
        float(min(-model.actuator_ctrlrange[a][0], model.actuator_ctrlrange[a][1]))
        if model.actuator_ctrllimited[a] else math.inf
        for a in ids
    )  # fmt: skip
    force = min(
        float(min(-model.actuator_forcerange[a][0], model.actuator_forcerange[a][1]))
        if model.actuator_forcelimited[a] else math.inf
        for a in ids
    )  # fmt: skip
    return ctrl, force


def rest_height(model: mujoco.MjModel, *, settle_time: float = SETTLE_TIME) -> float:
    """Resting height of the shell centre on the floor, measured by letting the model settle."""
    data = mujoco.MjData(model)
    a = shell_qpos_adr(model)
    radius = float(model.geom_size[model.geom(SHELL_GEOM).id][0])
    data.qpos[a + 2] = radius
    nsteps = max(1, round(settle_time / model.opt.timestep))
    for _ in range(nsteps):
        mujoco.mj_step(model, data)
    return float(data.qpos[a + 2])


def initial_physics_state(
    model: mujoco.MjModel,
    start: tuple[float, ...] | NDArray[np.float64],
    *,
    height: float | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Full physics state at rest at ``start`` (ϑ, ϕ, ψ, x, y), rotors at zero, at the measured
    resting height; also the warm-start accelerations of the resting contact."""
    z = rest_height(model) if height is None else height
    data = mujoco.MjData(model)
    a = shell_qpos_adr(model)
    s = np.asarray(start, dtype=float)
    data.qpos[:] = model.qpos0
    data.qpos[a : a + 3] = [s[3], s[4], z]
    data.qpos[a + 3 : a + 7] = quaternion_from_matrix(orientation_matrix(s[0], s[1], s[2]))
    data.qvel[:] = 0.0
    data.act[:] = 0.0
    mujoco.mj_forward(model, data)
    # A few steps at rest converge the warm start of the contact solver.
    for _ in range(20):
        mujoco.mj_step(model, data)
    warm = data.qacc_warmstart.copy()
    data.qpos[a : a + 3] = [s[3], s[4], z]
    data.qpos[a + 3 : a + 7] = quaternion_from_matrix(orientation_matrix(s[0], s[1], s[2]))
    data.qpos[[i for i in range(model.nq) if i < a or i >= a + 7]] = 0.0
    data.qvel[:] = 0.0
    data.act[:] = 0.0
    data.time = 0.0
    mujoco.mj_forward(model, data)
    state = np.empty(mujoco.mj_stateSize(model, _FULL))
    mujoco.mj_getState(model, data, state, _FULL)
    return state, warm, z


# ----------------------------------------------------------------------------------------------
# Commands


def plan_commands(
    plan: Plan, dt: float, time_scale: float, *, tail_time: float = TAIL_TIME
) -> tuple[int, NDArray[np.float64]]:
    """Rotor speed commands per control step: the plan's q̇ at the midpoint of each step (so the
    integrated command matches ∫q̇ to second order), divided by ``time_scale``.

    Returns the number of steps of the plan proper and the (nstep, 2) commands (tail included).
    """
    n_plan = math.ceil(plan.duration * time_scale / dt - 1e-9)
    n_tail = round(tail_time / dt)
    mid = (np.arange(n_plan) + 0.5) * dt / time_scale
    cmd = np.zeros((n_plan + n_tail, 2))
    if n_plan:
        cmd[:n_plan] = plan.sample(mid).rotor_speeds / time_scale
    return n_plan, cmd


def plan_demand(
    plan: Plan, model: mujoco.MjModel, time_scale: float = 1.0, *, step: float = 2e-3
) -> dict:
    """What the plan played at ``time_scale`` asks of the model.

    ``friction``: the largest ``R |ω̇_h| / g`` (the horizontal contact force over the weight);
    ``speed``: the largest |q̇| [rad/s]; ``force``: ``Jr (|q̈| + |ω̇|)`` [N m], an estimate of the
    tendon force. ω is the reduced model's with the plan's own parameters.
    """
    mp = params_from_model(model)
    ctrl, force = _limits(model)
    out = {"ctrlrange": ctrl, "forcerange": force, "mu": _friction(model)}
    if plan.duration <= 0:
        return out | {"friction": 0.0, "speed": 0.0, "force": 0.0}
    t = np.arange(0.0, plan.duration + step, step)
    s = plan.sample(t)
    rot = orientation_matrix(s.state[:, 0], s.state[:, 1], s.state[:, 2])
    w = angular_velocity(rot, s.rotor_speeds, plan.params)
    wd = np.gradient(w, step, axis=0)
    qd = np.gradient(s.rotor_speeds, step, axis=0)
    g = _gravity(model)
    s2 = time_scale * time_scale
    out["friction"] = float(mp.R * np.hypot(wd[:, 0], wd[:, 1]).max() / g / s2)
    out["speed"] = float(np.abs(s.rotor_speeds).max() / time_scale)
    out["force"] = float(mp.Jr * (np.abs(qd).max() + np.linalg.norm(wd, axis=1).max()) / s2)
    return out


def choose_time_scale(
    plan: Plan,
    model: mujoco.MjModel,
    *,
    friction_margin: float = FRICTION_MARGIN,
    speed_margin: float = SPEED_MARGIN,
    force_margin: float = FORCE_MARGIN,
    candidates: tuple[float, ...] = TIME_SCALES,
) -> float:
    """The smallest candidate time scale at which the plan needs at most ``friction_margin`` of the
    friction coefficient, ``speed_margin`` of the ctrlrange and ``force_margin`` of the
    forcerange (the largest candidate when none fits)."""
    d = plan_demand(plan, model, 1.0)
    for s in candidates:
        if (
            d["friction"] / s**2 <= friction_margin * d["mu"]
            and d["speed"] / s <= speed_margin * d["ctrlrange"]
            and d["force"] / s**2 <= force_margin * d["forcerange"]
        ):
            return float(s)
    return float(candidates[-1])


# ----------------------------------------------------------------------------------------------
# Running


def _read_warnings(data: mujoco.MjData) -> list[str]:
    out = []
    for name in _WARNINGS:
        w = data.warning[getattr(mujoco.mjtWarning, name)]
        if w.number > 0:
            out.append(f"MuJoCo warning {name[7:]} ({w.number}×, info {w.lastinfo})")
    return out


def servo_feedforward(model: mujoco.MjModel) -> tuple[float, float]:
    """Set-point lead ``(kv / kp, Jr / kp)`` [s, s²] of the ``intvelocity`` rotor servos, (0, 0)
    for ``velocity`` actuators (see :func:`shape_commands`)."""
    if actuator_kind(model) != "intvelocity":
        return 0.0, 0.0
    a = actuator_ids(model)[0]
    kp = float(model.actuator_gainprm[a][0])
    kv = -float(model.actuator_biasprm[a][2])
    if kp <= 0.0:
        return 0.0, 0.0
    return kv / kp, params_from_model(model).Jr / kp


def shape_commands(
    model: mujoco.MjModel,
    commands: NDArray[np.float64],
    shell_rates: NDArray[np.float64] | None = None,
    *,
    acceleration: bool = True,
) -> NDArray[np.float64]:
    """``ctrl`` that makes the ``intvelocity`` servos track the commanded rotor-angle path.

    A rotor pair obeys ``Jr (q̈ + ω̇_i) = F`` (``ω_i``: the shell's angular velocity along the
    pair axis) with the servo force ``F = kp (s − q) − kv q̇`` and the set-point ``s = ∫ctrl``.
    With ``ctrl = u`` the rotor angle lags ``∫u`` by about ``(kv u + Jr (u̇ + ω̇_i)) / kp``
    (0.23 rad at 50 rad/s). Feeding ``ctrl = u + ḟ`` with the lead
    ``f = τ1 u + τ2 d/dt (u + ω_i)``, ``τ1 = kv / kp``, ``τ2 = Jr / kp``, makes
    ``F = kp (∫u − q) + kv (u − q̇) + Jr (u̇ + ω̇_i)``: velocity and acceleration feed-forward
    within the one actuator, so its forcerange still bounds the whole pair torque. ``f`` is zero
    at the first and after the last step, so ``∫ctrl = ∫u`` over the run (the final rotor angles
    are unchanged).

    Parameters
    ----------
    commands : (nstep, 2)
        Pair speeds ``u`` held over each step (the plan's q̇ at the step midpoints).
    shell_rates : (nstep, 2), optional
        ``ω_i`` (body frame, x and y) at the same midpoints; None leaves out ``ω̇_i``.
    acceleration : bool
        False keeps only the velocity term ``τ1 u``.

    ``velocity`` actuators get ``u`` unchanged.
    """
    tau1, tau2 = servo_feedforward(model)
    if commands.shape[0] < 2 or (tau1 == 0.0 and tau2 == 0.0):
        return commands
    dt = float(model.opt.timestep)
    zero = np.zeros((1, commands.shape[1]))
    u = np.vstack([zero, commands])  # u before the run is 0: it starts at rest
    lead = tau1 * 0.5 * (u[1:] + u[:-1])  # q̇ at the step starts t_n
    if acceleration:
        w = u if shell_rates is None else u + np.vstack([zero, shell_rates])
        lead = lead + tau2 * np.diff(w, axis=0) / dt
    lead[0] = 0.0
    return commands + np.diff(np.vstack([lead, zero]), axis=0) / dt


def plan_shell_rates(
    plan: Plan, model: mujoco.MjModel, dt: float, time_scale: float, nstep: int
) -> NDArray[np.float64]:
    """The shell's angular velocity along its body x and y axes at the step midpoints (reduced
    model with the *model's* k and c on the planned path), zero after the plan; (nstep, 2)."""
    out = np.zeros((nstep, 2))
    n_plan = min(nstep, math.ceil(plan.duration * time_scale / dt - 1e-9))
    if n_plan <= 0:
        return out
    s = plan.sample((np.arange(n_plan) + 0.5) * dt / time_scale)
    rot = orientation_matrix(s.state[:, 0], s.state[:, 1], s.state[:, 2])
    w = angular_velocity(rot, s.rotor_speeds, params_from_model(model).to_robot_params())
    out[:n_plan] = np.einsum("nji,nj->ni", rot, w)[:, :2] / time_scale
    return out


def simulate(
    model: mujoco.MjModel,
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
    data = mujoco.MjData(model) if data is None else data
    ids = actuator_ids(model)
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


def _stability(
    model: mujoco.MjModel, states: NDArray[np.float64], height: float, dt: float
) -> str | None:
    """Why the run is not trustworthy, or None."""
    nq, nv = model.nq, model.nv
    bad = ~np.all(np.isfinite(states), axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        return f"non-finite state at t = {i * dt:.4f} s (step {i})"
    tcol = states[:, 0]
    jumps = np.abs(np.diff(tcol) - dt) > 1e-6 * max(dt, 1e-9) + 1e-12
    if jumps.any():
        i = int(np.argmax(jumps)) + 1
        return f"MuJoCo reset the state (bad accelerations) at step {i}"
    a, v = shell_qpos_adr(model), shell_dof_adr(model)
    radius = float(model.geom_size[model.geom(SHELL_GEOM).id][0])
    qvel = states[:, 1 + nq : 1 + nq + nv]
    z = states[:, 1 + a + 2]
    lin = np.linalg.norm(qvel[:, v : v + 3], axis=1)
    ang = np.abs(qvel).max(axis=1)
    checks = (
        (lin > MAX_SHELL_SPEED * radius, "shell speed", lin, "m/s"),
        (ang > MAX_ANGULAR_SPEED, "joint speed", ang, "rad/s"),
        (
            np.abs(z - height) > MAX_HEIGHT_DRIFT * radius,
            "centre height drift",
            np.abs(z - height),
            "m",
        ),
    )
    for mask, what, values, unit in checks:
        if mask.any():
            i = int(np.argmax(mask))
            return (
                f"{what} {values[i]:.3g} {unit} at t = {i * dt:.4f} s exceeds its bound (blow-up)"
            )
    return None


def _segment_tables(plan: Plan) -> tuple[NDArray[np.str_], NDArray[np.intp]]:
    parts = np.array([s.part for s in plan.segments], dtype=np.str_)
    iters = np.array([s.iteration for s in plan.segments], dtype=np.intp)
    return parts, iters


def trace_from_states(
    model: mujoco.MjModel,
    plan: Plan,
    states: NDArray[np.float64],
    commands: NDArray[np.float64],
    time_scale: float,
    *,
    t0: float = 0.0,
    reference: tuple[float, ...] | None = None,
) -> tuple[Trace, NDArray[np.float64], NDArray[np.float64]]:
    """Build the :class:`Trace` (and qpos, qvel arrays) of a run from its full physics states."""
    nq, nv = model.nq, model.nv
    qpos = states[:, 1 : 1 + nq]
    qvel = states[:, 1 + nq : 1 + nq + nv]
    t = states[:, 0] - states[0, 0] + t0
    a = shell_qpos_adr(model)
    quat = qpos[:, a + 3 : a + 7]
    pos = qpos[:, a : a + 3]
    ang = unwrap_angles(contact_angles_from_quaternion(quat))
    ref = np.asarray(plan.start if reference is None else reference, dtype=float)
    for j in (0, 2):
        ang[:, j] += 2.0 * math.pi * round((ref[j] - ang[0, j]) / (2.0 * math.pi))
    state = np.concatenate([ang, pos[:, :2]], axis=1)
    qa, da = _pair_adr(model)
    rotor_angle = qpos[:, qa].mean(axis=2)
    rotor_speed = qvel[:, da].mean(axis=2)
    sample = plan.sample((t - t0) / time_scale)
    command = np.zeros((t.shape[0], 2))
    command[: commands.shape[0]] = commands[: t.shape[0]]
    parts, iters = _segment_tables(plan)
    trace = Trace(
        t=t, state=state, planned=sample.state, quat=quat.copy(), pos=pos.copy(),
        rotor_angle=rotor_angle, rotor_speed=rotor_speed, command=command,
        segment=sample.segment.astype(np.intp), piece=sample.piece.astype(np.intp),
        segment_part=parts, segment_iteration=iters,
    )  # fmt: skip
    return trace, qpos, qvel


def play_plan(
    plan: Plan,
    model: mujoco.MjModel,
    *,
    time_scale: float | None = None,
    tail_time: float = TAIL_TIME,
    initial_state: NDArray[np.float64] | None = None,
    t0: float = 0.0,
    data: mujoco.MjData | None = None,
    progress: Callable[[int, int], None] | None = None,
    feedforward: bool = True,
) -> Playback:
    """Play ``plan`` open loop in MuJoCo (``mujoco.rollout``), one command per control step.

    Parameters
    ----------
    plan : Plan
        The plan; its rotor speeds (for its own c) are the commands.
    model : mujoco.MjModel
        A model from :mod:`sphere_rotors.mjcf` (``intvelocity`` or ``velocity`` actuators).
    time_scale : float, optional
        Real time per plan time; None chooses one with :func:`choose_time_scale`.
    tail_time : float
        Zero-command time after the plan [s].
    initial_state : ndarray, optional
        Full physics state to start from (continuing a run); by default the plan's start at rest
        on the floor at the measured resting height.
    t0 : float
        Time of the first sample in the trace [s].
    progress : callable, optional
        ``progress(steps_done, steps_total)`` during the rollout.
    feedforward : bool
        Velocity and acceleration feed-forward through the servo set-point
        (:func:`shape_commands`, with the planned shell rates); ``trace.command`` stays the plan's
        pair speed either way.

    Returns
    -------
    Playback
        Never raises for a bad run: commands beyond ``ctrlrange`` and instabilities are a status
        whose message names the cause (the trace then holds what was simulated, or the start).
    """
    if not isinstance(plan, Plan):
        raise TypeError(f"plan must be a Plan, got {type(plan).__name__}")
    dt = float(model.opt.timestep)
    scale = choose_time_scale(plan, model) if time_scale is None else float(time_scale)
    if not math.isfinite(scale) or scale <= 0:
        raise ValueError(f"time_scale must be positive, got {time_scale!r}")
    warm = None
    if initial_state is None:
        initial_state, warm, height = initial_physics_state(model, plan.start)
    else:
        height = float(initial_state[1 + shell_qpos_adr(model) + 2])
    _n_plan, commands = plan_commands(plan, dt, scale, tail_time=tail_time)
    demand = plan_demand(plan, model, scale)
    ctrl_limit, _ = _limits(model)
    status, message = PlaybackStatus.OK, PlaybackStatus.OK.message
    if not np.all(np.isfinite(commands)):
        status = PlaybackStatus.UNSTABLE
        message = "the plan's rotor speeds are not finite"
        commands = commands[:0]
    ctrl = commands
    if feedforward and commands.size:
        rates = plan_shell_rates(plan, model, dt, scale, commands.shape[0])
        ctrl = shape_commands(model, commands, rates)
    # The range applies to what the actuator receives (MuJoCo would clip it silently).
    peak = float(np.abs(ctrl).max()) if ctrl.size else 0.0
    if peak > ctrl_limit * (1 + 1e-9):
        i, j = np.unravel_index(int(np.argmax(np.abs(ctrl))), ctrl.shape)
        status = PlaybackStatus.COMMAND_RANGE
        message = (
            f"rotor pair {'xy'[j]} command {ctrl[i, j]:.4g} rad/s at t = {(i + 0.5) * dt:.4f} s"
            f" is beyond the actuator ctrlrange ±{ctrl_limit:g} rad/s (time scale {scale:g})"
        )
        commands = ctrl = commands[:0]
    total = ctrl.shape[0]
    states, warnings, wall = simulate(
        model, initial_state, ctrl, data=data, initial_warmstart=warm,
        progress=None if progress is None else (lambda done: progress(done, total)),
    )  # fmt: skip
    if status is PlaybackStatus.OK:
        cause = _stability(model, states, height, dt)
        if cause is None and any(
            "BADQACC" in w or "BADQPOS" in w or "BADQVEL" in w for w in warnings
        ):
            cause = "; ".join(warnings)
        if cause is not None:
            status, message = PlaybackStatus.UNSTABLE, f"unstable simulation: {cause}"
            good = ~np.all(np.isfinite(states), axis=1)
            if good.any():
                states = states[: int(np.argmax(good))]
    elif warnings:
        message += "; " + "; ".join(warnings)
    trace, qpos, qvel = trace_from_states(model, plan, states, commands, scale, t0=t0)
    return Playback(
        status=status, message=message, trace=trace, qpos=qpos, qvel=qvel, time_scale=scale,
        dt=dt, actuator=actuator_kind(model), rest_height=height, demand=demand,
        final_physics_state=states[-1].copy(), wall_seconds=wall,
    )  # fmt: skip
