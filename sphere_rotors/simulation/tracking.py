"""A plan played in MuJoCo with the controller in the loop: feed-forward plus LQR feedback.

The open-loop playback (:func:`~sphere_rotors.simulation.playback.play_plan`) hands the whole command
sequence to ``mujoco.rollout``. Here MuJoCo is stepped from Python, one control step at a time,
so that the command can depend on what the plant did: every ``control_period`` the controller
reads the state estimate (:meth:`~sphere_rotors.simulation.plant.PlantRun.estimate`), forms the chart-free
error to the plan (:func:`~sphere_rotors.planning.feedback.pose_error`) and sets the rotor-speed correction
``δq = −K(t) e`` (:func:`~sphere_rotors.planning.feedback.tracking_gains`), bounded in size and rate and
kept within the ctrlrange. The servo feed-forward of :func:`~sphere_rotors.simulation.commands.shape_commands`
stays the plan's (computed once, with the nominal robot's k, c and servo gains); the correction is
added to it, so ``∫ctrl`` is the planned rotor path plus ``∫δq``. The run-time faults act on every
step. Without feedback and faults the result equals ``play_plan`` (tested). State order
(ϑ, ϕ, ψ, x, y).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np
from numpy.typing import NDArray

from ..control.windup import SetpointWindow
from ..planning.feedback import FeedbackOptions, pose_error, reference_poses, tracking_gains
from ..planning.orientation import matrix_from_quaternion, orientation_matrix
from ..planning.plan import Plan
from ..planning.status import Status
from ..planning.timing.options import TimingOptions
from .commands import (
    TAIL_TIME,
    PlanGrid,
    actuator_forces,
    servo_lead_ends,
    setpoints,
    shape_commands,
    with_setpoint,
)
from .plant import PlantRun
from .playback import (
    ROLLOUT_CHUNK,
    Playback,
    _judge,
    _range_violation,
    _read_warnings,
    trace_from_states,
)
from .robot import SimRobot

#: Time over which a change of the held momentum is ramped in [s].
MOMENTUM_RAMP = 0.2


@dataclass(frozen=True)
class Tracking:
    """One plan played with the controller in the loop.

    Attributes
    ----------
    playback : Playback
        The run, as the open-loop playback reports one (``trace.planned`` is the plan tracked,
        ``trace.command`` the plan's pair speeds plus the correction); the checks take it as is.
    correction : (nstep, 2)
        The feedback's rotor-speed correction δq per control step, with the momentum feedback's
        rotor speeds when ``live`` [rad/s] (zero without feedback).
    saturated : float
        Share of the feedback updates whose correction was clipped (size, rate or ctrlrange).
    estimate : tuple or None
        The state estimate (quaternion, x, y) averaged over the second half of the rest after
        the plan, sampled at the control rate (None without a rest).
    momentum : ndarray or None
        The momentum estimate (:meth:`~sphere_rotors.simulation.plant.PlantRun.momentum`) averaged the same
        way.
    lead : ndarray or None
        The servos' set-point lead at the end (2,), for the next stretch (``track_plan``'s
        ``lead``); None when none was handed in.
    """

    playback: Playback
    correction: NDArray[np.float64] = field(repr=False)
    saturated: float
    estimate: tuple[NDArray[np.float64], float, float] | None = None
    momentum: NDArray[np.float64] | None = None
    lead: NDArray[np.float64] | None = None


@dataclass
class LiveMomentum:
    """The stop loop's momentum feedback, carried from stretch to stretch (mutable, as a
    filter's state is).

    The driftless model (6) holds only while the momentum about the contact point is zero; a
    centre-of-mass offset's torque ``m g e3 × r`` (or a push) leaves ``L ≠ 0``, and with it (7)
    gives ``ω = I_P⁻¹ (L − Jr h)`` instead of ``−I_P⁻¹ Jr h``. Rotor speeds ``(n1·L, n2·L) / Jr``
    added to the plan's put that momentum back into the rotors, so that the shell moves as
    planned; the part along n3 cannot be held (its heading drift the loop measures,
    :mod:`~sphere_rotors.simulation.closed_loop`). ``L`` is the controller's measurement
    (:meth:`~sphere_rotors.simulation.plant.PlantRun.momentum`: gyro and encoders over the same
    interval, the nominal inertias), low-passed by ``gain`` per update; the rotor term moves at
    most ``correction_rate``.

    Attributes
    ----------
    gain : float
        Share of ``L̂ − L`` taken per feedback update (``[feedback] momentum_gain``).
    momentum : ndarray, shape (3,)
        The momentum the rotors hold, world axes [kg m²/s].
    speeds : ndarray, shape (2,)
        The rotor pair speeds added now [rad/s].
    """

    gain: float
    momentum: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    speeds: NDArray[np.float64] = field(default_factory=lambda: np.zeros(2))


def track_plan(
    plan: Plan,
    nominal: SimRobot,
    run: PlantRun,
    options: FeedbackOptions,
    *,
    feedback: bool = True,
    tail_time: float = TAIL_TIME,
    time_scale: float = 1.0,
    momentum: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
    lead: NDArray[np.float64] | None = None,
    t0: float | None = None,
    progress: Callable[[int, int], None] | None = None,
    live: LiveMomentum | None = None,
) -> Tracking:
    """Play ``plan`` at ``time_scale`` (real time per plan time; 1 for a time plan) on ``run``'s
    plant from its current state, with LQR feedback when ``feedback``.

    Parameters
    ----------
    plan : Plan
        What to track; any plan (its ``sample`` gives the states and rotor speeds).
    nominal : SimRobot
        The controller's robot: its servo lead and k, c shape the feed-forward, its ctrlrange
        bounds the command. The plant (``run.plant``) may differ (faults).
    run : PlantRun
        The MuJoCo run, continued from its current state.
    options : FeedbackOptions
        Gains' weights, control period and the correction's bounds.
    feedback : bool
        False plays the feed-forward alone (the open loop, with the same faults).
    tail_time : float
        Rest after the plan (the plan's final state held) [s].
    momentum : (L_from, L_to), optional
        Angular momentum about the contact point the rotors are to hold (world axes, from a
        push: :meth:`~sphere_rotors.simulation.plant.PlantRun.momentum`), ramped from ``L_from`` to
        ``L_to`` over :data:`MOMENTUM_RAMP`: the rotor speeds ``(n1·L, n2·L)/Jr`` along the plan
        are added to its own, so that the shell moves as planned (6) with the rest of the
        momentum in the rotors.
    lead : ndarray, optional
        The set-point lead (2,) the servos carry from the previous stretch (its
        ``Tracking.lead``). Given, only the difference to this plan's first lead is pre-loaded
        and the lead at the end is kept (handed on) instead of removed: with a held momentum the
        rotors spin at rest, and removing their lead ``τ1 u`` in one step is a force step
        ``kv u`` (robustness cases on floors μ < 0.8 after a 0.2-0.5 N s push: the actuator at
        its forcerange for a step at every stretch end, a friction demand 0.72 > 0.9 μ, slip).
    t0 : float, optional
        Time of the first trace sample; default MuJoCo's clock.
    live : LiveMomentum, optional
        With feedback: the measured momentum held by the rotors at every update instead of
        ``momentum``'s rest-to-rest hold (updated in place).

    Returns
    -------
    Tracking
        Never raises for a bad run: a command beyond the ctrlrange is refused before the run
        (status ``command_range``), an instability is the status ``unstable``.
    """
    plant, model, data = run.plant, run.model, run.data
    dt = plant.dt
    initial = run.physics_state()
    grid = PlanGrid.of(plan, dt, time_scale, tail_time=tail_time, start_time=initial[0])
    commands = grid.commands()
    live = live if feedback else None
    if live is not None:
        momentum = None  # the live hold replaces the rest-to-rest one
    m0, m1 = (float(live.speeds[0]), float(live.speeds[1])) if live is not None else (0.0, 0.0)
    jr = float(nominal.physical.Jr)
    if momentum is not None and commands.size:
        commands = commands + _holding(grid, nominal, momentum)
    rates = grid.shell_rates(nominal) if commands.size else None
    ctrl = (shape_commands(nominal, commands, rates, preload=True, keep_end=lead is not None)
            if commands.size else commands)  # fmt: skip
    lead_out = lead
    n = grid.nstep
    status, message = Status.OK, Status.OK.message
    violation = _range_violation(nominal, ctrl, time_scale)
    if violation is not None:
        status, message, n = Status.COMMAND_RANGE, violation, 0
    elif commands.size:
        # As play_plan does: the servo set-point starts with the feed-forward lead, so the
        # first step applies the planned torque instead of building it up (a start-up transient
        # that overshot the force margin).
        pre, end = servo_lead_ends(nominal, commands, rates)
        if lead is not None:  # the servos already carry it; the next stretch gets this end
            pre, lead_out = pre - lead, end
        initial = with_setpoint(nominal, initial, pre)
        run.set_physics_state(initial)
    states = np.empty((n + 1, initial.size))
    states[0] = initial
    sent = np.zeros((n, 2))
    applied = np.zeros((n, 2))  # the controls MuJoCo received (for the actuator forces)
    pushed = np.zeros((n, 2)) if run.pushes else None  # the push's force (friction demand)
    xfrc = data.xfrc_applied[plant.shell_body]
    per = max(1, round(options.control_period / dt))
    gains = None
    if feedback and n:
        gains = tracking_gains(plan, options, n * dt, time_scale).K.reshape(-1, 14).tolist()
    ref_state = grid.sample.state[0 : 2 * n + 1 : 2]
    ref_q = reference_poses(ref_state).tolist() if gains is not None else []
    ref_xy = ref_state[:, 3:5].tolist()
    ffl = ctrl.tolist()
    lim, cap = nominal.ctrl_limit, options.max_correction
    h = per * dt
    rate = options.correction_rate * h
    ids = plant.actuator_ids
    faulty = run.faults.runtime
    d0 = d1 = 0.0
    clipped = updates = 0
    # With feedback (a controller that reads the encoders) the set-points are kept out of a
    # windup (control/windup.py), as the controller knows them: what it pre-loaded, plus its
    # commands. The open loop plays the feed-forward alone.
    window = SetpointWindow.of_servo(nominal.servo_lead, nominal.force_limit,
                                     nominal.physical.Jr) if model.na and feedback else None  # fmt: skip
    s0, s1 = setpoints(nominal, initial) if window is not None else (0.0, 0.0)
    average_from = grid.n_plan + (n - grid.n_plan) // 2 if n > grid.n_plan else n
    acc, count, held = np.zeros(6), 0, np.zeros(3)
    for w in data.warning:
        w.number = 0
    wall = time.perf_counter()
    for i in range(n):
        update = i % per == 0
        resting = i >= average_from
        if update and (gains is not None or live is not None or resting):
            # One estimate and one momentum reading per update (each draws the sensors' noise).
            quat, x, y = run.estimate()
            if live is not None or resting:
                measured = run.momentum(nominal)
            if resting:
                sign = 1.0 if count == 0 or float(np.dot(acc[:4], quat)) >= 0 else -1.0
                acc[:4] += sign * np.asarray(quat)
                acc[4:] += (x, y)
                held += measured
                count += 1
        if update and live is not None:
            rq = matrix_from_quaternion(quat)
            live.momentum += live.gain * (measured - live.momentum)
            m0 = _bounded(m0, float(rq[:, 0] @ live.momentum) / jr, math.inf, rate)
            m1 = _bounded(m1, float(rq[:, 1] @ live.momentum) / jr, math.inf, rate)
        if update and gains is not None:
            e = pose_error(quat, x, y, ref_q[i], *ref_xy[i])
            k = gains[min(i // per, len(gains) - 1)]
            e0, e1, e2, e3, e4 = e
            v0 = -(k[0] * e0 + k[1] * e1 + k[2] * e2 + k[3] * e3 + k[4] * e4 + k[5] * d0
                   + k[6] * d1)  # fmt: skip
            v1 = -(k[7] * e0 + k[8] * e1 + k[9] * e2 + k[10] * e3 + k[11] * e4 + k[12] * d0
                   + k[13] * d1)  # fmt: skip
            t0_, t1_ = d0 + v0 * h, d1 + v1 * h
            n0, n1 = _bounded(d0, t0_, cap, rate), _bounded(d1, t1_, cap, rate)
            updates += 1
            clipped += n0 != t0_ or n1 != t1_
            d0, d1 = n0, n1
        f = ffl[i]
        u0, u1 = f[0] + d0 + m0, f[1] + d1 + m1
        if abs(u0) > lim or abs(u1) > lim:  # the correction yields to the ctrlrange
            u0, u1 = max(-lim, min(lim, u0)), max(-lim, min(lim, u1))
            d0, d1 = u0 - f[0] - m0, u1 - f[1] - m1
            clipped += 1
        if window is not None:  # a pair that cannot follow would wind its set-point up
            length, speed = data.actuator_length, data.actuator_velocity
            c0 = window.command(u0, s0, float(length[ids[0]]), float(speed[ids[0]]), dt)
            c1 = window.command(u1, s1, float(length[ids[1]]), float(speed[ids[1]]), dt)
            if c0 != u0 or c1 != u1:
                u0, u1 = c0, c1
                d0, d1 = u0 - f[0] - m0, u1 - f[1] - m1
            s0, s1 = s0 + u0 * dt, s1 + u1 * dt
        sent[i, 0], sent[i, 1] = d0 + m0, d1 + m1
        if faulty:
            u0, u1 = run.command(np.array([u0, u1]))
            run.disturb()
            if pushed is not None:
                pushed[i, 0], pushed[i, 1] = xfrc[0], xfrc[1]
        data.ctrl[ids[0]], data.ctrl[ids[1]] = u0, u1
        applied[i, 0], applied[i, 1] = u0, u1
        mujoco.mj_step(model, data)
        run.physics_state(states[i + 1])
        run.observe()
        if progress is not None and (i + 1) % ROLLOUT_CHUNK == 0:
            progress(i + 1, n)
        if not math.isfinite(data.qpos[plant.free_qpos]):
            states = states[: i + 2]
            break
    wall = time.perf_counter() - wall
    if live is not None:
        live.speeds = np.array([m0, m1])
    if status is Status.OK:
        status, message, states = _judge(plant, states, _read_warnings(data))
    trace, qpos, qvel = trace_from_states(
        plant, plan, grid, states, commands[: max(0, states.shape[0] - 1)] + sent[: states.shape[0] - 1],
        t0=initial[0] if t0 is None else t0,
    )  # fmt: skip
    # The actuator forces as MuJoCo applied them, so that the force gate judges the closed
    # loop as it judges an open-loop playback (the feedback may ask more than the plan did).
    # A clamp is not a failed stretch here: the loop corrects what it costs, and the gate on
    # the whole run (against the nominal forcerange) reports it.
    forces, force_demand = actuator_forces(plant, states, applied[: states.shape[0] - 1])
    pb = Playback(
        status=status, message=message, trace=trace, qpos=qpos, qvel=qvel, time_scale=time_scale,
        dt=dt,
        actuator=plant.actuator, rest_height=plant.rest_height,
        demand=grid.demand(plan, nominal), final_physics_state=states[-1].copy(),
        wall_seconds=wall, actuator_force=forces, actuator_demand=force_demand,
        push_force=np.zeros((0, 2)) if pushed is None else pushed[: states.shape[0] - 1],
    )  # fmt: skip
    est = None
    if count:
        est = (acc[:4] / np.linalg.norm(acc[:4]), float(acc[4] / count), float(acc[5] / count))
    return Tracking(pb, sent[: states.shape[0] - 1], clipped / updates if updates else 0.0, est,
                    held / count if count else None, lead_out)  # fmt: skip


def _holding(
    grid: PlanGrid, nominal: SimRobot, momentum: tuple[NDArray[np.float64], NDArray[np.float64]]
) -> NDArray[np.float64]:
    """Rotor pair speeds (nstep, 2) that hold the momentum ``L`` (ramped from ``L_from`` to
    ``L_to``) along the planned orientation: ``(n1·L, n2·L) / Jr`` (the part along n3 cannot be
    held by rotors in the n1-n2 plane)."""
    start, end = (np.asarray(m, dtype=float) for m in momentum)
    s = grid.sample.state[1 : 2 * grid.nstep : 2]
    rot = orientation_matrix(s[:, 0], s[:, 1], s[:, 2])
    t = (np.arange(grid.nstep) + 0.5) * grid.dt
    ramp = np.clip(t / MOMENTUM_RAMP, 0.0, 1.0)[:, None]
    held = start + ramp * (end - start)
    return np.einsum("nji,nj->ni", rot[:, :, :2], held) / float(nominal.physical.Jr)


def _bounded(current: float, target: float, cap: float, rate: float) -> float:
    """``target`` clipped to ±cap and moved from ``current`` by at most ``rate``."""
    t = max(-cap, min(cap, target))
    return max(current - rate, min(current + rate, t))


def play_open_loop(
    plan: Plan,
    nominal: SimRobot,
    run: PlantRun,
    *,
    time_scale: float | None = None,
    timing: TimingOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Playback:
    """The open-loop playback of :func:`~sphere_rotors.simulation.playback.play_plan` (the same timing: the
    time-optimal one of ``nominal``'s limits, or the uniform ``time_scale``) on a faulted plant,
    stepped with the run-time faults; without faults the two are equal (tested)."""
    return _play_timed(plan, nominal, run, None, time_scale, timing, progress)


def play_tracked(
    plan: Plan,
    open_loop: Playback,
    nominal: SimRobot,
    run: PlantRun,
    options: FeedbackOptions,
    *,
    progress: Callable[[int, int], None] | None = None,
) -> Playback:
    """``plan`` as its open-loop playback ``open_loop`` played it (the same time plan or uniform
    time scale, not made again), with the LQR feedback of ``options``: the plan itself is tracked
    from its start (no re-planning, no rests). A long straight roll is neutrally unstable (a
    tilt δ of the rotors' momentum bends it by about ½ (k − 1) δ L²/R), so at 100 m a 1e-7
    mismatch of the open loop costs millimetres; the correction that takes it out is in
    ``Playback.correction`` (its gate: ``[simulation] correction_gate``). The limits the
    commands use are the open loop's (the same commands before the correction)."""
    tp = open_loop.time_plan
    timed, scale = (plan, open_loop.time_scale) if tp is None else (tp.plan, tp.time_scale)
    tracked = _play_timed(timed, nominal, run, options, scale, None, progress)
    return replace(tracked, limits=open_loop.limits, time_plan=tp)


def _play_timed(
    plan: Plan,
    nominal: SimRobot,
    run: PlantRun,
    options: FeedbackOptions | None,
    time_scale: float | None,
    timing: TimingOptions | None,
    progress: Callable[[int, int], None] | None,
) -> Playback:
    """The time plan of ``plan`` played on ``run`` from its start; feedback when ``options``."""
    tplan = None
    if time_scale is None:
        tplan = nominal.time_plan(plan, timing)
        plan, time_scale = tplan.plan, tplan.time_scale
    run.reset(plan.start)
    tracked = track_plan(plan, nominal, run, options or FeedbackOptions(),
                         feedback=options is not None and options.feedback,
                         time_scale=time_scale, t0=0.0,
                         progress=progress)  # fmt: skip
    pb = tracked.playback
    if options is not None:
        pb = replace(pb, correction=tracked.correction)
    if tplan is not None and not tplan.ok and pb.ok:
        pb = replace(
            pb, status=Status.INFEASIBLE, message=f"time plan {tplan.law}: {tplan.message}"
        )
    return replace(pb, time_plan=tplan)
