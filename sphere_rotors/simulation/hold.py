"""Holding the goal: after a converged closed loop, the robot keeps station for ``[feedback]
hold_time`` under the same faults, and the verdict covers the hold (issue 34).

The hold continues the loop's MuJoCo run where it ended (either loop: the stop-and-replan loop
of :mod:`~sphere_rotors.simulation.closed_loop` or the real-time one of
:mod:`~sphere_rotors.simulation.realtime`), with every run-time fault still acting (command noise
and lag, the estimate's noise and delay, pushes that fall in the hold, the floor patch) and the
plant's own (a centre-of-mass offset, a weak pair). The controller keeps station the way the
stop-and-replan loop rests at the end of a stretch (:func:`~sphere_rotors.simulation.tracking.
track_plan` on the empty plan at the goal):

- the servos hold the rotors at the speeds the encoders read at the end of the loop (zero, or
  the speeds that store a push's momentum: stopping them would hand that momentum back to the
  shell), with the set-point lead those speeds need, taken from the servos' own set-point error
  (``act`` − ``actuator_length``), so the hold starts without a force step;
- with ``[feedback] feedback`` (the default), the LQR of :func:`~sphere_rotors.planning.
  feedback.tracking_gains` on the *estimate* corrects the rotor speeds towards the goal,
  bounded in size and rate as within a stretch. At rest the error dynamics are ``ė = B δq``
  (``A = 0`` in :func:`~sphere_rotors.planning.feedback.error_dynamics`): the tilt and the
  position roll together, so it holds the rolling combination a gravity torque ``m g d`` moves
  (:mod:`~sphere_rotors.planning.gravity`) by accelerating the rotors, for as long as their
  speed headroom lasts (``Jr q̇max / (m g |d_h|)``); nothing linear holds the heading.

The figures: the largest *true* error to the goal over the hold (the loop's goal-error norm:
per coordinate, ϑ and ψ modulo 2π) and the rotor speed headroom at its end, 1 − max |q̇| /
ctrlrange. The run's trace, playback, checks and gates are the loop's with the hold appended
(one segment, part ``hold``), so ``play``, the report, the recording and the video show it.
State order (ϑ, ϕ, ψ, x, y).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..planning.feedback import FeedbackOptions
from ..planning.orientation import orientation_matrix
from ..planning.plan import Plan
from ..planning.state import check_state, wrapped_difference
from .checks import check_run
from .closed_loop import join_playbacks
from .loop_result import FeedbackResult
from .plant import PlantRun
from .playback import Playback
from .robot import SimRobot
from .settings import GateOptions
from .tracking import track_plan

#: The rotor speeds held are the encoders' mean over the loop's last this many seconds (its rest:
#: the servo's ripple averaged out).
SPEED_AVERAGE = 0.02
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
        The controller's robot (ctrlrange, servo lead, k and c of the gains).
    run : PlantRun
        The plant and its faults, continued from where the loop ended.
    options : FeedbackOptions
        ``hold_time``, ``feedback`` and the gains' weights and bounds.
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
    dt = result.playback.dt
    speeds = tr.rotor_speed[-max(1, round(SPEED_AVERAGE / dt)) :].mean(axis=0)
    # track_plan holds a momentum L by the rotor speeds (n1·L, n2·L)/Jr along the plan: the L
    # that gives the speeds read.
    rot = orientation_matrix(target[0], target[1], target[2])
    held = float(nominal.physical.Jr) * (rot[:, :2] @ speeds)
    plan = Plan(nominal.planner_params, tuple(map(float, target)), ())
    hold = track_plan(plan, nominal, run, options, feedback=options.feedback,
                      tail_time=seconds, time_scale=1.0, momentum=(held, held),
                      lead=_servo_error(nominal, run), t0=float(tr.t[-1]))  # fmt: skip
    pb = _as_hold(hold.playback)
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


def _servo_error(nominal: SimRobot, run: PlantRun) -> NDArray[np.float64] | None:
    """The servos' set-point error now (2,): ``act`` less the pair tendon's length, the mean
    of its rotors' angles (``data.actuator_length`` is the one before the last step): the lead
    they carry (``track_plan``'s ``lead``; None for velocity actuators, with no set-point)."""
    model, data, plant = run.model, run.data, run.plant
    if model.na == 0:
        return None
    angles = data.qpos[plant.rotor_qpos].mean(axis=1)
    out = np.zeros(2)
    for pair, a in enumerate(plant.actuator_ids):
        adr = int(model.actuator_actadr[a])
        if adr >= 0:
            out[pair] = float(data.act[adr]) - float(angles[pair])
    return out


def _as_hold(pb: Playback) -> Playback:
    """The hold's playback with its samples in one segment, part :data:`HOLD_PART`."""
    t = pb.trace
    n = len(t)
    trace = replace(t, segment=np.zeros(n, dtype=np.intp), piece=np.zeros(n, dtype=np.intp),
                    segment_part=np.array([HOLD_PART], dtype=np.str_),
                    segment_iteration=np.zeros(1, dtype=np.intp))  # fmt: skip
    return replace(pb, trace=trace)
