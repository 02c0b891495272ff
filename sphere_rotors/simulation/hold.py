"""Holding the goal: after a converged closed loop, the robot keeps station for ``[feedback]
hold_time`` under the same faults, and the verdict covers the hold (issue 34).

The hold continues the loop's MuJoCo run where it ended (either loop: the stop-and-replan loop
of :mod:`~sphere_rotors.simulation.closed_loop` or the real-time one of
:mod:`~sphere_rotors.simulation.realtime`), with every run-time fault still acting (command noise
and lag, the estimate's noise and delay, pushes that fall in the hold, the floor patch) and the
plant's own (a centre-of-mass offset, a weak pair). Every ``control_period`` the controller reads
the estimate and sends ``u = u₀ + δq + σ``:

- ``u₀``: the rotor speeds the encoders read at the end of the loop (zero, or the speeds that
  store a push's or gravity's momentum: stopping them would hand it back to the shell);
- ``σ``: the servos' set-point error taken out, as the real-time controller does at rest
  (:func:`~sphere_rotors.control.windup.setpoint_hold`): the set-point (the
  integral of the commands, from the servo's own at the start) against the encoder angle plus
  the lead ``kv/kp · u₀`` the speeds need;
- ``δq`` (with ``[feedback] feedback``): a PI on the *rolling error* ``s = ½ (δp + R S η)``
  (η the world rotation vector of the pose error, δp the centre's, :func:`~sphere_rotors.
  planning.feedback.pose_error`, ``S η = (η_y, −η_x)``). At rest, (6) gives ``ṡ = G δq`` with
  ``G = R S (−c D N)`` (:func:`~sphere_rotors.planning.model.angular_velocity`, the nominal
  model): the tilt and the position roll together, and only that combination is controllable
  (``δp − R S η`` is the rolling's invariant; nothing linear moves the heading, and a yaw the
  shell keeps, its momentum about the vertical, drifts ψ through the hold: the loop before it
  measures the rate and ends ψ at the drift's centre, :mod:`~sphere_rotors.simulation.
  closed_loop`). A gravity
  torque ``m g d`` (:mod:`~sphere_rotors.planning.gravity`) accelerates the roll: ``ṡ`` grows
  like ``α t``, which a proportional feedback (the LQR's) meets only with an error growing like
  t (a 1.5e-4 R offset: 1.6e-3 after 2 s). The PI, ``δq = −G⁻¹ (k_p s + k_i ∫s)``, leaves a
  constant ``α / k_i`` and accelerates the rotors as long as their speed headroom lasts
  (``Jr q̇max / (m g |d_h|)``, :func:`~sphere_rotors.planning.gravity.hold_time`). δq is
  bounded by ``max_correction`` and ``correction_rate``, the command by the ctrlrange (the
  integral stops winding up at a bound).

The figures: the largest *true* error to the goal over the hold (the loop's goal-error norm:
per coordinate, ϑ and ψ modulo 2π) and the rotor speed headroom at its end, 1 − max |q̇| /
ctrlrange. The run's trace, playback, checks and gates are the loop's with the hold appended
(one segment, part ``hold``; ``planned`` the goal), so the report, ``report.json``,
``trace_closed_loop.npz`` and the recording show it (``play``'s video shows the open loop, as
for every closed-loop scenario). State order (ϑ, ϕ, ψ, x, y).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..control.windup import setpoint_hold
from ..planning.feedback import FeedbackOptions, pose_error, reference_poses
from ..planning.model import angular_velocity
from ..planning.orientation import contact_angles_from_quaternion, orientation_matrix
from ..planning.state import check_state, unwrap_angles, wrapped_difference
from .checks import check_run
from .commands import actuator_forces
from .loop_result import FeedbackResult
from .plant import PlantRun
from .playback import Playback, _judge, _read_warnings, join_playbacks
from .robot import SimRobot
from .settings import GateOptions
from .trace import Trace

#: The rotor speeds held are the encoders' mean over the loop's last this many seconds (its rest:
#: the servo's ripple averaged out).
SPEED_AVERAGE = 0.02
#: Natural frequency [rad/s] and damping of the hold's PI on the rolling error: k_p = 2 ζ ω,
#: k_i = ω². A 1.5e-4 R centre-of-mass offset (α ≈ 1.6e-3 m/s² at R = 1 m) leaves α/ω² ≈ 1e-4;
#: the estimate's delay (≤ 5 ms) and the servos (bandwidth ≈ 200 rad/s) are far faster.
HOLD_OMEGA, HOLD_ZETA = 4.0, 1.0
#: The part name of the hold's segment in the trace (the views colour it).
HOLD_PART = "hold"


def hold_goal(
    result: FeedbackResult,
    goal: ArrayLike,
    nominal: SimRobot,
    run: PlantRun,
    options: FeedbackOptions,
    *,
    gates: GateOptions | None = None,
) -> FeedbackResult:
    """``result`` with ``options.hold_time`` of station keeping at ``goal`` appended (see the
    module docstring); ``result`` itself when there is nothing to hold (no hold time, the loop
    did not converge, or its playback failed).

    Parameters
    ----------
    result : FeedbackResult
        The closed loop's result; ``run`` must be the MuJoCo run it ended on (not reset since).
    goal : array_like, shape (5,)
    nominal : SimRobot
        The controller's robot (the model of ``G``, ctrlrange, servo lead).
    run : PlantRun
        The plant and its faults, continued from where the loop ended.
    options : FeedbackOptions
        ``hold_time``, ``feedback`` (False: the servos alone hold the rotors), ``control_period``
        and the correction's bounds.
    gates : GateOptions, optional
        The bars the loop was judged with (``tolerance`` is the goal tolerance); the gates are
        judged again over the whole run, the hold included.
    """
    seconds = options.hold_time
    if seconds <= 0.0 or not result.converged or not result.playback.ok:
        return result
    xg = check_state("goal", goal)
    bars = GateOptions() if gates is None else gates
    tr = result.trace
    last = tr.state[-1]
    target = last + wrapped_difference(xg, last)  # the goal on the trace's branch of ϑ, ψ
    pb = _station(run, nominal, options, target, seconds,
                  tr.rotor_speed[-max(1, round(SPEED_AVERAGE / run.plant.dt)) :].mean(axis=0),
                  float(tr.t[-1]), result.playback.demand)  # fmt: skip
    joined = join_playbacks([result.playback, pb])
    checks = check_run(joined, run.plant, replace(bars, run_tolerance=options.tracking_tolerance,
                                                  force_gate=1.0))  # fmt: skip
    error = np.abs(wrapped_difference(pb.trace.state, xg)).max(axis=0)
    top = float(np.abs(pb.trace.rotor_speed[-1]).max())
    return replace(
        result, trace=joined.trace, playback=joined, checks=checks, gates=checks.gates,
        tracking_error=checks.gates.max_error, hold_time=float(pb.trace.t[-1] - tr.t[-1]),
        hold_error=tuple(map(float, error)) if pb.ok else (math.nan,) * 5,
        hold_headroom=1.0 - top / float(nominal.ctrl_limit) if pb.ok else math.nan,
        hold_message="" if pb.ok else f"playback {pb.status.value}: {pb.message}",
    )  # fmt: skip


def rolling_gain(target: NDArray[np.float64], nominal: SimRobot) -> NDArray[np.float64]:
    """``G`` (2, 2): the rate of the rolling error ``s`` per rotor pair speed at rest at
    ``target`` (the nominal model (6): ``ṡ = R (ω_y, −ω_x)``, ``ω`` linear in q̇)."""
    rot = orientation_matrix(target[0], target[1], target[2])
    w = angular_velocity(np.broadcast_to(rot, (2, 3, 3)), np.eye(2), nominal.planner_params)
    return nominal.planner_params.R * np.stack([w[:, 1], -w[:, 0]])  # columns: pair x, pair y


def _station(run: PlantRun, nominal: SimRobot, o: FeedbackOptions, target: NDArray[np.float64],
             seconds: float, speeds: NDArray[np.float64], t0: float,
             demand: dict) -> Playback:  # fmt: skip
    """Step MuJoCo for ``seconds`` keeping station at ``target`` (the module docstring)."""
    plant, model, data = run.plant, run.model, run.data
    dt = plant.dt
    n = max(1, round(seconds / dt))
    per = max(1, round(o.control_period / dt))
    h = per * dt
    ids = plant.actuator_ids
    adr = [int(model.actuator_actadr[a]) for a in ids]
    servo = model.na > 0 and min(adr) >= 0
    tau = float(nominal.servo_lead[0])  # kv/kp: the set-point lead per rad/s held
    setpoint = np.array([data.act[a] for a in adr]) if servo else np.zeros(2)
    ginv = np.linalg.pinv(rolling_gain(target, nominal))
    kp, ki = 2.0 * HOLD_ZETA * HOLD_OMEGA, HOLD_OMEGA**2
    ref_q = reference_poses(target[None])[0]
    radius = nominal.planner_params.R
    lim, cap, rate = nominal.ctrl_limit, o.max_correction, o.correction_rate * h
    integral, dq, u = np.zeros(2), np.zeros(2), speeds.copy()
    states = np.empty((n + 1, mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)))
    states[0] = run.physics_state()
    sent, applied = np.zeros((n, 2)), np.zeros((n, 2))
    pushed = np.zeros((n, 2)) if run.pushes else None
    xfrc = data.xfrc_applied[plant.shell_body]
    faulty = run.faults.runtime
    for w in data.warning:
        w.number = 0
    wall = time.perf_counter()
    for i in range(n):
        if i % per == 0:
            if o.feedback:
                quat, x, y = run.estimate()
                e = pose_error(quat, x, y, ref_q, target[3], target[4])
                s = 0.5 * np.array([e[3] + radius * e[1], e[4] - radius * e[0]])
                want = -ginv @ (kp * s + ki * (integral + s * h))
                step = np.clip(np.clip(want, -cap, cap), dq - rate, dq + rate)
                if np.array_equal(step, want):  # no integral wind-up at a bound
                    integral += s * h
                dq = step
            u = speeds + dq
            if servo:  # the set-point error, less the lead u needs, taken out
                u = u + setpoint_hold(setpoint, run.encoders(), tau * u)
            u = np.clip(u, -lim, lim)
        setpoint = setpoint + u * dt
        sent[i] = u
        v = run.command(u) if faulty else u
        if faulty:
            run.disturb()
            if pushed is not None:
                pushed[i] = xfrc[0], xfrc[1]
        data.ctrl[ids[0]], data.ctrl[ids[1]] = v[0], v[1]
        applied[i] = v
        mujoco.mj_step(model, data)
        run.physics_state(states[i + 1])
        run.observe()
        if not math.isfinite(data.qpos[plant.free_qpos]):
            states = states[: i + 2]
            break
    wall = time.perf_counter() - wall
    status, message, states = _judge(plant, states, _read_warnings(data))
    return _playback(plant, target, states, sent, applied, pushed, status, message, t0, wall,
                     demand)  # fmt: skip


def _playback(plant: SimRobot, target, states, sent, applied, pushed, status, message, t0,
              wall, demand) -> Playback:  # fmt: skip
    """The hold as a :class:`Playback`: one segment, part :data:`HOLD_PART`, the goal planned."""
    m = states.shape[0]
    nq, nv = plant.model.nq, plant.model.nv
    qpos, qvel = states[:, 1 : 1 + nq], states[:, 1 + nq : 1 + nq + nv]
    a = plant.free_qpos
    quat, pos = qpos[:, a + 3 : a + 7], qpos[:, a : a + 3]
    ang = unwrap_angles(contact_angles_from_quaternion(quat), reference=target)
    command = np.zeros((m, 2))
    command[: m - 1] = sent[: m - 1]
    trace = Trace(
        t=states[:, 0] - states[0, 0] + t0, state=np.concatenate([ang, pos[:, :2]], axis=1),
        planned=np.broadcast_to(target, (m, 5)).copy(), quat=quat.copy(), pos=pos.copy(),
        rotor_angle=qpos[:, plant.rotor_qpos].mean(axis=2),
        rotor_speed=qvel[:, plant.rotor_dof].mean(axis=2), command=command,
        segment=np.zeros(m, dtype=np.intp), piece=np.zeros(m, dtype=np.intp),
        segment_part=np.array([HOLD_PART], dtype=np.str_),
        segment_iteration=np.zeros(1, dtype=np.intp),
    )  # fmt: skip
    forces, force_demand = actuator_forces(plant, states, applied[: m - 1])
    return Playback(
        status=status, message=message, trace=trace, qpos=qpos, qvel=qvel, time_scale=math.nan,
        dt=plant.dt, actuator=plant.actuator, rest_height=plant.rest_height, demand=demand,
        final_physics_state=states[-1].copy(), wall_seconds=wall, actuator_force=forces,
        actuator_demand=force_demand,
        push_force=np.zeros((0, 2)) if pushed is None else pushed[: m - 1],
    )  # fmt: skip
