"""The closed loop's result, shared by the real-time loop (:mod:`~sphere_rotors.simulation.
realtime`) and the stop-and-replan loop (:mod:`~sphere_rotors.simulation.closed_loop`).

State order (ϑ, ϕ, ψ, x, y); errors in ϑ and ψ modulo 2π.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

import numpy as np

from ..estimation.run import AccuracyReport
from ..planning.results import Figure, Outcome, figure_of, figures_dict
from ..planning.state import STATE_SYMBOLS
from .com_estimate import OffsetEstimate
from .playback import Playback
from .reports import CheckReport, GateReport
from .trace import Trace


@dataclass(frozen=True)
class FeedbackResult(Outcome):
    """Outcome of the closed loop (:func:`~sphere_rotors.simulation.realtime.steer_realtime` or
    :func:`~sphere_rotors.simulation.closed_loop.steer_receding`) (:meth:`summary`: its :data:`FIGURES`;
    the real-time loop's is a :class:`RealtimeResult`).

    Attributes
    ----------
    status : Status
        ``CONVERGED`` (the measured state reached the goal tolerance), ``MAX_ITERATIONS`` (plan
        budget or step fraction exhausted) or ``FAILED`` (a playback or a time plan failed; the
        message says which).
    message : str
    iterations : dict
        ``plans`` and ``stretches``.
    final_state, errors : tuple
        MuJoCo's true state at the end, and the **error to the goal** |final_state − goal| per
        coordinate (ϑ, ψ modulo 2π).
    estimate : tuple
        What the loop measured at the end (its estimate).
    tracking_error : tuple
        Largest |MuJoCo − plan being tracked| per coordinate over the run: the tracking error
        the controller was asked to hold (``tracking_tolerance``).
    gates : GateReport
        Tracking error within ``tracking_tolerance`` at every sample, slip, measured friction
        demand (:func:`~sphere_rotors.simulation.checks.gate_run` on the whole closed-loop run).
    checks : CheckReport
        The other figures of the run (fidelity, momentum drift, realisability residual).
    tolerance : float
        The goal tolerance of the loop's goal test, on its estimate.
    stretches : tuple of StretchLog
        The stop-and-replan loop's stretches (empty for the real-time loop).
    trace, playback : Trace, Playback
        The whole run (``planned``: the plan tracked at each sample), as one playback too.
    time_scale : float
        NaN (each stretch is timed on its own).
    estimator : AccuracyReport or None
        With ``[faults] estimator = "eskf"``: every estimate the loop was handed against
        MuJoCo's truth at that moment (RMS and 99th percentile error angle and distance, the
        sensors' own, and the goal-test tolerance that follows); None on the raw path.
    hold_time : float
        Seconds the robot kept station at the goal after the loop converged
        (:func:`~sphere_rotors.simulation.hold.hold_goal`; 0: no hold). ``trace``, ``playback``,
        ``gates`` and ``checks`` cover the hold; ``final_state``, ``errors`` and ``estimate``
        are the loop's, where it converged.
    hold_error : tuple
        Largest |MuJoCo − goal| per coordinate during the hold (true state, ϑ, ψ modulo 2π;
        NaN: no hold, or its playback failed).
    hold_headroom : float
        Rotor speed headroom at the end of the hold: 1 − max |q̇| / ctrlrange (0: a rotor at
        its speed limit can no longer balance a gravity torque, :mod:`~sphere_rotors.planning.
        gravity`).
    hold_message : str
        Why the hold's playback failed ("": it did not).
    estimate_margin : float
        What a goal test on the filter's estimate adds to the true error, known before the run
        from the sensor levels (:func:`~sphere_rotors.simulation.sensing.goal_margin`; 0 on the
        raw path): the truth is judged at :attr:`verdict_tolerance`.
    com_offset : OffsetEstimate or None
        With a hold: the centre-of-mass offset estimated from it, beside the plant's true one
        (:mod:`~sphere_rotors.simulation.com_estimate`); None without a hold.
    progress : tuple of PlanStart
        Where each of the stop-and-replan loop's plans began, in order: the error to the goal,
        the plan's duration and the loop's phase
        (:class:`~sphere_rotors.simulation.stall.PlanStart`; empty for the real-time
        loop's own plans).
    """

    iterations: dict
    estimate: tuple[float, ...]
    tracking_error: tuple[float, ...]
    gates: GateReport = field(repr=False)
    checks: CheckReport = field(repr=False)
    tolerance: float
    stretches: tuple = field(repr=False)
    trace: Trace = field(repr=False)
    playback: Playback = field(repr=False)
    time_scale: float = math.nan
    estimator: AccuracyReport | None = field(default=None, repr=False)
    hold_time: float = 0.0
    hold_error: tuple[float, ...] = (math.nan,) * len(STATE_SYMBOLS)
    hold_headroom: float = math.nan
    hold_message: str = ""
    estimate_margin: float = 0.0
    com_offset: OffsetEstimate | None = field(default=None, repr=False)
    progress: tuple = field(default=(), repr=False)

    @property
    def verdict_tolerance(self) -> float:
        """The bar of the true state's error to the goal: the goal tolerance plus what the
        estimate adds (:attr:`estimate_margin`); the goal tolerance itself on the raw path."""
        return self.tolerance + self.estimate_margin

    @property
    def passed(self) -> bool:
        """Converged, within :attr:`verdict_tolerance` of the goal (true state), every gate
        passed (over the hold too) and, with a hold, within it throughout the hold."""
        tol = self.verdict_tolerance
        held = self.hold_time == 0.0 or self.hold_max_error <= tol
        return bool(self.converged and max(self.errors) <= tol and self.gates.passed and held)

    @property
    def hold_max_error(self) -> float:
        """Largest error to the goal during the hold, every coordinate (NaN: no hold)."""
        e = np.asarray(self.hold_error, dtype=float)
        return float(e.max()) if not np.isnan(e).any() else math.nan

    @property
    def duration(self) -> float:
        return float(self.trace.t[-1] - self.trace.t[0])

    @property
    def motion_duration(self) -> float:
        """Seconds of the loop itself: :attr:`duration` less the hold."""
        return self.duration - self.hold_time

    @property
    def steps(self) -> int:
        return len(self.trace) - 1

    #: The closed loop's figures, for reports and validation rows.
    FIGURES: ClassVar[tuple[Figure, ...]] = (
        Figure("status", help="how the loop ended"), Figure("message", help="why"),
        figure_of(GateReport, "passed", help="the goal reached within tolerance, gates passed"),
        Figure("iterations", help="plans made and stretches executed"),
        Figure("final_state", "rad, m", "MuJoCo's true state at the end"),
        Figure("goal_error", "rad, m", "error to the goal per coordinate", source="errors"),
        Figure("estimate", "rad, m", "the loop's estimate of the state at the end"),
        Figure("tolerance", "rad, m", "goal tolerance of the loop's estimate, every coordinate"),
        Figure("tracking_error", "rad, m", "largest |MuJoCo − plan tracked| per coordinate"),
        figure_of(GateReport, "run_tolerance", key="tracking_tolerance",
                  source="gates.run_tolerance", help="bar of the tracking error"),
        *(figure_of(GateReport, k, key=key, source=f"gates.{k}") for k, key in (
            ("passed", "gates_passed"), ("reasons", "gate_reasons"))),
        *(figure_of(GateReport, k, source=f"gates.{k}") for k in (
            "slip_max", "friction_demand_max", "mu", "actuator_force_max")),
        *(figure_of(CheckReport, k, source=f"checks.{k}") for k in ("fidelity_error",
                                                                    "fidelity_model",
                                                                    "momentum_drift",
                                                                    "momentum_model")),
        Figure("duration", "s", "seconds of the whole run"),
        Figure("steps", "steps", "control steps of the whole run"),
        Figure("estimator", "", "the filter's estimates against the truth (estimator = eskf)",
               optional=True),
        Figure("hold_time", "s", "station keeping at the goal after convergence"),
        Figure("hold_error", "rad, m", "largest error to the goal during the hold"),
        Figure("hold_max_error", "rad, m", "largest error to the goal during the hold, every "
               "coordinate"),
        Figure("hold_headroom", "1", "1 − max |rotor speed| / ctrlrange at the end of the hold"),
        Figure("hold_message", help="why the hold's playback failed"),
        Figure("estimate_margin", "rad, m", "what the estimate adds to the true error (p99 at "
               "rest at the sensors' levels; 0: raw path)"),
        Figure("verdict_tolerance", "rad, m", "bar of the true error to the goal: tolerance + "
               "estimate_margin"),
        Figure("com_offset", "", "CoM offset estimated from the hold, and the truth (a hold)",
               optional=True),
    )  # fmt: skip

    def summary(self) -> dict:
        """The closed loop's figures (:data:`FIGURES`), JSON-ready."""
        return figures_dict(self)

    @property
    def reasons(self) -> tuple[str, ...]:
        """Why not passed (empty when passed)."""
        out = [] if self.converged else [f"closed loop {self.status.value}: {self.message}"]
        tol = self.verdict_tolerance
        bar = (f"tolerance {tol:g}" if self.estimate_margin == 0.0 else
               f"tolerance {self.tolerance:g} + estimate margin {self.estimate_margin:.3g}")  # fmt: skip
        for name, e in zip(STATE_SYMBOLS, self.errors, strict=True):
            if not e <= tol:
                out.append(f"error to the goal in {name} {e:.3g} > {bar}")
        if self.hold_time > 0.0:
            if self.hold_message:
                out.append(f"hold: {self.hold_message}")
            for name, e in zip(STATE_SYMBOLS, self.hold_error, strict=True):
                if not e <= tol:
                    out.append(f"hold: error to the goal in {name} up to {e:.3g} > {bar} "
                               f"during the {self.hold_time:g} s hold")  # fmt: skip
        return (*out, *self.gates.reasons)


@dataclass(frozen=True)
class RealtimeResult(FeedbackResult):
    """Outcome of :func:`~sphere_rotors.simulation.realtime.steer_realtime`: the closed loop's
    figures and the real-time controller's (:data:`FIGURES`).

    Attributes
    ----------
    loop : str
        ``realtime`` (``[feedback] loop``).
    replans : tuple of ReplanRecord
        The real-time loop's re-plans (measurement time, compute time, iterations, overrun,
        taken), in order.
    controller_cpu : float
        CPU seconds of the controller during the motion (every ``step``: feedback and re-plans).
    plan_cpu : float
        CPU seconds of the first plan (from rest, before the robot moves).
    open_loop_time : float
        Executed time of the open-loop minimum-time plan for the same start and goal (its time
        plan) [s].
    budget : float
        The compute budget of one re-plan [CPU s].
    corrections : int
        Plans made from rest at the end (the robot stopped short of the goal): the final
        approach's (the stop-and-replan loop's, from where the real-time loop stopped).
    fallback : str
        Why the controller braked to rest in mid-motion and handed over to the stop-and-replan
        loop ("": it did not).
    """

    loop: str = "realtime"
    replans: tuple = field(default=(), repr=False)
    controller_cpu: float = math.nan
    plan_cpu: float = math.nan
    open_loop_time: float = math.nan
    budget: float = math.nan
    corrections: int = 0
    fallback: str = ""

    @classmethod
    def of(cls, base: FeedbackResult, **extra: Any) -> RealtimeResult:
        """``base``'s fields with ``extra`` (a stop loop's result made a real-time one)."""
        return cls(**{f.name: getattr(base, f.name) for f in fields(FeedbackResult)} | extra)

    def _replan_cpu(self, q: float) -> float:
        cpu = [r.cpu_seconds for r in self.replans]
        return 1e3 * float(np.percentile(cpu, q)) if cpu else math.nan

    @property
    def replan_ms_median(self) -> float:
        return self._replan_cpu(50)

    @property
    def replan_ms_p99(self) -> float:
        return self._replan_cpu(99)

    @property
    def replan_iterations_median(self) -> float:
        its = [r.iterations for r in self.replans]
        return float(np.median(its)) if its else math.nan

    @property
    def overruns(self) -> int:
        return sum(r.overrun for r in self.replans)

    @property
    def late(self) -> int:
        """Re-plans whose measured CPU exceeded the budget (with ``replan_iterations`` they are
        taken all the same: on this machine they would have come late)."""
        if math.isnan(self.budget):
            return 0
        return sum(r.cpu_seconds > self.budget for r in self.replans)

    @property
    def realtime_factor(self) -> float:
        """Controller CPU / executed motion time (≤ 1: it keeps up with the robot on one core)."""
        motion = self.motion_duration
        return self.controller_cpu / motion if motion > 0 else math.nan

    @property
    def time_ratio(self) -> float:
        """Executed time / the open-loop minimum time for the same start and goal."""
        ol = self.open_loop_time
        return self.motion_duration / ol if ol > 0 else math.nan

    @property
    def replan_log(self) -> list[dict]:
        """Each re-plan as plain data (times [s], cpu [ms])."""
        return [{"time": r.time, "effective": r.effective, "status": r.status.value,
                 "cpu_ms": 1e3 * r.cpu_seconds, "iterations": r.iterations, "warm": r.warm,
                 "taken": r.taken, "correction": r.correction, "message": r.message}
                for r in self.replans]  # fmt: skip

    FIGURES: ClassVar[tuple[Figure, ...]] = (
        *FeedbackResult.FIGURES,
        Figure("loop", help="the real-time loop or the stop-and-replan loop"),
        Figure("replans", "", "re-plans: times, CPU ms, iterations, status",
               source="replan_log", clock=True),
        Figure("replan_ms_median", "ms", "median compute time of a re-plan", clock=True),
        Figure("replan_ms_p99", "ms", "99th percentile compute time of a re-plan", clock=True),
        Figure("replan_iterations_median", "iterations", "median solver iterations of a re-plan",
               clock=True),
        Figure("overruns", "re-plans", "re-plans over the compute budget (plan not taken)",
               clock=True),
        Figure("late", "re-plans", "re-plans whose measured CPU exceeded the budget",
               clock=True),
        Figure("budget", "CPU s", "compute budget of one re-plan"),
        Figure("controller_cpu", "CPU s", "controller CPU during the motion", clock=True),
        Figure("plan_cpu", "CPU s", "CPU of the first plan, before the motion", clock=True),
        Figure("realtime_factor", "1", "controller CPU / executed motion time (the hold left out)",
               clock=True),
        Figure("open_loop_time", "s", "open-loop minimum time, same start and goal"),
        Figure("time_ratio", "1", "executed time (the hold left out) / open-loop minimum time"),
        Figure("corrections", "plans", "plans from rest at the end (final approach)"),
        Figure("fallback", help="why the controller braked and handed over mid-motion"),
    )  # fmt: skip
