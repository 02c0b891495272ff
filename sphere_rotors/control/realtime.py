"""The real-time controller: warm re-plans from the moving state within a compute budget, and
time-varying LQR along the current plan between them.

What a model-predictive controller on the robot's computer would do, behind the
:class:`~sphere_rotors.control.controller.Controller` interface (``step(measurement, time) ->
rotor speed command``), knowing nothing of MuJoCo:

- **The current plan** is played from its start time ``t0``: the command is its rotor speeds a
  servo lead ahead (``lead``, the first-order lead of the nominal servos) plus the LQR correction
  ``δq`` (:func:`~sphere_rotors.planning.feedback.tracking_gains`: the correction's rate is the
  input, bounded in size and rate), at every control period (``control_period``, 5 ms: 200 Hz).
- **Re-plans** at most every ``replan_period``, and only when the mean error to the plan over
  the last period exceeds ``replan_deviation`` (the noise averaged out: a plan that is tracked
  is kept; 0 re-plans every period): at a measurement at time t the state at ``t + budget`` is
  predicted (the reduced model (12) driven by the rotor speeds the servos will deliver until
  then: the plan's, not the led feed-forward, plus the held correction; the led speeds put the
  prediction 8 × 10⁻³ rad off in ψ at the end of a 1.5 m motion without faults, these 1 × 10⁻³),
  and the minimum-time motion from that moving state (and
  those rotor speeds) to rest at the goal is solved
  (:func:`~sphere_rotors.planning.optimal.replan.replan`), warm-started from the last solve shifted
  to ``t + budget``. Its compute time (solve, exact plan, gains: ``time.process_time``) is charged
  as latency: the new plan takes effect at ``t + budget``, the moment it was planned from, and
  only if its compute time is within the budget; otherwise (an *overrun*) the current plan keeps
  running, and the record says so. The plant never waits.
- **The end**: once the current plan has ended and ``settle_time`` has passed, the controller
  averages its estimate over the second half of that rest; within ``goal_share`` of the goal
  tolerance it is done. Otherwise, with ``handover``, it hands the final approach from that rest
  over (``handed_over``: the simulation runs the stop-and-replan loop's final approach from
  there, whose step rules steer a small error on a wrong model; a minimum-time correction of
  a small error rolls a loop of about its square root); without, it re-plans from that rest (a
  *correction*, counted).
- **A model too wrong to re-plan in motion** (an error to the plan beyond ``BRAKE_SHARE`` of
  ``tracking_tolerance``), with ``handover``: the rotors are braked to rest
  (:meth:`RealtimeController.brake_accel`; no plan is tracked, the reference is the
  one-period prediction), the estimate averaged at rest, and the stop-and-replan loop takes
  over from there (``fallback`` says why and when).
- **Failure seen early**: an estimate farther from the plan than ``tracking_tolerance`` (the
  tracking gate: the run has failed already), ``MAX_MISSES`` re-plans in a row that give no
  plan, or more than ``MAX_CORRECTIONS`` corrections end the run at once with a cause.

State order (ϑ, ϕ, ψ, x, y); rotor pair speeds (q̇1, q̇2) in rad/s.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from ..planning.feedback import FeedbackOptions, pose_error, reference_poses, tracking_gains
from ..planning.model import inputs_from_rotor_speeds, state_derivative
from ..planning.optimal.motion import MotionOptions
from ..planning.optimal.replan import (
    ReplanError,
    ReplanOptions,
    ReplanResult,
    plan_of,
    replan,
    shifted_guess,
    violation,
)
from ..planning.optimal.transcription import MAX_ITERATIONS
from ..planning.params import RobotParams
from ..planning.plan import Plan
from ..planning.results import Ended
from ..planning.state import check_state, wrapped_difference
from ..planning.status import Status
from ..planning.timing.limits import TimeLimits
from .adapt import fit_model
from .controller import Measurement
from .momentum import MomentumHold
from .windup import SetpointWindow, setpoint_hold

#: Re-plans in a row that failed (no plan; an overrun is not one) after which the run fails.
MAX_MISSES = 10
#: Corrections from rest at the end after which the run fails.
MAX_CORRECTIONS = 5
#: A re-plan is not started within this much real time of the current plan's end [s]: a
#: re-plan of a few tenths of a second is ill-conditioned, and the plan is nearly done.
SETTLE = 0.3
#: Rolling one re-plan's grid can hold: ``REACH`` × intervals × R (the default planner's turn is
#: at most 1 rad per interval, and a motion speeds up and slows down); farther from the goal the
#: current plan is tracked without re-planning.
REACH = 0.4
#: Share of the budget the solver may use (the exact plan and the gains take the rest).
SOLVE_SHARE = 0.6
#: A solve stopped by its budget or its iteration cap still gives a plan when its point violates
#: the constraints by at most this (scaled units; the plan is integrated exactly and polished onto
#: the goal anyway): a real-time iteration's use of an unfinished solve.
FEASIBLE = 1e-3
#: A re-plan's gains cover this much real time (a receding LQR window; longer only when the
#: plan outlives it) [s].
WINDOW = 0.4
#: A re-plan whose motion ends within this is polished onto the goal [s].
POLISH_WITHIN = 1.0
#: Sub-steps of the prediction over the latency (RK4 on (12)).
PREDICT_STEPS = 4
#: With ``handover``, an error to the plan beyond this share of ``tracking_tolerance`` brakes
#: the robot to rest and hands it over (the gate itself is not reached).
BRAKE_SHARE = 0.5
#: At rest the servos' set-point error goes out (:func:`~sphere_rotors.control.windup.setpoint_hold`);
#: a rest counts once it is below HOLD_DONE [rad] and the encoders below STILL [rad/s], or
#: BRAKE_WAIT [s] after it began.
HOLD_DONE, STILL, BRAKE_WAIT = 0.05, 0.2, 3.0
#: The model is fitted to the measurements of this much real time (``adapt_model``) [s].
ADAPT_WINDOW = 0.3


@dataclass(frozen=True)
class ReplanRecord(Ended):
    """One re-plan of :class:`RealtimeController`: how it ended
    (:class:`~sphere_rotors.planning.results.Ended`), when, its cost and what became of it.

    Attributes
    ----------
    time, effective : float
        Measurement time, and when its plan takes (or would have taken) effect [s].
    status : Status
        The solve's status (``over_budget`` for an overrun).
    cpu_seconds : float
        Compute time: the solve, the exact plan and the gains [CPU s].
    iterations : int
    warm, taken, correction : bool
        Warm-started; its plan became the current plan; made from rest at the end.
    message : str
    """

    time: float
    effective: float
    cpu_seconds: float
    iterations: int
    warm: bool
    taken: bool
    correction: bool

    @property
    def overrun(self) -> bool:
        return self.status is Status.OVER_BUDGET


class _Track:
    """A plan as the feedback plays it: per control period its reference, gains, feed-forward."""

    def __init__(self, plan: Plan, scale: float, t0: float, o: FeedbackOptions,
                 lead: float, window: float = math.inf) -> None:  # fmt: skip
        self.plan, self.scale, self.t0, self.options, self.lead = plan, scale, t0, o, lead
        h = o.control_period
        self.end = plan.duration * scale
        self.full = self.end + o.settle_time + h
        self.span = min(window, self.full)
        self._build()

    def _build(self) -> None:
        """Gains, reference and feed-forward over ``span`` of real time from the plan's start:
        the gains of a window end on its terminal weight (a receding LQR), and a plan that
        outlives its window is rebuilt whole (:meth:`index`)."""
        plan, scale, o, lead = self.plan, self.scale, self.options, self.lead
        h = o.control_period
        gains = tracking_gains(plan, o, self.span, scale).K
        m = gains.shape[0]
        tt = np.arange(m) * h
        s = plan.sample(np.minimum(tt / scale, plan.duration))
        self.ref = s.state
        self.ref_q = reference_poses(s.state).tolist()
        ahead = (tt + 0.5 * h + lead) / scale
        ff = plan.rotor_speeds(np.minimum(ahead, plan.duration)) / scale
        ff[ahead >= plan.duration] = 0.0
        self.ff = ff.tolist()
        sp = plan.rotor_speeds(np.minimum(tt / scale, plan.duration)) / scale
        sp[tt / scale >= plan.duration] = 0.0
        self.speed = sp.tolist()
        self.K = gains.reshape(m, 14).tolist()
        self.h = h

    def index(self, t: float) -> int:
        j = max(0, int((t - self.t0) / self.h + 1e-6))
        if j >= len(self.K) and self.span < self.full:  # outlived its window: the whole plan
            self.span = self.full
            self._build()
        return min(j, len(self.K) - 1)

    def feedforward(self, t: float) -> NDArray[np.float64]:
        j = self.index(t)  # first: it may rebuild ``ff``
        return np.asarray(self.ff[j])

    def speeds(self, t: float) -> NDArray[np.float64]:
        """The plan's rotor speeds at real time ``t`` (not led: what the servos deliver when the
        feed-forward leads them by their lag), 0 after its end."""
        j = self.index(t)  # first: it may rebuild ``speed``
        f = min(max((t - self.t0) / self.h - j, 0.0), 1.0)
        a, b = self.speed[j], self.speed[min(j + 1, len(self.speed) - 1)]
        return np.array([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])])


class RealtimeController:
    """The real-time controller of the module docstring.

    Parameters
    ----------
    plan : Plan
        The first plan (from rest at the start, timed for execution), played at ``scale``.
    scale : float
        Real time per plan time of ``plan`` (its time plan's factor; re-plans play at 1).
    goal : array_like, shape (5,)
    params, limits :
        The planner's model (possibly wrong) and the robot's limits with the timing margins.
    options : FeedbackOptions
        Feedback weights and bounds, ``replan_period``, ``budget``, ``solver``,
        ``replan_intervals``, ``settle_time``.
    motion : MotionOptions
        Chart margin and time caps of the re-plans; its ``tol`` is the re-plans' end tolerance.
    tolerance : float
        The goal tolerance; done when the estimate is within ``goal_share`` of it.
    lead : float
        Servo lead [s]: the feed-forward is the plan's speed this much ahead.
    ctrl_limit : float
        Largest |command| [rad/s].
    handover : bool
        At rest off the goal, finish with ``handed_over`` instead of correcting.
    windup : SetpointWindow, optional
        The servos' set-point window: commands that would wind a set-point up beyond it are cut
        (:mod:`~sphere_rotors.control.windup`; needs ``Measurement.angles``).
    momentum : MomentumHold, optional
        A known centre-of-mass offset: the measured momentum held to the plan's
        (:mod:`~sphere_rotors.control.momentum`; needs the attitude and the encoder angles).
    """

    def __init__(self, plan: Plan, scale: float, goal, params: RobotParams, limits: TimeLimits,
                 options: FeedbackOptions, motion: MotionOptions, *, tolerance: float,
                 goal_share: float = 0.75, lead: float = 0.0,
                 ctrl_limit: float = math.inf, handover: bool = False,
                 windup: SetpointWindow | None = None,
                 momentum: MomentumHold | None = None) -> None:  # fmt: skip
        self.goal = check_state("goal", goal)
        self.windup, self.momentum = windup, momentum
        self.params, self.limits, self.options, self.motion = params, limits, options, motion
        self.tolerance, self.goal_share, self.lead = tolerance, goal_share, lead
        self.ctrl_limit, self.handover = ctrl_limit, handover
        self.handed_over = False
        # The budget as an iteration cap (reproducible: the same run gives the same plans), or
        # as the measured CPU (a solve over its share stops; a plan later than the budget is
        # not taken: what a robot's computer would do, but the outcome then depends on the
        # machine's load).
        cap = options.replan_iterations
        self.replan_options = ReplanOptions(
            solver=options.solver, intervals=options.replan_intervals,
            budget=math.inf if cap else SOLVE_SHARE * options.budget,
            max_iterations=cap or MAX_ITERATIONS, compiled=options.compiled)  # fmt: skip
        self.records: list[ReplanRecord] = []
        self.cpu_seconds = 0.0  # everything step() computed
        self.finished = False
        self.failure: str | None = None
        self.plans = 1
        self.corrections = 0
        self._misses = 0
        self._track = _Track(plan, scale, 0.0, options, lead)
        self._pending: tuple[_Track, float] | None = None
        self._last: tuple[ReplanResult, float] | None = None  # the last solve, its start time
        self._tried = -math.inf
        self._d = np.zeros(2)
        self._u = np.zeros(2)  # the last command
        self._rest: list[NDArray[np.float64]] = []
        # Errors to the plan since the last re-plan: their mean (the noise averaged out) decides
        # whether one is needed (``replan_deviation``).
        self._errors: list[tuple[float, ...]] = []
        self.fallback = ""  # why the controller braked and handed over, if it did
        # The measurements of the last ADAPT_WINDOW: the model's (k, c) fitted to them.
        self.nominal_params = params
        self.fits = 0
        self._seen: deque[tuple[float, NDArray[np.float64], NDArray[np.float64]]] = deque(
            maxlen=max(3, round(ADAPT_WINDOW / options.control_period) + 1)
        )
        self._brake: tuple[NDArray[np.float64], NDArray[np.float64], float] | None = None
        self._still = math.inf
        self._brake_start = math.inf
        self._setpoint: NDArray[np.float64] | None = None  # ∫ command dt: the servos' set-points
        self._angles: NDArray[np.float64] | None = None  # the last encoder angles
        self._ref = self._track.ref[0]
        if momentum is None:  # (a known offset's gravity plan is not re-planned in motion)
            self._prepare(plan)
        self.estimate: NDArray[np.float64] | None = None  # the averaged estimate at the last rest

    def _prepare(self, plan: Plan) -> None:
        """Before the motion: the re-plan from rest at the start (the first warm start's source,
        its clock at 0) and the warm solver built and run once (what a robot does at boot)."""
        x0 = np.asarray(plan.start)
        cold = replace(self.replan_options, budget=math.inf, max_iterations=MAX_ITERATIONS)
        first = replan(x0, np.zeros(2), self.goal, self.params, self.limits, cold,
                       motion=self.motion)  # fmt: skip
        if first.converged:
            self._last = (first, 0.0)
            replan(x0, np.zeros(2), self.goal, self.params, self.limits, self.replan_options,
                   guess=shifted_guess(first, 0.0), motion=self.motion)  # fmt: skip

    @property
    def reference(self) -> NDArray[np.float64]:
        """The current plan's state at the last step (what the feedback tracks)."""
        return self._ref

    @property
    def overruns(self) -> int:
        return sum(r.overrun for r in self.records)

    def step(self, measurement: Measurement, time_: float) -> NDArray[np.float64]:
        """The rotor speed command for ``time_`` (to hold for one control period)."""
        began = time.process_time()
        try:
            if measurement.angles is not None:
                self._angles = np.asarray(measurement.angles, dtype=float)
                if self._setpoint is None:
                    self._setpoint = self._angles.copy()
            u = self._step(measurement, time_)
            h = self.options.control_period
            if self.windup is not None and self._setpoint is not None and self._angles is not None:
                # A pair that cannot follow would wind its set-point up (control/windup.py).
                w, s, a, q = self.windup, self._setpoint, self._angles, measurement.speeds
                cut = np.array([w.command(float(u[i]), float(s[i]), float(a[i]), float(q[i]), h)
                                for i in range(2)])  # fmt: skip
                if np.any(cut != u):
                    self._d = self._d + (cut - u)
                    self._u = u = cut
            if self._setpoint is not None:  # what the integrating servos add up until the next call
                self._setpoint = self._setpoint + u * h
            return u
        finally:
            self.cpu_seconds += time.process_time() - began

    def _hold(self) -> NDArray[np.float64]:
        """At rest: the command that takes the servos' set-point error (the integral of the
        commands less the encoder angles) out (:func:`~sphere_rotors.control.windup.setpoint_hold`);
        0 without encoder angles."""
        if self._setpoint is None or self._angles is None:
            return np.zeros(2)
        return setpoint_hold(self._setpoint, self._angles)

    def _still_now(self, q: NDArray[np.float64]) -> bool:
        """No set-point error left (within ``HOLD_DONE``) and the encoders still (``STILL``)."""
        held = self._setpoint is None or self._angles is None or bool(
            np.abs(self._setpoint - self._angles).max() < HOLD_DONE)  # fmt: skip
        return held and bool(np.abs(q).max() < STILL)

    def _step(self, m: Measurement, t: float) -> NDArray[np.float64]:
        o = self.options
        if self._brake is not None:  # no plan any more: the brake to rest
            return self._braking(np.asarray(m.state, dtype=float),
                                 np.asarray(m.speeds, dtype=float), t)  # fmt: skip
        if self._pending is not None and t >= self._pending[1] - 1e-9:
            self._track, self._pending = self._pending[0], None
            self._rest.clear()
            self._still = math.inf
            # The command stays continuous: the new plan's feed-forward differs from the last
            # command by the prediction's error and the old correction, which is carried into
            # the correction (rate-bounded, steered to 0) instead of stepping the servos.
            tr = self._track
            ff0 = np.asarray(tr.ff[tr.index(t)])
            cap = o.max_correction
            self._d = np.clip(self._u - ff0, -cap, cap)
        tr = self._track
        j = tr.index(t)
        self._ref = tr.ref[j]
        x, q = np.asarray(m.state, dtype=float), np.asarray(m.speeds, dtype=float)
        quat = m.quaternion if m.quaternion is not None else reference_poses(x[None])[0]
        e = pose_error(quat, x[3], x[4], tr.ref_q[j], *tr.ref[j][3:5])
        lost = max(abs(v) for v in e)
        self._errors.append(e)
        self._seen.append((t, x, q))
        if lost > o.tracking_tolerance and not self.finished:
            # Beyond the tracking gate the run has failed already: end it at once, with why.
            self.finished = True
            self.failure = (f"error to the plan {lost:.3g} > tracking_tolerance "
                            f"{o.tracking_tolerance:g} at t = {t:.3g} s: the loop lost its plan")  # fmt: skip
        if (self.handover and lost > BRAKE_SHARE * o.tracking_tolerance and not self.finished
                and self._pending is None):  # fmt: skip
            # The model is too wrong for re-plans from the moving state to keep up: brake to
            # rest, then the stop-and-replan loop (which steers a wrong model) finishes. (A
            # re-plan about to take effect starts from the state it predicted: wait for it.)
            self.fallback = (f"error to the plan {lost:.3g} > {BRAKE_SHARE:g} × "
                             f"tracking_tolerance at t = {t:.3g} s: braked to rest, the "
                             "stop-and-replan loop took over")  # fmt: skip
            self._brake = (x.copy(), self._u.copy(), t)
            self._brake_start = t
            self._pending = None
            return self._braking(x, q, t)
        k = tr.K[j]
        z = (*e, self._d[0], self._d[1])
        h, cap, rate = o.control_period, o.max_correction, o.correction_rate * o.control_period
        after = t - tr.t0 - tr.end  # time since the plan's end
        for i in range(2):
            v = -sum(k[7 * i + c] * z[c] for c in range(7))
            # After the plan's end the correction is ramped out: a rest with the rotors still
            # (at rest the linearisation steers 2 of 5 directions; a held correction rolls the
            # shell on, and the final approach then measures a momentum that is not there).
            target = 0.0 if after >= 0.0 else max(-cap, min(cap, self._d[i] + v * h))
            self._d[i] = max(self._d[i] - rate, min(self._d[i] + rate, target))
        ff = np.asarray(tr.ff[j])
        if self.momentum is not None and m.quaternion is not None and m.angles is not None:
            ff = ff + self.momentum.step(m.quaternion, m.angles, tr.plan, t - tr.t0, tr.scale,
                                         ended=t - tr.t0 >= tr.end)  # fmt: skip
        u = np.clip(ff + self._d, -self.ctrl_limit, self.ctrl_limit)
        self._d = u - ff
        if after >= 0.0 and self._pending is None:
            # The rest counts from when the set-point error is out and the encoders are still.
            u = u + self._hold()
            self._u = u
            self._at_rest(x, self._resting(t, q, False, tr.t0 + tr.end), t)
            return u
        self._u = u
        # A known offset's gravity plan is not re-planned in motion: the re-plans are driftless,
        # planned as if the momentum about the contact point were 0, which it is not there.
        if self.momentum is None and self._due(t, x):
            self._replan(x, q, t, correction=False)
        return u

    def _braking(self, x: NDArray[np.float64], q: NDArray[np.float64],
                 t: float) -> NDArray[np.float64]:  # fmt: skip
        """The brake: the command ramps to 0 at :meth:`brake_accel`. No plan is tracked, so its
        reference (what the trace's tracking gate judges) is the one-period prediction: (12)
        driven by the last command from the last estimate (a model as wrong as k × 0.5 drifts
        a whole plan's length off over a brake; one period tells the model's error per step).
        At rest for ``settle_time``, the estimate averaged over its second half, handed over."""
        assert self._brake is not None  # (braking: set where the brake began)
        last, u, t_last = self._brake
        a = self.brake_accel() * self.options.control_period
        ref = _rk4(lambda _s, y: self._derivative(y, u), last, max(t - t_last, 0.0))  # held
        u = np.sign(u) * np.maximum(np.abs(u) - a, 0.0)
        ramping = bool(np.any(u != 0.0))
        self._brake = (x.copy(), u, t)
        cmd = u if ramping else self._hold()
        self._ref, self._u, self._d = ref, cmd, np.zeros(2)
        after = self._resting(t, q, ramping, self._brake_start)
        if after > 0.0:
            est = self._settled(x, after)
            if est is not None:
                self.estimate = est
                self.finished = self.handed_over = True
        return cmd

    def _resting(self, t: float, q: NDArray[np.float64], moving: bool, since: float) -> float:
        """How long the robot has rested [s]: the clock restarts while ``moving``, and while the
        set-point error or the encoders are not still (:meth:`_still_now`), for at most
        ``BRAKE_WAIT`` after ``since`` (the plan's end, the brake's start)."""
        if moving or self._still > t or (not self._still_now(q) and t - since < BRAKE_WAIT):
            self._rest.clear()
            self._still = t
        return t - self._still

    def _settled(self, x: NDArray[np.float64], after: float) -> NDArray[np.float64] | None:
        """The estimate averaged over the rest's second half once ``settle_time`` has passed
        (None before); ``x`` is this step's estimate, ``after`` the time at rest."""
        o = self.options
        if after >= 0.5 * o.settle_time:
            self._rest.append(x)
        if after < o.settle_time:
            return None
        est = np.mean(self._rest, axis=0) if self._rest else x
        self._rest.clear()
        return est

    def brake_accel(self) -> float:
        """Rotor deceleration of the brake [rad/s²]: 0.8 of the smaller of the torque limit's and
        the friction cone's (the shell's rate is about ``c`` × the rotors' in (11))."""
        lim = self.limits
        roll = lim.friction.roll_accel(self.params.R) / self.params.c
        return 0.8 * min(lim.torque.accel, roll)

    def _due(self, t: float, x: NDArray[np.float64]) -> bool:
        tr, o = self._track, self.options
        if self._pending is not None or t - self._tried < o.replan_period - 1e-9:
            return False
        if tr.t0 + tr.end - t < SETTLE + o.budget:
            return False
        far = float(np.hypot(*(x[3:5] - self.goal[3:5])))
        if far > REACH * o.replan_intervals * self.params.R:
            return False
        if o.replan_deviation > 0.0:
            window = self._errors[-max(1, round(o.replan_period / o.control_period)) :]
            mean = np.abs(np.mean(window, axis=0)).max() if window else 0.0
            return bool(mean > o.replan_deviation)
        return True

    def _at_rest(self, x: NDArray[np.float64], after: float, t: float) -> None:
        """After the plan's end: average the estimate over the rest's second half; done within
        the goal share, else a correction (a re-plan from rest)."""
        o = self.options
        if self.finished:
            return
        est = self._settled(x, after)
        if est is None:
            return
        err = float(np.abs(wrapped_difference(est, self.goal)).max())
        self.estimate = est
        if err <= self.goal_share * self.tolerance:
            self.finished = True
            return
        if self.corrections >= MAX_CORRECTIONS:
            self.finished = True
            self.failure = (f"{self.corrections} corrections from rest and still {err:.3g} from "
                            f"the goal (> {self.goal_share:g} × tolerance {self.tolerance:g})")  # fmt: skip
            return
        if self.handover:
            self.finished = self.handed_over = True
        elif t - self._tried >= o.replan_period - 1e-9:
            self._replan(est, np.zeros(2), t, correction=True)

    def _log(self, record: ReplanRecord, why: str) -> None:
        self.records.append(record)
        if record.taken:
            self.plans += 1
            self.corrections += record.correction
            self._misses = 0
        elif not record.overrun:  # an overrun leaves a good plan running: not a miss
            self._misses += 1
            if self._misses >= MAX_MISSES:
                self.finished = True
                self.failure = f"{self._misses} re-plans in a row gave no plan (last: {why})"

    def _predict(self, x: NDArray[np.float64], q: NDArray[np.float64], t: float,
                 lag: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:  # fmt: skip
        """The state and rotor speeds at ``t + lag``: (12) driven by the measured speeds blended
        into what the controller will command (feed-forward plus the held correction)."""
        tr = self._track
        dt = lag / PREDICT_STEPS

        def speed(s: float) -> NDArray[np.float64]:
            w = min(1.0, s / max(lag, 1e-12))
            return (1 - w) * q + w * (tr.speeds(t + s) + self._d)

        y = x.copy()
        for i in range(PREDICT_STEPS):
            y = _rk4(lambda s, y_: self._derivative(y_, speed(s)), y, dt, i * dt)
        return y, speed(lag)

    def _derivative(self, y: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
        """(12) of the current model driven by rotor pair speeds ``q`` (through (11))."""
        return state_derivative(y, inputs_from_rotor_speeds(y, q, self.params.c), self.params)

    def _replan(self, x: NDArray[np.float64], q: NDArray[np.float64], t: float, *,
                correction: bool) -> None:  # fmt: skip
        o = self.options
        self._tried = t
        self._errors.clear()
        began = time.process_time()
        lag = o.budget
        if o.adapt_model and len(self._seen) == self._seen.maxlen:
            ts, xs, qs = (np.asarray(v) for v in zip(*self._seen, strict=True))
            fitted = fit_model(ts, xs, qs, self.params, self.nominal_params)
            if fitted is not None:
                self.params, self.fits = fitted, self.fits + 1
        xp, qp = (x, q) if correction else self._predict(x, q, t, lag)
        qmax = self.limits.speed.bound
        qp = np.clip(qp, -qmax, qmax)
        guess = None
        if self._last is not None:
            last, t_last = self._last
            # At rest, the last correction's iterate (an overrun) is continued where it is.
            again = correction and bool(self.records) and self.records[-1].correction
            elapsed = 0.0 if again else t + lag - t_last
            if 0.0 <= elapsed < last.duration - 1e-3:
                try:
                    guess = shifted_guess(last, elapsed, xp, qp)
                except ReplanError:
                    guess = None
        res = replan(xp, qp, self.goal, self.params, self.limits, self.replan_options,
                     guess=guess, motion=self.motion)  # fmt: skip
        finite = bool(np.all(np.isfinite(res.guess.w)))
        status = res.status
        if o.replan_iterations and status is Status.MAX_ITERATIONS:
            status = Status.OVER_BUDGET  # the cap is the budget: an overrun, not a failure
        if finite and status in (Status.CONVERGED, Status.OVER_BUDGET):
            self._last = (res, t + lag)  # an overrun's iterate still warm-starts the next
        taken, why = False, res.message
        usable = res.converged or (
            res.status in (Status.OVER_BUDGET, Status.MAX_ITERATIONS)
            and np.all(np.isfinite(res.guess.w))
            and violation(res, self.params, self.limits, self.motion) <= FEASIBLE
        )
        if usable:
            # Polished onto the goal only where it ends soon (the last re-plans, corrections).
            near = correction or res.duration <= POLISH_WITHIN
            plan, reason = plan_of(res, self.params, self.limits, self.motion, polish=near)
            if plan is None:
                status, why = Status.FAILED, reason
            else:
                track = _Track(plan, 1.0, t + lag, o, self.lead, WINDOW)
                cpu = time.process_time() - began
                if cpu > o.budget and not o.replan_iterations:
                    status = Status.OVER_BUDGET
                    why = f"{res.message}; with the plan and gains {cpu:.3g} CPU s > the budget"
                else:
                    self._pending, taken = (track, t + lag), True
                    if not res.converged:
                        status = Status.CONVERGED
                        why = f"{res.message}; its point taken (feasible within {FEASIBLE:g})"
        cpu = time.process_time() - began
        record = ReplanRecord(time=t, effective=t + lag, status=status, cpu_seconds=cpu,
                              iterations=res.iterations, warm=res.warm, taken=taken,
                              correction=correction, message=why)  # fmt: skip
        self._log(record, why)


def _rk4(f: Callable[[float, NDArray[np.float64]], NDArray[np.float64]], y: NDArray[np.float64],
         dt: float, s: float = 0.0) -> NDArray[np.float64]:  # fmt: skip
    """One classical Runge-Kutta step of ``ẏ = f(s, y)`` from ``s`` over ``dt`` (none if
    ``dt`` ≤ 0)."""
    if dt <= 0.0:
        return y
    k1 = f(s, y)
    k2 = f(s + dt / 2, y + dt / 2 * k1)
    k3 = f(s + dt / 2, y + dt / 2 * k2)
    k4 = f(s + dt, y + dt * k3)
    return y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
