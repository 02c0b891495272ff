"""The closed loop as a real-time controller: MuJoCo drives :class:`~sphere_rotors.control.
realtime.RealtimeController` at its control rate, and nothing waits for the planner.

The controller is planned once from rest at the start (the scenario's planner, timed as the open
loop is: :meth:`~sphere_rotors.simulation.robot.SimRobot.time_plan`), then MuJoCo is stepped
with the run-time faults, and every ``control_period`` the controller is handed the estimate
(:meth:`~sphere_rotors.simulation.plant.PlantRun.estimate`, read in contact angles next to the plan
it tracks) and the rotor encoders' speeds, and returns the rotor speed command held until the
next call. The controller re-plans inside that call, but its plans take effect one budget after
the measurement they were made from (the plant keeps moving under the current plan meanwhile),
so the simulated timing is the one a robot's computer would have: the compute time is charged
as latency, not paused for. Its CPU (``time.process_time`` of every call) is the controller's
cost; the real-time factor is that over the executed motion time.

The run ends when the controller says so (at the goal, or with a cause: see
:mod:`~sphere_rotors.control.realtime`), when MuJoCo goes unstable, or at ``time_cap``. It is
judged as the stop-and-replan loop's run is (:func:`~sphere_rotors.simulation.closed_loop.
steer_receding`): the checks and gates of the open loop, the tracking gate at
``tracking_tolerance``, the actuator force measured but not gated, the true state against the
goal tolerance. State order (ϑ, ϕ, ψ, x, y).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..control.controller import Measurement
from ..control.momentum import MomentumHold
from ..control.realtime import RealtimeController
from ..control.windup import SetpointWindow
from ..planning.feedback import FeedbackOptions
from ..planning.gravity_model import GravityModel
from ..planning.optimal.motion import MotionOptions
from ..planning.orientation import contact_angles_from_quaternion
from ..planning.params import RobotParams
from ..planning.planner import PlanResult
from ..planning.state import check_state, unwrap_angles, wrapped_difference
from ..planning.status import Status
from ..planning.timing.options import TimingOptions
from .checks import check_run
from .closed_loop import GOAL_SHARE, Planner, steer_receding
from .commands import PlanGrid, actuator_forces
from .loop_result import RealtimeResult
from .plant import PlantRun
from .playback import Playback, _judge, _read_warnings
from .robot import SimRobot
from .settings import GateOptions
from .trace import Trace

#: The run is cut at this many times the open-loop time plus :data:`TIME_EXTRA` [s].
TIME_FACTOR, TIME_EXTRA = 3.0, 10.0
#: The final approach's stall window (``steer_receding(stall=)``, twice ``stall_plans``'s default):
#: handed over at rest near the goal after a brake, its first step-capped corrections may move
#: away before they converge (robustness case 0: 0.003 → 0.14 → converged within 25
#: corrections). At the stop loop's 10, cases 0 and 2 of the real-time campaign, which pass at
#: 20, ended "no progress in 10 plans".
STALL_PLANS = 20
#: The final approach plans with the model fitted to the motion (``adapt_model``) when its k
#: or c is this far (relative) from the planner's: the stop-and-replan loop's step rules
#: steer errors within the robustness campaign's ± 15 % on the planner's model (case 0, 7 %
#: off: 14.6 s with the fitted model, 7.2 s without), but not k × 0.5 (27 s, 4.7 s with it).
REFIT = 0.2
#: Corrections from rest planned by ``correct`` (a known offset's gravity plans) before the
#: final approach is handed to the stop-and-replan loop.
MAX_LEGS = 3


def steer_realtime(
    start: ArrayLike,
    goal: ArrayLike,
    planner: Planner,
    nominal: SimRobot,
    run: PlantRun,
    options: FeedbackOptions | None = None,
    *,
    gates: GateOptions | None = None,
    planner_tol: float = 1e-3,
    timing: TimingOptions | None = None,
    time_scale: float | None = None,
    motion: MotionOptions | None = None,
    planner_with: Callable[[RobotParams], Planner] | None = None,
    first: PlanResult | None = None,
    gravity: GravityModel | None = None,
    correct: Callable[[NDArray[np.float64]], PlanResult | None] | None = None,
) -> RealtimeResult:
    """Steer the MuJoCo plant of ``run`` from ``start`` to ``goal`` with the real-time controller
    (the module docstring); the arguments are those of
    :func:`~sphere_rotors.simulation.closed_loop.steer_receding`, with ``motion`` the re-plans'
    minimum-time options (the scenario's ``[optimal]``), and ``planner_with(params)`` the
    scenario's planner on another model: the final approach plans with the model the
    controller fitted to the motion (``adapt_model``), if it fitted one. ``first``, when given,
    is the first plan instead of ``planner``'s (a known ``[robot] com_offset``: the gravity
    plan, :func:`~sphere_rotors.planning.optimal.gravity_plan.plan_with_gravity`, exact for the
    gravity model at its own timing, where the driftless planner's would miss), and ``gravity``
    the planner's gravity model: the controller then holds the measured momentum about the
    contact point to the plan's (:mod:`~sphere_rotors.control.momentum`). ``correct(estimate)``,
    when given, plans a correction from a rest off the goal (a known offset: the gravity plan
    from the estimate put on the rest set); up to :data:`MAX_LEGS` of them are tracked by a new
    controller before the final approach is handed to the stop-and-replan loop."""
    o = options or FeedbackOptions()
    bars = GateOptions() if gates is None else gates
    tolerance = bars.tolerance
    xs, xg = check_state("start", start), check_state("goal", goal)
    tol = min(planner_tol, o.correction_tol * tolerance)
    tim = timing or TimingOptions()
    limits = nominal.time_limits(tim)
    mo = replace(motion or MotionOptions(), tol=tol)
    run.reset(xs)
    began = time.process_time()
    exact = first is not None  # the gravity plan: exact at its own timing, within the limits
    first = planner(xs, xg, tol) if first is None else first
    tp = None if exact else nominal.time_plan(first.plan, tim, time_scale=time_scale)
    plan_cpu = time.process_time() - began
    if not first.plan.segments or (tp is not None and not tp.ok):
        why = (f"the first plan: {first.message}" if not first.plan.segments
               else f"the first plan's time plan: {tp.message}")  # fmt: skip
        return _empty(nominal, run, xs, xg, o, bars, why, plan_cpu)
    plan, scale = (first.plan, 1.0) if tp is None else (tp.plan, tp.time_scale)
    open_loop_time = plan.duration * scale

    def controller(plan_, scale_):
        return RealtimeController(plan_, scale_, xg, nominal.planner_params, limits, o, mo,
                              tolerance=tolerance, goal_share=GOAL_SHARE,
                              lead=float(nominal.servo_lead[0]),
                              ctrl_limit=float(nominal.ctrl_limit), handover=True,
                              windup=SetpointWindow.of_servo(nominal.servo_lead,
                                                             nominal.force_limit,
                                                             nominal.physical.Jr),
                              momentum=None if gravity is None else MomentumHold(
                                  gravity, o.control_period,
                                  o.correction_rate * o.control_period))  # fmt: skip

    ctrl = controller(plan, scale)
    legs, earlier, t_leg, leg_cpu = 0, 0, 0.0, 0.0
    plant, model, data = run.plant, run.model, run.data
    dt = plant.dt
    per = max(1, round(o.control_period / dt))
    cap = math.ceil((TIME_FACTOR * open_loop_time + TIME_EXTRA) / dt)
    state_size = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    states = np.empty((min(cap, 4096) + 1, state_size))
    states[0] = run.physics_state()
    planned = [ctrl.reference.copy()]
    segment = [0]
    sent: list[tuple[float, float]] = []
    pushed: list[tuple[float, float]] = []
    ids, rotor_dof = plant.actuator_ids, plant.rotor_dof
    xfrc = data.xfrc_applied[plant.shell_body]
    faulty = run.faults.runtime
    near = xs[:3]
    u = np.zeros(2)
    status, message = Status.CONVERGED, Status.CONVERGED.message
    for w in data.warning:
        w.number = 0
    wall = time.perf_counter()
    n = 0
    while True:
        if n % per == 0:
            quat, x, y = run.estimate()
            ang = contact_angles_from_quaternion(np.asarray(quat)[None], reference=near[None])[0]
            speeds = data.qvel[rotor_dof].mean(axis=1)
            lengths = data.actuator_length[list(ids)]  # the pair angles the servos integrate to
            meas = Measurement((*map(float, ang), x, y), (float(speeds[0]), float(speeds[1])),
                               tuple(map(float, quat)),
                               (float(lengths[0]), float(lengths[1])))  # fmt: skip
            u = ctrl.step(meas, n * dt - t_leg)
            near = ctrl.reference[:3]
            if (ctrl.finished and ctrl.handed_over and ctrl.failure is None
                    and correct is not None and legs < MAX_LEGS):  # fmt: skip
                began = time.process_time()
                nxt = correct(ctrl.estimate)
                leg_cpu += time.process_time() - began
                if nxt is not None and nxt.plan.segments:
                    legs, earlier, t_leg = legs + 1, earlier + ctrl.plans, n * dt
                    leg_cpu += ctrl.cpu_seconds
                    ctrl = controller(nxt.plan, 1.0)
                    u = ctrl.step(meas, 0.0)
                    near = ctrl.reference[:3]
            if ctrl.finished:
                break
        if n >= cap:
            status, message = Status.MAX_ITERATIONS, (
                f"not at the goal after {n * dt:.3g} s ({TIME_FACTOR:g} × the open-loop "
                f"{open_loop_time:.3g} s + {TIME_EXTRA:g} s)")  # fmt: skip
            break
        v = u
        if faulty:
            v = run.command(u)
            run.disturb()
            pushed.append((float(xfrc[0]), float(xfrc[1])))
        data.ctrl[ids[0]], data.ctrl[ids[1]] = v[0], v[1]
        sent.append((float(v[0]), float(v[1])))
        mujoco.mj_step(model, data)
        n += 1
        if n + 1 > states.shape[0]:
            states = np.concatenate([states, np.empty_like(states)])
        run.physics_state(states[n])
        run.observe()
        planned.append(ctrl.reference.copy())
        segment.append(earlier + ctrl.plans - 1)
        if not math.isfinite(data.qpos[plant.free_qpos]):
            break
    wall = time.perf_counter() - wall
    states = states[: n + 1]
    pb_status, pb_message, states = _judge(plant, states, _read_warnings(data))
    if ctrl.failure is not None:
        status, message = Status.FAILED, ctrl.failure
    grid = PlanGrid.of(plan, dt, scale, tail_time=0.0)
    pb = _playback(plant, nominal, plan, grid, states, np.asarray(planned), np.asarray(segment),
                   np.asarray(sent).reshape(-1, 2), pushed, pb_status, pb_message, wall,
                   earlier + ctrl.plans)  # fmt: skip
    if not pb.ok and status is not Status.FAILED:
        status, message = Status.FAILED, pb.message
    timed: dict[str, Any] = {"replans": tuple(ctrl.records), "plan_cpu": plan_cpu, "budget": o.budget,
             "open_loop_time": open_loop_time, "loop": "realtime",
             "fallback": ctrl.fallback}  # fmt: skip
    if ctrl.handed_over and status is Status.CONVERGED:
        # The final approach from rest: the stop-and-replan loop's, its planning CPU charged to
        # the controller (not as latency: the robot rests while it plans).
        est = ctrl.estimate if ctrl.estimate is not None else np.asarray(planned[-1])
        cpu = [0.0]

        approach_planner = planner
        fit, base = ctrl.params, ctrl.nominal_params
        if planner_with is not None and ctrl.fits and max(
                abs(fit.k / base.k - 1), abs(fit.c / base.c - 1)) > REFIT:  # fmt: skip
            approach_planner = planner_with(fit)

        # The model was fitted to the motion: no probe of ``initial_step``, the first step caps
        # are the whole way (they bind the steering plans within APPROACH; farther, the
        # minimum-time plans have none).
        off = float(np.abs(wrapped_difference(est, xg)).max())
        rest = steer_receding(est, xg, Charged(approach_planner, cpu), nominal, run, o,
                              gates=bars, planner_tol=planner_tol, timing=tim,
                              time_scale=time_scale, resume=pb, stall=STALL_PLANS,
                              first_step=max(o.initial_step, off))  # fmt: skip
        approach = rest.iterations["plans"]
        return RealtimeResult.of(rest, **timed, controller_cpu=leg_cpu + ctrl.cpu_seconds + cpu[0],
                       corrections=approach,
                       iterations={"plans": earlier + ctrl.plans + approach,
                                   "stretches": rest.iterations["stretches"],
                                   "replans": len(ctrl.records)})  # fmt: skip
    checks = check_run(pb, plant, replace(bars, run_tolerance=o.tracking_tolerance, force_gate=1.0))
    final = tuple(float(v) for v in pb.trace.state[-1])
    errors = tuple(float(abs(e)) for e in wrapped_difference(final, xg))
    est = ctrl.estimate if ctrl.estimate is not None else np.asarray(planned[-1])
    return RealtimeResult(
        status=status, message=message,
        iterations={"plans": earlier + ctrl.plans, "stretches": 0, "replans": len(ctrl.records)},
        final_state=final, errors=errors, estimate=tuple(map(float, est)),
        tracking_error=checks.gates.max_error, gates=checks.gates, checks=checks,
        tolerance=tolerance, stretches=(), trace=pb.trace, playback=pb,
        controller_cpu=leg_cpu + ctrl.cpu_seconds, corrections=ctrl.corrections + legs, **timed,
    )  # fmt: skip


class Charged:
    """``planner`` with its CPU (``time.process_time``) added to ``cpu[0]``, keeping what the
    stop loop reads of a :class:`~sphere_rotors.planning.methods.LoopPlanner`: ``receding``
    and ``steering``. The final approach is then the stop loop's own: minimum-time plans
    farther than ``APPROACH`` from the goal, steering plans within it. (A plain wrapper hid
    them, so the hand-over's approach aimed step-capped minimum-time plans from rest, each
    rolling a loop of about √δ and re-planned after 0.25 s of it: robustness case 7 swung from
    7e-4 off the goal to 8e-2 and back six times, 33 plans.)"""

    def __init__(self, planner: Planner, cpu: list[float]) -> None:
        self.planner, self.cpu = planner, cpu
        self.receding = bool(getattr(planner, "receding", False))
        inner = getattr(planner, "steering", None)
        self.steering = None if inner is None else Charged(inner, cpu)

    def __call__(self, x, target, tol: float):
        began = time.process_time()
        try:
            return self.planner(x, target, tol)
        finally:
            self.cpu[0] += time.process_time() - began


def _playback(plant: SimRobot, nominal: SimRobot, plan, grid: PlanGrid, states, planned,
              segment, sent, pushed, status, message, wall, plans: int) -> Playback:  # fmt: skip
    """The run as a :class:`Playback` (what the checks read): ``planned`` is the plan tracked at
    each sample, ``segment`` the index of that plan (0 the first, then the re-plans taken)."""
    n = states.shape[0]
    nq, nv = plant.model.nq, plant.model.nv
    qpos, qvel = states[:, 1 : 1 + nq], states[:, 1 + nq : 1 + nq + nv]
    a = plant.free_qpos
    quat, pos = qpos[:, a + 3 : a + 7], qpos[:, a : a + 3]
    ang = unwrap_angles(contact_angles_from_quaternion(quat), reference=plan.start)
    command = np.zeros((n, 2))
    command[: n - 1] = sent[: n - 1]
    trace = Trace(
        t=states[:, 0] - states[0, 0], state=np.concatenate([ang, pos[:, :2]], axis=1),
        planned=planned[:n], quat=quat.copy(), pos=pos.copy(),
        rotor_angle=qpos[:, plant.rotor_qpos].mean(axis=2),
        rotor_speed=qvel[:, plant.rotor_dof].mean(axis=2), command=command,
        segment=segment[:n].astype(np.intp), piece=np.zeros(n, dtype=np.intp),
        segment_part=np.array(["optimal"] * plans, dtype=np.str_),
        segment_iteration=np.arange(plans, dtype=np.intp),
    )  # fmt: skip
    forces, demand = actuator_forces(plant, states, command[: n - 1])
    push = np.asarray(pushed[: n - 1]).reshape(-1, 2) if pushed and any(
        f != (0.0, 0.0) for f in pushed) else np.zeros((0, 2))  # fmt: skip
    return Playback(
        status=status, message=message, trace=trace, qpos=qpos, qvel=qvel,
        time_scale=math.nan, dt=plant.dt, actuator=plant.actuator,
        rest_height=plant.rest_height, demand=grid.demand(plan, nominal),
        final_physics_state=states[-1].copy(), wall_seconds=wall, actuator_force=forces,
        actuator_demand=demand, push_force=push,
    )  # fmt: skip


def _empty(nominal, run, xs, xg, o, bars, why, plan_cpu) -> RealtimeResult:
    """A failed run with nothing executed (the first plan could not be made): the start held."""
    from .closed_loop import _Loop, _result

    loop = _Loop(nominal, run, o, TimingOptions(), None)
    res = _result(loop, xs, xg, xs, Status.FAILED, why, 0, [], bars)
    return RealtimeResult.of(res, plan_cpu=plan_cpu, budget=o.budget)
