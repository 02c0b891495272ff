"""The pipeline of one scenario: robot → plan → MuJoCo playback → checks (→ closed loop).

An open-loop run that fails by drifting alone (every other gate passed) is played again with
LQR tracking of the same plan and that run is judged, its correction gated
(``[simulation] track_drift``, ``correction_gate``); the open loop's figures stay in the
result.

The ``[faults]`` of the scenario act on the open loop and the closed loop alike: the plant is
their variant of the robot (:func:`~sphere_rotors.simulation.plant.plant_for`) and the run-time
faults act on every step of both runs.

Data flows one way and nothing here writes files: :func:`run_pipeline` returns a
:class:`PipelineResult` that the scenario script (``play``), the batch validation (``validate``)
and the library's users consume alike, so they run the same steps and the same checks.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from typing import ClassVar

from ..planning.gravity import rest_attitude
from ..planning.gravity_model import GravityModel
from ..planning.methods import plan_by_method, planner_for
from ..planning.optimal.gravity_plan import off_rest_set, plan_with_gravity
from ..planning.params import RobotParams
from ..planning.planner import PLANNER_LABELS, PlanResult
from ..planning.results import Figure, figure_of, figures_dict, figures_under
from ..planning.state import wrapped_difference
from ..planning.status import Verdict
from ..planning.timing.limits import TimeLimits
from ..planning.timing.options import TimingOptions
from ..planning.timing.time_plan import REPORT_POINTS, motion_seconds, time_plan_report
from .checks import CheckReport, check_run
from .closed_loop import Planner, steer_receding
from .com_estimate import OffsetEstimate, estimate_offset
from .hold import HOLD_PART, hold_goal
from .loop_result import FeedbackResult
from .mass_offset import com_offset_of
from .mjcf import ModelError
from .plant import PlantRun, plant_for
from .playback import Playback, play_plan
from .realtime import steer_realtime
from .robot import SimRobot, build_robot
from .scenario import Scenario
from .settings import MODEL_R, GateOptions
from .tracking import play_open_loop, play_tracked

#: Signature of the progress callbacks: ``progress(stage, done, total)``.
Progress = Callable[[str, int, int], None]


def motion_duration(plan: PlanResult, playback: Playback) -> float:
    """Seconds of the motion ``playback`` executed of ``plan`` (:attr:`PipelineResult.motion_duration`)."""
    if playback.time_plan is not None:
        return playback.time_plan.executed_duration
    return plan.duration * playback.time_scale


@dataclass(frozen=True)
class PipelineResult:
    """Everything one run of a scenario produced.

    Attributes
    ----------
    scenario : Scenario
    robot : SimRobot
        The robot, built once: the planner's and the controller's nominal model.
    plan : PlanResult
        The planner's result (planned with ``robot.planner_params``).
    playback : Playback
        The MuJoCo run of the plan that is judged: the open loop, or the tracked run when the
        open loop drifted (``open_loop``).
    checks : CheckReport
        Checks of the playback against the plan and the reduced model (with the series).
    closed_loop : FeedbackResult or None
        The closed-loop run, for scenarios that ask for one.
    timings : dict
        Wall-clock seconds per stage (not reproducible).
    plant : SimRobot or None
        The robot MuJoCo simulated when ``[faults]`` changes it (None: ``robot`` itself).
    open_loop : (Playback, CheckReport) or None
        The open-loop run and its checks when it failed by drifting alone and the plan was
        played again with LQR tracking (``[simulation] track_drift``); None otherwise.
    """

    scenario: Scenario
    robot: SimRobot = field(repr=False)
    plan: PlanResult = field(repr=False)
    playback: Playback = field(repr=False)
    checks: CheckReport = field(repr=False)
    closed_loop: FeedbackResult | None = field(default=None, repr=False)
    timings: dict[str, float] = field(default_factory=dict)
    plant: SimRobot | None = field(default=None, repr=False)
    open_loop: tuple[Playback, CheckReport] | None = field(default=None, repr=False)

    @property
    def motion_duration(self) -> float:
        """Seconds of the executed motion: the plan as MuJoCo played it (its time plan's
        duration, or the plan's own times a given uniform time scale), without the zero-command
        tail the playback simulates after it (the record's ``executed_duration`` includes that
        tail). The motion time of ``play``, ``validate`` and the demo, printed with
        :func:`~sphere_rotors.planning.timing.time_plan.motion_seconds`."""
        return motion_duration(self.plan, self.playback)

    @property
    def tracked(self) -> bool:
        """The judged run is the tracked one (the open loop drifted)."""
        return self.open_loop is not None

    @property
    def closed_loop_passed(self) -> bool | None:
        """The closed loop reached the goal within ``tolerance`` (MuJoCo's true state) with its
        gates passed: tracking error, slip, friction demand (None: no loop)."""
        cl = self.closed_loop
        return None if cl is None else cl.passed

    @property
    def passed(self) -> bool:
        """The verdict: the plan converged and MuJoCo passed the checks; for a closed-loop
        scenario (whose planner model may be deliberately wrong, so the open loop is expected to
        miss), the closed loop reached the goal."""
        if self.closed_loop is not None:
            return bool(self.closed_loop_passed)
        return bool(self.plan.converged and self.checks.passed)

    @property
    def cause(self) -> str:
        """Why the run failed ("" when it passed): what the plan asked of the robot beyond its
        limits, naming the limit, its numbers and when (:attr:`Playback.exceeded_limits`), or a
        plan that did not converge; else the failed checks in short (the symptoms,
        :attr:`symptoms`)."""
        if self.passed:
            return ""
        cl = self.closed_loop
        if cl is not None:
            return "; ".join(cl.reasons)
        plan = (
            [] if self.plan.converged else [f"plan {self.plan.status.value}: {self.plan.message}"]
        )
        limits = [u.sentence() for u in self.playback.exceeded_limits]
        return "; ".join(plan + limits) or "; ".join(self.symptoms)

    @property
    def symptoms(self) -> tuple[str, ...]:
        """The failed checks of the MuJoCo run, one line each (empty when they passed)."""
        return self.checks.brief

    @property
    def verdict(self) -> Verdict:
        return Verdict.PASSED if self.passed else Verdict.FAILED

    @property
    def goal_error(self) -> list[float]:
        """|MuJoCo's final state − goal| per coordinate (ϑ, ψ modulo 2π)."""
        return self._goal_error(self.playback)

    def _goal_error(self, playback: Playback) -> list[float]:
        d = wrapped_difference(playback.final_state, self.scenario.goal)
        return [float(abs(v)) for v in d]

    @property
    def open_loop_reached(self) -> bool:
        """The open loop (the plan played once, on the faulted plant) ended within ``tolerance``
        of the goal in every coordinate with a clean playback: the open-loop figure a
        robustness study sets beside the closed loop's ``passed``."""
        tol = self.scenario.simulation.tolerance
        pb = self.playback if self.open_loop is None else self.open_loop[0]
        return bool(pb.ok and max(self._goal_error(pb)) <= tol)

    @property
    def plan_record(self) -> dict:
        """The plan's figures a run's record keeps (:data:`PlanResult.RECORD`)."""
        return figures_dict(self.plan, figures=PlanResult.RECORD)

    @property
    def open_loop_record(self) -> dict | None:
        """The open loop's verdict and errors, when the plan was played again tracked."""
        if self.open_loop is None:
            return None
        ol = self.open_loop[1]
        return {"passed": ol.passed, "symptoms": list(ol.brief),
                "final_error": list(ol.final_error), "max_error": list(ol.gates.max_error)}  # fmt: skip

    @property
    def time_plan_record(self) -> dict | None:
        """The playback's time plan (its binding series thinned to the report's points)."""
        tp = self.playback.time_plan
        return None if tp is None else time_plan_report(tp, max_points=REPORT_POINTS)

    #: The simulated model's parameters in the record (``model``), and the planner's k.
    MODEL: ClassVar[tuple[Figure, ...]] = (
        *(Figure(key, unit, help, source=f"robot.physical.{key}") for key, unit, help in (
            ("R", "m", "shell radius"), ("M", "kg", "total mass"),
            ("Jzz", "kg m²", "inertia about the vertical axis"),
            ("Jxx", "kg m²", "inertia about a horizontal axis"),
            ("Jr", "kg m²", "rotor axial inertia"), ("k", "1", "inertia ratio k"),
            ("c", "1", "rotor ratio c = Jr / Jxx"))),
        Figure("planner_k", "1", "the planner's k", source="robot.planner_params.k"),
    )  # fmt: skip

    @property
    def model_record(self) -> dict[str, float]:
        """The simulated model's parameters and the planner's k (:data:`MODEL`)."""
        return figures_dict(self, figures=self.MODEL)

    @property
    def faults_record(self) -> dict | None:
        """The faults that differ from nominal (None: a nominal run)."""
        faults = self.scenario.faults
        return None if faults.nominal else faults.changed()

    @property
    def plant_record(self) -> dict[str, float] | None:
        """The faulted plant's R, M, k and c (None: a nominal run)."""
        if self.scenario.faults.nominal:
            return None
        pp = (self.plant or self.robot).physical
        return {"R": pp.R, "M": pp.M, "k": pp.k, "c": pp.c}

    #: The run's record (report.json), in order; the optional parts only when the run has them.
    FIGURES: ClassVar[tuple[Figure, ...]] = (
        Figure("scenario", help="the scenario's name", source="scenario.name"),
        Figure("passed", help="the verdict", in_summary=True),
        Figure("status", help="passed or failed", source="verdict", in_summary=True),
        Figure("cause", help="why the run failed (empty when it passed)", in_summary=True),
        Figure("physically_possible", help="the model's mass distribution exists",
               source="robot.physical.physically_possible", in_summary=True),
        Figure("physical_note", help="why not, when not", source="robot.physical.note"),
        Figure("plan", help="the planner's result", source="plan_record"),
        figure_of(CheckReport, "passed", key="checks_passed", source="checks.passed"),
        *figures_under(CheckReport, "checks", skip=("passed",)),
        Figure("final_state", "rad, m", "MuJoCo's final state", source="playback.final_state",
               in_summary=True),
        Figure("goal_error", "rad, m", "|MuJoCo's final state − goal| per coordinate",
               in_summary=True),
        Figure("open_loop_reached", help="the open loop ended within tolerance of the goal"),
        Figure("playback", help="the MuJoCo run's figures", in_summary=True),
        Figure("executed_duration", "s", "seconds simulated, with the zero-command tail",
               source="playback.executed_duration", in_summary=True),
        Figure("motion_duration", "s", "seconds of the executed motion", in_summary=True),
        Figure("limits", help="what the played commands asked of each limit",
               source="playback.limits"),
        Figure("open_loop", help="the open loop, when the plan was played again tracked",
               source="open_loop_record", optional=True, in_summary=True),
        Figure("time_plan", help="the execution timing", source="time_plan_record",
               optional=True),
        Figure("model", help="the simulated model's parameters", source="model_record"),
        Figure("faults", help="the faults that differ from nominal", source="faults_record",
               optional=True),
        Figure("plant", help="the faulted plant's parameters", source="plant_record",
               optional=True),
        Figure("closed_loop", help="the closed loop, for a scenario that asks for one",
               optional=True, in_summary=True),
    )  # fmt: skip

    def to_dict(self, *, series_points: int = REPORT_POINTS) -> dict:
        """The run as plain data (per-coordinate lists in the order ϑ, ϕ, ψ, x, y): the one
        serialisation of a run, which ``play`` writes as report.json, ``validate`` as its rows
        and a campaign flattens into its Parquet row.

        The verdict, its cause and any physical caveat first, then the plan, the checks' and the
        gates' figures (``reasons`` per check and coordinate, ``symptoms`` in short), MuJoCo's
        final state and its error to the goal, the playback, what it asked of each of the
        robot's limits (``limits``, :class:`~sphere_rotors.planning.timing.demand.LimitUse`), its
        time plan
        (the binding series thinned to ``series_points``; 0 leaves it out), the model's
        parameters and the closed loop. Floats are as computed (NaN included: strict JSON
        writes null).
        """
        rec = figures_dict(self)
        tp = self.playback.time_plan  # in the record when there is one (an optional figure)
        if tp is not None and series_points != REPORT_POINTS:
            rec["time_plan"] = time_plan_report(tp, max_points=series_points)
        return rec


#: The largest known ``[robot] com_offset`` the closed loop takes, in R: the physical campaign's
#: bound (0.5 % of R), measured to reach and hold the goal at 1, 2.5 and 5 mm (R = 1 m) with the
#: plant's offset the planner's (docs/guide/gravity.md, "The closed loop with a known offset").
KNOWN_LOOP_OFFSET = 5e-3


def robot_for(scenario: Scenario) -> SimRobot:
    """The robot of a scenario: its ``[robot]`` k, c, R and friction μ, and its ``[simulation]``
    actuator and planner k error.

    Raises
    ------
    ModelError
        For the hypothetical k = 0, which no mass distribution has (plan it with
        :func:`planner_params` alone), or a variant that cannot be built.
    """
    r, s = scenario.robot, scenario.simulation
    if r.k == 0.0:
        raise ModelError(
            f"scenario {scenario.name!r} has k = 0 (the hypothetical kinematic case): no mass "
            "distribution has it, so there is no MuJoCo model"
        )
    if any(r.com_offset):
        _check_offset_scenario(scenario)
    return build_robot(
        k=r.k, c=r.c, R=r.R, mu=r.mu, actuator=s.actuator,
        planner_k_scale=s.planner_k_scale, com_offset=r.com_offset if any(r.com_offset) else None,
    )  # fmt: skip


def _check_offset_scenario(scenario: Scenario) -> None:
    """A ``[robot] com_offset`` is planned with the gravity model (issue 34) between states at
    rest only, open loop, at the plan's own timing; anything else is refused, naming why."""
    r, s = scenario.robot, scenario.simulation
    for name, state in (("goal", scenario.goal), ("start", scenario.start)):
        if why := off_rest_set(name, state, r.com_offset):
            raise ModelError(why)
    if s.closed_loop:
        _check_offset_loop(scenario)
    _offset_time_scale(r.com_offset, s.time_scale)


def _check_offset_loop(scenario: Scenario) -> None:
    """The closed loop with a known offset: the real-time loop only, up to
    :data:`KNOWN_LOOP_OFFSET` × R (measured, docs/guide/gravity.md "The closed loop with a known
    offset"); anything else is refused, naming why."""
    r = scenario.robot
    if scenario.feedback.loop != "realtime":
        raise ModelError(f"[robot] com_offset = {list(r.com_offset)} m: the stop-and-replan loop "
                         "rests between stretches, and off the offset's rest set a rest is not an "
                         "equilibrium; the closed loop with a known offset needs [feedback] loop = "
                         '"realtime" (its first plan is the gravity plan)')  # fmt: skip
    d = math.sqrt(sum(x * x for x in r.com_offset))
    R = MODEL_R if r.R is None else r.R
    if d > KNOWN_LOOP_OFFSET * R * (1.0 + 1e-9):
        raise ModelError(f"[robot] com_offset = {list(r.com_offset)} m: |d| = {d:.4g} m is beyond "
                         f"{KNOWN_LOOP_OFFSET:g} R, the largest offset the closed loop was measured "
                         "to hold; only the open loop plans it")  # fmt: skip


def _corrector(scenario: Scenario, robot: SimRobot, limits: TimeLimits):
    """A known offset's correction from rest: the gravity plan from the estimate, its (ϑ, ϕ)
    put on the rest set (the LQR takes the tilt's error), to the goal; None if not made."""
    r, params = scenario.robot, robot.planner_params
    model = GravityModel(params, r.com_offset)
    theta, phi = rest_attitude(r.com_offset)
    # The loop's own planner tolerance (steer_realtime's): the goal's, not the open loop's.
    bar = scenario.feedback.correction_tol * GateOptions.of(scenario.simulation).tolerance
    options = replace(scenario.planner, tol=min(scenario.planner.tol, bar))

    def correct(x):
        x0 = (theta, phi, float(x[2]), float(x[3]), float(x[4]))
        try:
            res = plan_by_method(x0, scenario.goal, params, options, limits,
                                 motion=scenario.optimal)  # fmt: skip
            res = plan_with_gravity(res, model, limits, scenario.optimal)
        except (ValueError, RuntimeError):
            return None
        return res if res.converged else None

    return correct


def _offset_time_scale(offset: tuple[float, float, float], scale: float | None) -> None:
    """A time scale other than 1 (or unset) is refused with an offset: gravity acts in real
    time, so the gravity plan is exact at its own timing only (a re-timing would break it)."""
    if scale is not None and scale != 1.0:
        raise ModelError(f"[robot] com_offset = {list(offset)} m: time_scale {scale:g}; a plan "
                         "with an offset is exact at its own timing only (gravity acts in real "
                         "time), so it must be 1 or unset")  # fmt: skip


def plan_scenario(scenario: Scenario, params: RobotParams, limits: TimeLimits | None) -> PlanResult:
    """The scenario's plan (:func:`plan_by_method`), made exact for the gravity model when it
    has a ``[robot] com_offset`` (:func:`~sphere_rotors.planning.optimal.gravity_plan.plan_with_gravity`)."""
    result = plan_by_method(scenario.start, scenario.goal, params, scenario.planner, limits,
                            motion=scenario.optimal)  # fmt: skip
    if any(scenario.robot.com_offset):
        result = plan_with_gravity(result, GravityModel(params, scenario.robot.com_offset), limits,
                                   scenario.optimal)  # fmt: skip
    return result


def planner_params(scenario: Scenario, robot: SimRobot | None = None) -> RobotParams:
    """The parameters a scenario is planned with: the robot's (built if not given), or the
    scenario's own values for the hypothetical k = 0 that no model can have."""
    r = scenario.robot
    if r.k == 0.0:
        return RobotParams(
            R=1.0 if r.R is None else r.R, k=0.0, c=0.1 if r.c is None else r.c,
            source="scenario (hypothetical)",
        )  # fmt: skip
    return (robot or robot_for(scenario)).planner_params


def parameter_note(scenario: Scenario, params: RobotParams) -> str:
    """Where the planner's k, c and R come from, for the user: given in the scenario (or on the
    command line), the MJCF model's, or, for c when only k is given, what it becomes.

    Giving k alone keeps the model's total mass and rotors (their axial inertia Jr), so the
    rotor ratio c = Jr / Jxx follows the new Jxx = M R² k / (k − 1); give c as well to fix it.
    """
    r = scenario.robot
    if params.kinematic:
        return f"{params.label} ({params.source})"

    def src(given: float | None) -> str:
        return "given" if given is not None else "the model's"

    c_note = src(r.c)
    if r.c is None and r.k is not None and params.Jr is not None and params.Jxx is not None:
        c_note = (f"follows from k: the model's rotors Jr = {params.Jr:.4g} kg m² over the new "
                  f"Jxx = {params.Jxx:.4g} kg m²; give c to fix it")  # fmt: skip
    return (f"k = {params.k:.6g} ({src(r.k)}), c = {params.c:.6g} ({c_note}), "
            f"R = {params.R:.6g} m ({src(r.R)})")  # fmt: skip


def plan_line(result: PlanResult) -> str:
    """One line on the plan: its status, motion and what it is made of (the steering
    iterations, or the refined motion and the steering plan it was refined from)."""
    n = len(result.plan.segments)
    its = " + ".join(f"{p.iterations} {p.name}" for p in result.parts if p.iterations)
    made = f"{n} segment{'s' if n != 1 else ''}" + (f" ({its} iterations)" if its else "")
    ref = result.refinement
    if ref is not None and ref.plan is result.plan:
        made = f"1 refined segment (refined from the steering plan of {its or 'no'} iterations)"
    if result.method == "optimal":
        made = f"{n} segment{'s' if n != 1 else ''} of the minimum-time motion"
    return (f"{result.status.value} by {PLANNER_LABELS[result.planner]}: {result.message}; "
            f"{result.duration:.2f} s of motion, {made}")  # fmt: skip


def _offset_from_hold(closed: FeedbackResult, robot: SimRobot,
                      plant: SimRobot) -> OffsetEstimate | None:  # fmt: skip
    """The plant's CoM offset as the hold measured it (the nominal model's view) beside the
    plant's true one; None without a hold."""
    if closed.hold_time <= 0.0:
        return None
    tr = closed.trace
    hold = tr.segment_part[tr.segment] == HOLD_PART
    return estimate_offset(tr, hold, robot.physical, float(-robot.model.opt.gravity[2]),
                           com_offset_of(plant.model))  # fmt: skip


@contextlib.contextmanager
def _timed(timings: dict[str, float], name: str) -> Iterator[None]:
    t0 = time.perf_counter()
    try:
        yield
    finally:
        timings[name] = timings.get(name, 0.0) + time.perf_counter() - t0


def run_pipeline(
    scenario: Scenario,
    *,
    robot: SimRobot | None = None,
    time_scale: float | None = None,
    progress: Progress | None = None,
    log: Callable[[str], None] | None = None,
) -> PipelineResult:
    """Plan ``scenario`` on the reduced model, play the plan in MuJoCo, check it, and steer closed
    loop when the scenario asks for it.

    Parameters
    ----------
    scenario : Scenario
    robot : SimRobot, optional
        The scenario's robot, if already built (:func:`robot_for`).
    time_scale : float, optional
        Playback time scale; default the scenario's ``[simulation] time_scale``, else the smallest
        that fits the robot's limits.
    progress : callable, optional
        ``progress(stage, done, total)`` during the MuJoCo stages (``"playback"``).
    log : callable, optional
        Receives one line per finished stage.
    """
    say = log or (lambda _msg: None)
    timings: dict[str, float] = {}
    sim = scenario.simulation
    timing, gates = TimingOptions.of(sim), GateOptions.of(sim)
    with _timed(timings, "robot"):
        robot = robot or robot_for(scenario)
        plant = plant_for(scenario, robot)
    faults = scenario.faults
    seed = faults.noise_seed(scenario.name)
    say(f"robot     {parameter_note(scenario, robot.planner_params)}")
    limits = robot.time_limits(timing)
    if any(scenario.robot.com_offset):  # the gravity plan is exact at its own timing only
        _offset_time_scale(scenario.robot.com_offset, time_scale)
        time_scale = 1.0
    with _timed(timings, "planning"):
        result = plan_scenario(scenario, robot.planner_params, limits)
    say(f"plan      {plan_line(result)}")

    scale = time_scale if time_scale is not None else sim.time_scale
    step = None if progress is None else (lambda done, total: progress("playback", done, total))
    with _timed(timings, "playback"):
        if faults.nominal:
            playback = play_plan(result.plan, robot, time_scale=scale, progress=step,
                                 timing=timing)  # fmt: skip
        else:  # the same timing, on the faulted plant with the run-time faults
            run = PlantRun(plant, faults, seed, scenario.start, scenario.goal)
            playback = play_open_loop(result.plan, robot, run, time_scale=scale,
                                      timing=timing, progress=step)  # fmt: skip
    tp = playback.time_plan
    law = tp.message if tp is not None else f"uniform time scale {playback.time_scale:g}"
    if tp is None or tp.law != "optimal" or not tp.ok:  # else its message says it
        law += f"; {motion_seconds(motion_duration(result, playback))} s of motion"
    say(f"playback  {playback.status.value}: {playback.message}; {len(playback.trace)} samples, "
        f"{law}")  # fmt: skip

    with _timed(timings, "checks"):
        report = check_run(playback, plant, gates)
    say(f"checks    {'passed' if report.passed else 'failed'}: final error to plan "
        f"{report.max_final_error:.2e}, slip {report.gates.slip_max:.2e} m/s, momentum drift "
        f"{report.momentum_drift:.2e}")  # fmt: skip

    open_loop = None
    if sim.track_drift and not sim.closed_loop and report.drift_only:
        # Every gate but the error to plan passed: MuJoCo realises the plan and the open loop
        # drifted off it (neutrally unstable rolls). The same plan, tracked with LQR.
        with _timed(timings, "playback"):
            run = PlantRun(plant, faults, seed, scenario.start, scenario.goal)
            tracked = play_tracked(result.plan, playback, robot, run, scenario.feedback,
                                   progress=step)  # fmt: skip
        with _timed(timings, "checks"):
            open_loop = (playback, report)
            playback, report = tracked, check_run(tracked, plant, gates)
        say(f"tracked   the open loop drifted (largest error to plan "
            f"{max(open_loop[1].gates.max_error):.2e}); with LQR tracking: "
            f"{'passed' if report.passed else 'failed'}, final error to plan "
            f"{report.max_final_error:.2e}, largest correction {report.gates.correction_max:.2e}"
            " rad/s")  # fmt: skip

    closed = None
    if sim.closed_loop:
        with _timed(timings, "closed loop"):
            planner = planner_for(scenario.planner, robot.planner_params, limits,
                                  scenario.optimal)  # fmt: skip
            plant_run = PlantRun(plant, faults, seed, scenario.start, scenario.goal)
            common = {"gates": gates, "planner_tol": scenario.planner.tol, "timing": timing,
                      "time_scale": scale}  # fmt: skip
            known = any(scenario.robot.com_offset)
            if scenario.feedback.loop == "realtime":

                def planner_with(params: RobotParams) -> Planner:
                    return planner_for(scenario.planner, params, limits, scenario.optimal)

                closed = steer_realtime(scenario.start, scenario.goal, planner, robot, plant_run,
                                        scenario.feedback, motion=scenario.optimal,
                                        planner_with=planner_with,
                                        # a known offset: the gravity plan, exact at its timing
                                        first=result if known else None,
                                        gravity=GravityModel(robot.planner_params,
                                                             scenario.robot.com_offset)
                                        if known else None,
                                        correct=_corrector(scenario, robot, limits)
                                        if known else None,
                                        **common)  # fmt: skip
            else:
                closed = steer_receding(scenario.start, scenario.goal, planner, robot, plant_run,
                                        scenario.feedback, **common)  # fmt: skip
            # Station keeping at the goal, on the same MuJoCo run ([feedback] hold_time).
            closed = hold_goal(closed, scenario.goal, robot, plant_run, scenario.feedback,
                               gates=gates)  # fmt: skip
            # The estimator's accuracy over the whole run (the real-time loop's result is built
            # in a module of its own; the stop loop's already has it), and what a goal test on
            # the estimate adds to the truth's error (the verdict's margin, from the sensors).
            closed = replace(closed, estimator=plant_run.estimator_accuracy(),
                             estimate_margin=plant_run.goal_margin(scenario.goal),
                             # (an unknown offset's, at a level goal: a known one's rest set
                             # hides it, the whole offset being vertical there)
                             com_offset=None if known else _offset_from_hold(closed, robot,
                                                                             plant))  # fmt: skip
        say(f"closed    {closed.status.value}: {closed.message}; {closed.iterations['plans']} "
            f"plans, goal error {max(closed.errors):.2e}, tracking error "
            f"{max(closed.tracking_error):.2e}")  # fmt: skip
        if closed.hold_time > 0:
            say(f"hold      {closed.hold_time:.3g} s at the goal: largest error "
                f"{closed.hold_max_error:.2e}, rotor speed headroom {closed.hold_headroom:.2f}")  # fmt: skip
        if closed.com_offset is not None:
            o = closed.com_offset
            say(f"offset    CoM offset from the hold ({o.estimate[0]:.3e}, {o.estimate[1]:.3e}) m "
                f"(shell frame x, y); the plant's ({o.truth[0]:.3e}, {o.truth[1]:.3e}) m, error "
                f"{o.error:.2e} m")  # fmt: skip
        if closed.estimator is not None:
            e = closed.estimator
            say(f"estimator eskf: error angle RMS {e.attitude_rms:.2e} rad (p99 "
                f"{e.attitude_p99:.2e}), distance RMS {e.position_rms:.2e} m (p99 "
                f"{e.position_p99:.2e}) over {e.samples} estimates; sensors' own "
                f"{e.raw_attitude_rms:.2e} rad, {e.raw_position_rms or math.nan:.2e} m")  # fmt: skip
    return PipelineResult(
        scenario=scenario, robot=robot, plan=result, playback=playback, checks=report,
        closed_loop=closed, timings=timings, plant=None if plant is robot else plant,
        open_loop=open_loop,
    )  # fmt: skip
