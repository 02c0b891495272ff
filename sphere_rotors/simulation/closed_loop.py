"""The closed loop: receding-horizon re-planning from the measured state, feedback in between.

The iterative-steering feedback of Lucibello and Oriolo (the paper's own family: plan, apply to
the real system, measure, plan again), with MuJoCo as the real system and three changes that make
it hold with default options:

1. **the same planner** the scenario uses plans from the *measured* state to the goal, and each
   segment of its plan is timed time-optimally under the same limits
   (:func:`~sphere_rotors.planning.timing.time_plan`; TOPP-RA rests between segments anyway), so
   no rotor-speed jump is ever played;
2. every executed stretch is tracked with time-varying LQR (:func:`~sphere_rotors.simulation.
   tracking.track_plan`), so errors are corrected at the control rate, not once per iteration;
3. **steps are sized on the plant's measured state**, in one of two ways (:class:`~sphere_rotors.planning.methods.LoopPlanner`):

   - with the minimum-time motion (the default ``method``), every plan goes from the measured
     state to the goal (aimed at 1/λ of the way, λ the measured response, below) and is cut
     into parts of :data:`PART` seconds (:func:`~sphere_rotors.planning.optimal.motion.
     split_plan` in ``rotor_path``). A stretch is as many parts as keep the expected deviation (the
     measured deviation per unit of planned motion, guarded by its recent worst:
     :class:`~sphere_rotors.simulation.deviation_rate.DeviationRate`, × the planned motion) within the
     budget ``step_margin × tracking_tolerance``; the loop re-plans from the measured state
     after every stretch that ended more than ``replan_tolerance`` off (a receding horizon);
   - with the steering plan, after each stretch (whole segments, up to ``horizon`` of executed
     time, ending at rest) the estimate, averaged over the rest, is compared with the plan's
     prediction, and the largest error to the plan during the stretch is measured. The loop
     keeps step caps that it hands to the planner as the target (:meth:`StepRule.target`);
     each grows or shrinks by (budget / deviation) after every stretch whose deviation is
     informative (not a geodesic roll, which is exact for any k), so the next steps' deviation
     stays within the budget — the globally convergent scheme's trust region, tested on the
     plant instead of on the planner's model. The plan goes on while the plant stays within
     ``replan_tolerance`` of it and the caps are what it was made with; otherwise the loop
     re-plans from the measured state.

   It ends when the estimate is within :data:`GOAL_SHARE` of the goal tolerance (a final
   correction is simply the last re-plan).

With a hold to follow (``[feedback] hold_time`` T > 0) the loop measures the shell's yaw rate
where it first reaches the goal. A centre of mass ``d`` off the centre gives the only torque
about the vertical, at the moving contact point: ``L̇_z = −m ω_z (v · d)``; at a level goal the
rotors' axes are horizontal, so the shell keeps ``L_z`` as a yaw ``L_z / Jzz`` and ψ drifts
through the hold (robustness case 0: 7.6e-4 rad/s; holding it at rest needs a tilt ``L_z /
|L_h|``, 9e-3 rad). The loop rests twice :data:`YAW_REST`, takes the rate ω̂ from the two
rests' ψ, and from then on ends only where ψ is within the bound of the drift's centre
``ψ_goal − ω̂ T/2`` (its plans aim there, less the drift during the stretch), so that ψ's error
over the hold stays within ±|ω̂| T/2 of it (docs/guide/closed-loop.md, "Holding the goal").

State order (ϑ, ϕ, ψ, x, y); errors in ϑ and ψ modulo 2π.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..planning.feedback import FeedbackOptions
from ..planning.optimal.rotor_path import SplitPlan
from ..planning.orientation import contact_angles_from_quaternion
from ..planning.params import RobotParams
from ..planning.plan import Plan, Segment
from ..planning.planner import PlanResult
from ..planning.state import check_state, wrapped_difference
from ..planning.status import Status
from ..planning.timing.options import TimingOptions
from ..planning.trivial import south_pole_image
from .checks import check_run, gate_run
from .deviation_rate import DeviationRate
from .loop_result import FeedbackResult
from .plant import PlantRun
from .playback import Playback, join_playbacks
from .robot import SimRobot
from .settings import GateOptions
from .stall import SWING_NEAR, SWING_PLANS, PlanStart, stalled, swung_out
from .tracking import LiveMomentum, track_plan

#: ``planner(state, target, tol)``: the scenario's planner and options, with the loop's ``tol``.
Planner = Callable[[NDArray[np.float64], NDArray[np.float64], float], PlanResult]
#: Plan parts that are exact for any k (geodesic rolls about a horizontal axis, Appendix): their
#: deviation from the plan says nothing about the steps of the other parts.
EXACT_PARTS = ("trivial_start", "trivial_end")
#: Coordinate groups whose targets the loop chooses: the heading ψ and the position (x, y) of the
#: south-pole images; ϑ, ϕ are reached by the exact rolls.
GROUPS = ((2,), (3, 4))
#: The groups a steering part moves (the paper's decomposition: heading first, then position);
#: any other part (a refined or optimal motion) moves both.
PART_GROUPS = {"heading": (0,), "position": (1,)}
#: Planned motion below which a stretch's response is not measured [rad, m].
MOTION_FLOOR = 1e-6
#: Bounds of the response gain λ used for the target fraction 1/λ.
GAIN_BOUNDS = (0.5, 10.0)
#: A group's rule is updated from a stretch whose planned change in it is at least this many
#: times the planner's tol, and no step cap is smaller.
RULE_FLOOR = 4.0
#: A momentum about the contact point measured at a rest is held by the rotors when it differs
#: from the one held by more than Jr × this [rad/s].
MOMENTUM_FLOOR = 0.05
#: Largest growth of a step cap after one stretch (the deviation is only roughly proportional).
MAX_GROWTH = 2.0
#: The planner's ``tol`` for a plan to a nearer target: this fraction of the smallest step cap
#: or of the distance to the target, whichever is smaller.
COARSE = 0.2
#: A stretch that ended within this fraction of ``replan_tolerance`` of its plan doubles the
#: next stretch's horizon, up to ``MAX_HORIZON`` [s of plan time].
CLEAN, MAX_HORIZON = 0.1, 64.0
#: Consecutive stretches of minimum-time plans whose next part alone fails its time plan (each
#: followed by a new plan from the measured state, a steering plan) before the loop fails.
MAX_UNTIMED = 3
#: The loop stops when its *estimate* is within this share of the goal tolerance: the estimate
#: is noisy and late (faults), and the true state must be within the tolerance (a campaign case
#: ended 1.07e-3 off with the estimate inside 1e-3).
GOAL_SHARE = 0.75
#: Plan time of the parts a minimum-time plan is cut into for the receding loop [s]: its
#: stretches are whole parts, as many as keep the expected deviation within the budget.
PART = 0.02
#: Error to the goal (every coordinate, measured) below which the receding loop makes its final
#: approach as the steering loop does (step caps, steering plans): a rest-to-rest minimum-time
#: plan that corrects an orientation error δ rolls a loop of about √δ (the system is
#: nonholonomic), so with a deviation of a few per cent of the planned motion it cannot
#: contract below a few 1e-3 (campaign case 0: 5e-3 off, the next minimum-time plan 0.1 away).
APPROACH = 0.03
#: The end of a failed run's message when a gate failed within a stretch and ended the run there
#: (what :mod:`~sphere_rotors.simulation.attribution` reads).
FAIL_FAST = "(a gate failed: the run ends at once)"
#: A plan aiming at a nearer target is replaced when the step it was made with is this far (as a
#: factor) from the step the loop would now choose.
RESCALE = 1.5
#: With a hold: length of each of the two rests [s] whose averaged ψ estimates give the yaw rate
#: (estimate noise 2e-4 rad at the control rate: 8e-5 rad/s, 1.6e-4 rad over a 2 s hold).
YAW_REST = 0.5
#: With a hold: the bound on ψ's error to the drift's centre is never below this share of the
#: goal bound (a drift of ±0.75 tolerance is then held; a wider one centred, the hold judges).
CENTRE_SHARE = 0.25


@dataclass(frozen=True)
class StepRule:
    """How far the next plan aims, from what the plant did (the loop's trust region).

    Attributes
    ----------
    step : tuple
        Largest planned change of ψ [rad] and of each of x, y [m] per plan.
    gain : tuple
        Measured response λ of ψ and of (x, y): the plant's motion along the planned one over the
        planned one (1: as planned, 2: twice as far). A plan aims at 1/λ of the way (then
        clipped to ``step``).
    """

    step: tuple[float, float]
    gain: tuple[float, float] = (1.0, 1.0)

    def target(self, x: NDArray[np.float64], goal: NDArray[np.float64], params: RobotParams,
               tol: float) -> NDArray[np.float64]:  # fmt: skip
        """The next plan's target.

        In the south-pole images (Appendix, eqs. (60)-(65): the state at ϑ = ϕ = 0 that the
        geodesic roll joins to a state; the rolls are exact, so this is where the steps are),
        the difference ``d`` of ψ and of (x, y) between ``x`` and the goal is multiplied by 1/λ
        (so that a plant moving λ times the plan lands on the goal's image) and clipped to
        ``step``; ``x``'s image is the one on the goal's side (``towards`` of
        :func:`~sphere_rotors.planning.trivial.south_pole_image`). When that changes nothing
        beyond ``tol``, the target is the goal itself; otherwise it is the south-pole state
        ``image(x) + clip(d/λ)``.
        """
        there = south_pole_image(goal, params)
        # The way round to the south pole that heads for the goal: the plain image of a state
        # near the north pole flips by 2πR between re-plans, and with λ ≠ 1 so does the target
        # (by 2πR |1 − 1/λ|), which kept the 30 m case rolling to and fro half a turn away.
        here = south_pole_image(x, params, towards=there[3:5])
        d = wrapped_difference(there, here)
        t = here.copy()
        for g, cap, lam in zip(GROUPS, self.step, self.gain, strict=True):
            frac = 1.0 / min(max(lam, GAIN_BOUNDS[0]), GAIN_BOUNDS[1])
            for i in g:
                t[i] = here[i] + max(-cap, min(cap, frac * float(d[i])))
        return goal if np.abs(t - there)[2:].max() <= tol else t

    def after(self, parts: set[str], start: NDArray, predicted: NDArray, measured: NDArray,
              worst: float, budget: float, floor: float = MOTION_FLOOR) -> StepRule:  # fmt: skip
        """The rule after a stretch of ``parts`` from ``start`` whose plan predicted
        ``predicted``, that ended at ``measured`` and deviated ``worst`` from its plan on the way;
        the deviation is charged to the groups the parts move. A group whose planned change is
        below ``floor`` (near the goal, where the plant's response is lost in the rest) keeps its
        rule; no step cap goes below ``floor``."""
        dp, dm = wrapped_difference(predicted, start), wrapped_difference(measured, start)
        sizes = [float(np.abs(dp[list(g)]).max()) for g in GROUPS]
        moved = {j for p in parts - set(EXACT_PARTS) for j in PART_GROUPS.get(p, (0, 1))}
        step, gain = list(self.step), list(self.gain)
        for j, g in enumerate(GROUPS):
            if j not in moved or sizes[j] < max(floor, MOTION_FLOOR):
                continue
            lam = float(np.dot(dm[list(g)], dp[list(g)]) / np.dot(dp[list(g)], dp[list(g)]))
            gain[j] = min(max(lam, GAIN_BOUNDS[0]), GAIN_BOUNDS[1])
            step[j] = max(floor, sizes[j] * _growth(worst, budget))
        return StepRule((step[0], step[1]), (gain[0], gain[1]))


def _growth(worst: float, budget: float) -> float:
    """The factor on a step that deviated ``worst`` for the next to deviate about ``budget``.

    The deviation grows with the step between linearly (a heading circle: both ∝ r²) and like
    its 2/3 power (a figure eight moves (x, y) by ∝ r³ but swings ψ by ∝ r² on the way), so
    growth assumes the first (budget/worst) and shrinking the second ((budget/worst)^{3/2}):
    either way the next deviation stays within the budget.
    """
    ratio = budget / max(worst, 1e-300)
    # Far below the budget the step may grow faster (√ratio keeps even a linear deviation below
    # the budget): an exact model reaches full steps after a few stretches.
    return min(ratio, max(MAX_GROWTH, math.sqrt(ratio))) if ratio >= 1.0 else ratio**1.5


@dataclass(frozen=True)
class StretchLog:
    """One executed stretch of the closed loop.

    Attributes
    ----------
    plan : int
        Index of the plan it belongs to.
    parts : str
        The plan's parts it covers (``heading 0, heading 1``, ...).
    duration : float
        Executed time, rest included [s].
    predicted, measured : tuple
        The plan's state at the stretch's end and the estimate there.
    deviation, worst, step : float
        Largest coordinate of measured − predicted at the end, of the error to the plan during
        the stretch, and of the predicted motion.
    rule : StepRule
        The step rule the plan was made with.
    saturated : float
        Share of feedback updates whose correction was clipped.
    """

    plan: int
    parts: str
    duration: float
    predicted: tuple[float, ...]
    measured: tuple[float, ...]
    deviation: float
    worst: float
    step: float
    rule: StepRule
    saturated: float


def _max_error(a: ArrayLike, b: ArrayLike) -> float:
    return float(np.abs(wrapped_difference(a, b)).max())


class _Loop:
    """The state of one closed-loop run."""

    def __init__(self, nominal: SimRobot, run: PlantRun, options: FeedbackOptions,
                 timing: TimingOptions, time_scale: float | None) -> None:  # fmt: skip
        self.nominal, self.run, self.options = nominal, run, options
        self.timing, self.time_scale = timing, time_scale
        self.playbacks: list[Playback] = []
        self.failure: str | None = None
        self.held = self.target_held = np.zeros(3)
        self.live = (LiveMomentum(options.momentum_gain)
                     if options.feedback and options.momentum_gain > 0.0 else None)  # fmt: skip
        # The servos' set-point lead carried from one stretch to the next (track_plan's lead).
        self.lead: NDArray[np.float64] | None = np.zeros(2)

    def timed(self, plan: Plan | SplitPlan, first: int, end: int) -> tuple[Plan, float] | None:
        """Segments ``first`` to ``end`` of ``plan`` timed for execution (time-optimal, or the
        uniform factor), as a plan from their start; None (and ``failure``) when infeasible."""
        segs, t0 = plan.segments[first:end], plan.segments[first].t0
        head = segs[0].pieces[0]
        sub = Plan(plan.params, tuple(map(float, head.state(0.0))),
                   tuple(Segment(g.part, g.iteration, g.t0 - t0, g.pieces) for g in segs),
                   plan.timing)  # fmt: skip
        tp = self.nominal.time_plan(sub, self.timing, time_scale=self.time_scale)
        if not tp.ok:
            names = ", ".join(f"{g.part} {g.iteration}" for g in segs)
            self.failure = f"{names}: time plan {tp.message}"
            return None
        return tp.plan, tp.time_scale

    def execute(self, plan: Plan, scale: float,
                rest: float | None = None) -> tuple[Playback, NDArray[np.float64], float]:  # fmt: skip
        """Track ``plan`` then rest (``rest`` seconds, default ``settle_time``); the playback, the
        averaged estimate (chart state, ψ next to the plan's end) and the share of clipped
        corrections. A momentum measured at the rest (a push) is held by the rotors from the next
        stretch on."""
        o = self.options
        tr = track_plan(plan, self.nominal, self.run, o, feedback=o.feedback,
                        tail_time=o.settle_time if rest is None else rest, time_scale=scale,
                        momentum=(self.held, self.target_held), lead=self.lead,
                        live=self.live)  # fmt: skip
        self.held = self.target_held
        self.lead = tr.lead
        if tr.momentum is not None:
            floor = MOMENTUM_FLOOR * float(self.nominal.physical.Jr)
            if np.linalg.norm(tr.momentum - self.held) > floor:
                self.target_held = tr.momentum
        self.playbacks.append(tr.playback)
        if not tr.playback.ok:
            self.failure = tr.playback.message
        end = np.asarray(plan.final_state)
        return tr.playback, self.measured(tr.estimate, end), tr.saturated

    def rest(self, x: ArrayLike, seconds: float | None = None,
             ) -> tuple[Playback, NDArray[np.float64], float]:  # fmt: skip
        """:meth:`execute` of no motion at ``x``: a rest of ``seconds`` (default ``settle_time``)."""
        return self.execute(Plan(self.nominal.planner_params, tuple(map(float, x)), ()), 1.0,
                            seconds)  # fmt: skip

    def yaw_rate(self, x: NDArray[np.float64]) -> tuple[NDArray[np.float64], float] | None:
        """Rest at ``x`` twice :data:`YAW_REST`: the estimate at the end (ψ extrapolated from the
        second rest's average, ``YAW_REST / 4`` before it) and the yaw rate [rad/s] from the two
        averages; None (and ``failure``) when a rest's playback failed."""
        a = self.rest(x, YAW_REST)[1]
        b = self.rest(x, YAW_REST)[1] if self.failure is None else None
        if b is None or self.failure is not None:
            return None
        rate = float(wrapped_difference(b, a)[2]) / YAW_REST
        b[2] += rate * YAW_REST / 4.0
        return b, rate

    def measured(self, est: tuple[NDArray[np.float64], float, float] | None,
                 near: NDArray[np.float64]) -> NDArray[np.float64]:  # fmt: skip
        quat, x, y = self.run.estimate() if est is None else est
        ang = contact_angles_from_quaternion(np.asarray(quat)[None], reference=near[None, :3])[0]
        return np.array([ang[0], ang[1], ang[2], x, y])


def steer_receding(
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
    resume: Playback | None = None,
    stall: int | None = None,
    first_step: float | None = None,
) -> FeedbackResult:
    """Steer the MuJoCo plant of ``run`` from ``start`` to ``goal``: plan, track, measure,
    re-plan (see the module docstring).

    Parameters
    ----------
    start, goal : array_like, shape (5,)
    planner : callable
        ``planner(state, target, tol) -> PlanResult``: the scenario's planner and options (with
        the planner's model, possibly wrong).
    nominal : SimRobot
        The controller's robot (time limits, feed-forward, ctrlrange).
    run : PlantRun
        The plant and its faults; reset to ``start`` here.
    options : FeedbackOptions
    gates : GateOptions, optional
        The scenario's bars (``GateOptions.of(scenario.simulation)``; default: the defaults).
        ``tolerance`` is the goal tolerance, every coordinate [rad, m]: the loop runs until its
        estimate is within :data:`GOAL_SHARE` of it; the result judges the true state against
        it. The whole run is judged by the checks and gates of the open loop, with two changes:
        the tracking gate is ``options.tracking_tolerance`` (instead of ``run_tolerance``), and
        the actuator force is measured but not gated (see :func:`_result`).
    planner_tol : float
        The scenario planner's ``tol``; the loop plans with ``min(planner_tol,
        options.correction_tol × tolerance)``.
    timing : TimingOptions
        The time law and margins (the scenario's); ``time_scale`` forces a uniform factor.
    resume : Playback, optional
        The run so far (the real-time loop's, :mod:`~sphere_rotors.simulation.realtime`): the
        plant is not reset, ``start`` is the estimate where it stopped, and the result's run
        begins with ``resume``.
    stall : int, optional
        The stall window (:func:`stalled`; default ``options.stall_plans``; 0: only the plan
        budget ends the loop).
    first_step : float, optional
        The first plan's step caps (default ``options.initial_step``, a probe of the model).
    """
    o = options or FeedbackOptions()
    stall = o.stall_plans if stall is None else stall
    bars = GateOptions() if gates is None else gates
    tolerance = bars.tolerance
    xs, xg = check_state("start", start), check_state("goal", goal)
    # The stall rule's floor: the verdict's bar (the estimate's own error added, on the filter).
    floor = tolerance + (run.goal_margin(xg) if stall else 0.0)
    receding = bool(getattr(planner, "receding", False))
    tol = min(planner_tol, o.correction_tol * tolerance)
    loop = _Loop(nominal, run, o, timing or TimingOptions(), time_scale)
    if resume is None:
        run.reset(xs)
    else:
        loop.playbacks.append(resume)
    x = xs.copy()
    budget = o.step_margin * o.tracking_tolerance
    stretch_bars = _run_bars(bars, o)
    rule = plan_rule = StepRule((o.initial_step if first_step is None else first_step,) * 2)
    plans = 0
    logs: list[StretchLog] = []
    status, message = Status.CONVERGED, Status.CONVERGED.message
    plan: Plan | SplitPlan | None = None
    aimed = xg
    seg, horizon = 0, o.horizon
    # Receding loop: the plant's deviation per unit of planned motion (measured).
    per_motion = DeviationRate.of(budget, o.tracking_tolerance)
    untimed = 0  # receding loop: consecutive stretches that could not be timed
    starts: list[PlanStart] = []  # where every plan began (the stall rule's record)
    # With a hold: the yaw rate (measured once, where the loop first reaches the goal) and ψ at
    # the drift's centre, the plans' goal.
    hold, rate, tested, centre = o.hold_time, 0.0, False, xg
    while True:
        bound = np.full(5, GOAL_SHARE * tolerance)
        if rate:
            bound[2] = max(bound[2] - abs(rate) * hold / 2.0, CENTRE_SHARE * bound[2])
        if (np.abs(wrapped_difference(x, _centred(xg, rate, hold / 2.0))) <= bound).all():
            if hold <= 0.0 or tested:
                break
            rested = loop.yaw_rate(x)
            if rested is None:
                status, message = Status.FAILED, str(loop.failure)
                break
            # The loop goes on from the test's end (the rests' gravity roll corrected, ψ centred)
            x, rate = rested
            tested, plan = True, None
            continue
        if plan is None:
            if rate:  # ψ drifts through the plan's stretch too (about as long as the last)
                ahead = hold / 2.0 + (logs[-1].duration if logs else 0.0)
                centre = _centred(xg, rate, ahead)
            if plans >= o.max_replans:
                status, message = Status.MAX_ITERATIONS, f"plan budget exhausted ({plans} plans)"
                break
            begun = _max_error(x, centre)
            # A plan that moved nothing the goal needs (the rule aimed within the planner's tol):
            # the final correction aims at the goal itself.
            stuck = bool(logs) and logs[-1].step < tol
            # A drift centre bound tighter than the goal's: the plans as much finer.
            fine = tol * min(1.0, float(bound[2]) / (GOAL_SHARE * tolerance))
            towards = (x, centre, nominal.planner_params, fine, stuck)
            fallback = getattr(planner, "steering", None)
            # The final approach (APPROACH), or from where the minimum-time plans swung out of
            # the goal's neighbourhood (:func:`~.stall.swung_out`).
            near = [*(s.error for s in starts if s.receding), begun]
            out = swung_out(near, SWING_NEAR, SWING_PLANS)
            within = _max_error(x, xg) <= APPROACH
            if receding and fallback is not None and (within or out):
                receding, planner = False, fallback
                if not within:  # steps no larger than an approach begun within APPROACH takes
                    # (uncapped, from 0.1-0.2 off at a window of 4, make closed-loop's k × 0.5
                    # broke the tracking gate: 0.316 in ψ)
                    rule = StepRule((min(rule.step[0], APPROACH), min(rule.step[1], APPROACH)),
                                    rule.gain)  # fmt: skip
            # The minimum-time motion needs no step caps (its parts are cut short instead); the
            # measured response still says how far to aim.
            aim = StepRule((math.inf, math.inf), rule.gain) if receding else rule
            # A steering plan, made as the steering loop makes it (to a target within the step
            # caps), when not one part of the last minimum-time plan could be timed from here
            # (the same state gives the same plan), or when the optimiser kept its fallback (a
            # whole steering plan to the goal may hold a heading circle far beyond the budget).
            steer = receding and fallback is not None and untimed > 0
            if not steer:
                aimed, result = _plan_towards(planner, aim, *towards)
                steer = receding and fallback is not None and result.method != "optimal"
            if steer and fallback is not None:  # (steer implies a fallback)
                aimed, result = _plan_towards(fallback, rule, *towards)
            if not result.plan.segments and aimed is not centre:
                # The nearer target was within the plan's coarse tol of here, not the goal
                # (make closed-loop's k × 0.5 on μ 0.5 ended "no motion" 1.06e-3 off in ψ):
                # the goal itself, as a stuck rule aims.
                used = fallback if steer and fallback is not None else planner
                aimed, result = _plan_towards(used, rule, *towards[:-1], True)
            plans += 1
            starts.append(PlanStart(begun, float(result.plan.duration), receding))
            why = stalled(starts, stall, floor)
            if why is not None:
                status, message = Status.FAILED, why
                break
            plan, seg, plan_rule = result.plan, 0, rule
            if result.method == "optimal":  # executed a few parts at a time
                plan = SplitPlan(plan, PART)  # its parts integrated as they are run
            if not plan.segments and rate and _max_error(x, centre) <= tol:
                # Here already, ψ ahead of the drift by the stretch it allowed for: the drift
                # itself takes ψ there while the robot rests that long.
                pb, x, _ = loop.rest(x, logs[-1].duration if logs else None)
                if not pb.ok:
                    status, message = Status.FAILED, str(loop.failure)
                    break
                plan = None
                continue
            if not plan.segments:
                status, message = Status.FAILED, f"plan {plans}: no motion ({result.message})"
                break
        # The stretch: whole segments up to the horizon (plan time), timed as one; a receding
        # loop also stops where the planned motion would deviate beyond the budget.
        j, span = seg + 1, plan.segments[seg].duration
        origin = np.asarray(plan.segments[seg].pieces[0].state(0.0))
        while j < len(plan.segments) and span < horizon:
            if receding and per_motion.exceeds(
                _max_error(plan.segments[j].final_state, origin), budget
            ):
                break
            span += plan.segments[j].duration
            j += 1
        timed = loop.timed(plan, seg, j)
        while loop.failure is not None and receding and j - seg > 1:
            # Parts of a minimum-time plan that cannot be timed from rest as one stretch (cut
            # where the path turns sharply): fewer of them.
            loop.failure, j = None, seg + (j - seg) // 2
            timed = loop.timed(plan, seg, j)
        if loop.failure is not None and receding and untimed < MAX_UNTIMED:
            # Not even its next part: plan again from here rather than give up.
            loop.failure, plan, untimed = None, None, untimed + 1
            continue
        if loop.failure is not None:
            status, message = Status.FAILED, loop.failure
            break
        untimed = 0
        sp, speed = timed  # type: ignore[misc]
        predicted = np.asarray(sp.final_state)
        pb, x, sat = loop.execute(sp, speed)
        if loop.failure is not None:
            status, message = Status.FAILED, loop.failure
            break
        dev = _max_error(x, predicted)
        worst = float(np.abs(wrapped_difference(pb.trace.state, pb.trace.planned)).max())
        logs.append(StretchLog(
            plan=plans - 1, parts=", ".join(f"{g.part} {g.iteration}" for g in sp.segments),
            duration=sp.duration * speed + o.settle_time, predicted=tuple(map(float, predicted)),
            measured=tuple(map(float, x)), deviation=dev, worst=worst,
            step=_max_error(predicted, sp.start), rule=plan_rule, saturated=sat,
        ))  # fmt: skip
        # A gate the verdict applies to the whole run, failed within this stretch (a slip, the
        # friction binding, contact lost, the plan lost): the run has failed; it ends here.
        early = gate_run(pb, run.plant, stretch_bars)
        if not early.passed:
            status = Status.FAILED
            message = f"stretch {len(logs)} (plan {plans}): {'; '.join(early.brief)} {FAIL_FAST}"
            break
        rule = rule.after({g.part for g in sp.segments}, np.asarray(sp.start), predicted, x,
                          worst, budget, RULE_FLOOR * tol)  # fmt: skip
        stale = aimed is not centre and _changed(plan_rule, rule)
        # While the plant follows the plan closely, the stretches grow (fewer rests).
        clean = dev <= CLEAN * o.replan_tolerance
        if receding:
            # Deviation per planned motion: the last one, guarded by the recent worst.
            per_motion = per_motion.after(worst, logs[-1].step, RULE_FLOOR * tol)
            horizon = min(MAX_HORIZON, 2 * horizon) if clean else o.horizon
        else:
            horizon = min(MAX_HORIZON, 2 * horizon) if clean else o.horizon
        if j >= len(plan.segments) or dev > o.replan_tolerance or stale:
            plan = None  # finished, off the plan, or the steps should change: re-plan
        else:
            seg = j
    return replace(
        _result(loop, xs, xg, x, status, message, plans, logs, bars), progress=tuple(starts)
    )


def _plan_towards(planner: Planner, aim: StepRule, x: NDArray[np.float64],
                  goal: NDArray[np.float64], params: RobotParams, tol: float,
                  stuck: bool) -> tuple[NDArray[np.float64], PlanResult]:  # fmt: skip
    """The target ``aim`` chooses from ``x`` (the goal itself when ``stuck``) and ``planner``'s
    plan to it; a plan to a nearer target need not end precisely (its end is measured anyway)."""
    target = goal if stuck else aim.target(x, goal, params, tol)
    far = min(*aim.step, _max_error(x, target))
    return target, planner(x, target, tol if target is goal else max(tol, COARSE * far))


def _centred(goal: NDArray[np.float64], rate: float, ahead: float) -> NDArray[np.float64]:
    """``goal`` with ψ where a yaw ``rate`` [rad/s] must leave it ``ahead`` seconds before it
    reaches ψ_goal (the drift's centre); ``goal`` itself when the rate is 0."""
    if not rate:
        return goal
    g = goal.copy()
    g[2] -= rate * ahead
    return g


def _changed(a: StepRule, b: StepRule) -> bool:
    """The rule's step or a gain moved by :data:`RESCALE` or more."""
    pairs = (*zip(a.step, b.step, strict=True), *zip(a.gain, b.gain, strict=True))
    return any(not 1.0 / RESCALE < q / p < RESCALE for p, q in pairs)


def _run_bars(bars: GateOptions, options: FeedbackOptions) -> GateOptions:
    """The closed loop's gates: the tracking gate at ``tracking_tolerance``, the actuator force
    measured but not gated (see :func:`_result`)."""
    return replace(bars, run_tolerance=options.tracking_tolerance, force_gate=1.0)


def _result(loop: _Loop, xs, xg, x, status, message, plans, logs,
            bars: GateOptions) -> FeedbackResult:  # fmt: skip
    run, o = loop.run, loop.options
    if not loop.playbacks:  # nothing to do: hold the start for the rest time, to have a run
        loop.rest(xs)
    pb = join_playbacks(loop.playbacks)
    plant = run.plant
    # The tracking error is gated at the feedback's tracking_tolerance. The actuator force is
    # measured and reported (actuator_force_max), not gated: in the closed loop a clamp
    # (absorbing a push, say) is a disturbance the feedback corrects, and the error to the goal
    # judges the outcome; open loop, a clamp means the plan was not followed, and there the gate
    # stays. force_gate = 1 says so: the measured force is clamped to the forcerange, so at 1 the
    # gate never fails (it is not a check here).
    checks = check_run(pb, plant, _run_bars(bars, o))
    tolerance = bars.tolerance
    gates = checks.gates
    if not pb.ok and status is not Status.FAILED:
        status, message = Status.FAILED, pb.message
    final = tuple(float(v) for v in pb.trace.state[-1])
    errors = tuple(float(abs(e)) for e in wrapped_difference(final, xg))
    return FeedbackResult(
        status=status, message=message,
        iterations={"plans": plans, "stretches": len(logs)},
        final_state=final, errors=errors, estimate=tuple(map(float, x)),
        tracking_error=gates.max_error, gates=gates, checks=checks, tolerance=tolerance,
        stretches=tuple(logs), trace=pb.trace, playback=pb, estimator=run.estimator_accuracy(),
    )  # fmt: skip
