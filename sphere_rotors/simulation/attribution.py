"""Which fault made a run fail: counterfactual runs with one fault removed at a time (issue 34).

A failed run's cause names the gate that failed (:func:`failed_gates`, from the result's
fields, in the fixed vocabulary :data:`GATES`). :func:`attribute` runs the same scenario again
(the same name, so the same noise seed and draws, :meth:`~sphere_rotors.simulation.faults.
Faults.noise_seed`; the same options) once per fault group of :data:`~sphere_rotors.simulation.
faults.FAULT_GROUPS` that the scenario has, with that group at its defaults, and says which
removals make it pass. When none does, it also runs the scenario without any fault: failing
then too, the planner or the loop fails, not the faults.

The noise streams are separate per source (rotor commands, raw estimate, each sensor): a
removed source leaves the others' draws as they were.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

from ..planning.results import Figure, figures_dict
from ..planning.state import STATE_SYMBOLS, error_scale
from ..planning.status import Status
from .closed_loop import FAIL_FAST
from .faults import FAULT_GROUPS, FaultGroup
from .loop_result import FeedbackResult, RealtimeResult
from .pipeline import PipelineResult, run_pipeline
from .reports import GateReport
from .scenario import Scenario

#: The gates a run fails, in the order a cause lists them: how the run ended first, then the
#: verdict's bars. A closed loop's ending comes from its status; the open loop's from its plan
#: and playback.
GATES: dict[str, str] = {
    "plan budget": "the closed loop spent its plans (or the real-time loop its time)",
    "no progress": "the closed loop stalled: its plans stopped bringing it nearer the goal",
    "timing": "a stretch could not be timed within the robot's limits (friction binds, ...)",
    "no motion": "a plan of the closed loop moved nothing",
    "playback": "a MuJoCo playback failed (unstable, command range, saturated)",
    "stretch gate": "a gate failed within a stretch, with the stretch's own bars (fail fast)",
    "plan": "the open loop's plan did not converge",
    "limits": "the open loop's plan asked more than a limit of the robot",
    "goal": "the true state ended beyond the goal's bar",
    "hold": "the true state left the goal's bar during the hold",
    "tracking": "the error to the plan tracked left the run tolerance",
    "slip": "the contact slipped beyond the slip tolerance",
    "friction": "the measured friction demand exceeded the friction gate × μ",
    "actuator force": "a rotor actuator's force exceeded the force gate",
    "correction": "a tracked run's LQR correction exceeded the correction gate",
    "checks": "the open loop's other checks (final error to plan, fidelity)",
}
#: How the stop loop's message ends when a gate failed within a stretch and ended the run
#: (:func:`~sphere_rotors.simulation.closed_loop.steer_receding`'s fail-fast rule).
#: The trial without any fault (its ``group``).
NOMINAL = "all faults"


@dataclass(frozen=True)
class GateFailure:
    """One failed gate: its name (a key of :data:`GATES`) and its figure (``ψ 0.313 > 0.25``)."""

    gate: str
    figure: str = ""

    def text(self) -> str:
        return f"{self.gate} ({self.figure})" if self.figure else self.gate


def _worst(errors: tuple[float, ...], bars: np.ndarray) -> str:
    """``ψ 0.313 > 0.25``: the coordinate furthest over its bar."""
    e = np.asarray(errors, dtype=float)
    ratio = np.where(np.isnan(e), np.inf, e / bars)
    j = int(np.argmax(ratio))
    return f"{STATE_SYMBOLS[j]} {e[j]:.3g} > {bars[j]:.3g}"


def _gate_failures(g: GateReport, R: float) -> list[GateFailure]:
    out = []
    if g.drifted:
        out.append(GateFailure("tracking", _worst(g.max_error, g.run_tolerance * error_scale(R))))
    if not g.slip_max <= g.slip_tolerance:
        out.append(GateFailure("slip", f"{g.slip_max:.3g} > {g.slip_tolerance:g} m/s"))
    if not g.friction_demand_max <= g.friction_gate * g.mu:
        out.append(GateFailure("friction", f"{g.friction_demand_max:.3g} > "
                                           f"{g.friction_gate * g.mu:.3g}"))  # fmt: skip
    if not g.actuator_force_max <= g.force_gate:
        out.append(GateFailure("actuator force", f"{g.actuator_force_max:.3g} > {g.force_gate:g}"))
    if not (math.isnan(g.correction_max) or g.correction_max <= g.correction_gate):
        out.append(GateFailure("correction", f"{g.correction_max:.3g} > {g.correction_gate:g}"))
    return out


def _loop_ending(cl: FeedbackResult) -> list[GateFailure]:
    """How a loop that did not converge ended. The stop loop's failures carry their kind only in
    their message (its fixed words, :func:`~sphere_rotors.simulation.closed_loop.
    steer_receding`); a gate that ended the run within a stretch is named with the whole run's
    gates."""
    if cl.converged:
        return []
    if cl.status is Status.MAX_ITERATIONS:
        plans = cl.iterations.get("plans")
        what = f"{plans} plan{'s' if plans != 1 else ''}"
        if isinstance(cl, RealtimeResult):  # the real-time loop's budget is time
            what = f"{cl.duration:.3g} s"
        return [GateFailure("plan budget", what)]
    msg = cl.message
    if msg.endswith(FAIL_FAST):  # a gate of the whole run, failed within a stretch: named below
        return [] if not cl.gates.passed else [GateFailure("stretch gate", msg[:60])]
    if msg.startswith("no progress"):
        return [GateFailure("no progress", msg.split(":")[0].removeprefix("no progress ").strip())]
    if ": time plan " in msg:
        # "...: time plan no timing of the path satisfies the robot's limits: friction binds"
        return [GateFailure("timing", msg.rsplit(": ", 1)[-1][:60])]
    if "no motion" in msg:
        return [GateFailure("no motion")]
    return [GateFailure("playback", msg[:60])]


def failed_gates(result: PipelineResult) -> tuple[GateFailure, ...]:
    """The gates ``result`` failed, in :data:`GATES`' order (empty: it passed), from its fields;
    a gate that ended the closed loop within a stretch (fail fast) comes before the goal.

    A closed loop is judged by its own result (its ending, the true error to the goal and
    during the hold against its verdict's bar, its gates over the whole run); an open loop by
    its plan, what it asked of the limits and its checks.
    """
    if result.passed:
        return ()
    R = result.robot.params.R
    cl = result.closed_loop
    if cl is not None:
        ending, goal = _loop_ending(cl), []
        bar = np.full(len(STATE_SYMBOLS), cl.verdict_tolerance)
        if not max(cl.errors) <= cl.verdict_tolerance:
            goal.append(GateFailure("goal", _worst(tuple(cl.errors), bar)))
        if cl.hold_time > 0.0 and not cl.hold_max_error <= cl.verdict_tolerance:
            goal.append(GateFailure("hold", _worst(tuple(cl.hold_error), bar)))
        gates = _gate_failures(cl.gates, R)
        if cl.message.endswith(FAIL_FAST):  # the gate ended the run, off its goal: it first
            return tuple(ending + gates + goal)
        return tuple(ending + goal + gates)
    out = [] if result.plan.converged else [GateFailure("plan", result.plan.status.value)]
    out += [GateFailure("limits", u.sentence()[:60]) for u in result.playback.exceeded_limits]
    if not result.playback.ok:
        out.append(GateFailure("playback", result.playback.status.value))
    gates = _gate_failures(result.checks.gates, R)
    if not gates and not result.checks.passed:
        gates = [GateFailure("checks", "; ".join(result.checks.brief)[:60])]
    return tuple(out + gates)


@dataclass(frozen=True)
class Trial:
    """One counterfactual run: the scenario without ``group`` (a :data:`~sphere_rotors.simulation.
    faults.FAULT_GROUPS` name, or :data:`NOMINAL` for every fault at once).

    Attributes
    ----------
    group, level : str
        What was removed, and its level in the scenario (``3.6 mm``).
    passed : bool
        The run without it passed the same verdict.
    gates : tuple of GateFailure
        The gates that still failed without it.
    cpu_seconds : float
    """

    group: str
    level: str
    passed: bool
    gates: tuple[GateFailure, ...]
    cpu_seconds: float

    def text(self) -> str:
        return f"{self.group} ({self.level})" if self.level else self.group

    @property
    def gate_texts(self) -> tuple[str, ...]:
        return tuple(g.text() for g in self.gates)

    FIGURES: ClassVar[tuple[Figure, ...]] = (
        Figure("group", help="the fault group removed (all faults: every one)"),
        Figure("level", help="its level in the scenario"),
        Figure("passed", help="the run without it passed"),
        Figure("gates", help="the gates that still failed without it", source="gate_texts"),
        Figure("cpu_seconds", "s", "CPU seconds of the run", clock=True),
    )  # fmt: skip

    def to_dict(self, *, clock: bool = True) -> dict:
        """The trial's figures (``clock=False``: without its CPU seconds)."""
        return figures_dict(self, clock=clock)


@dataclass(frozen=True)
class Attribution:
    """Which faults a failed run's failure needs (:func:`attribute`).

    Attributes
    ----------
    gates : tuple of GateFailure
        The gates the run failed (:func:`failed_gates`); the first is its cause's head.
    trials : tuple of Trial
        One per fault group the scenario has, in :data:`~sphere_rotors.simulation.faults.
        FAULT_GROUPS`' order.
    nominal : Trial or None
        Every fault removed at once, run when no single removal passed (None otherwise).
    cpu_seconds : float
        CPU seconds of the trials (the failed run itself not included).
    """

    gates: tuple[GateFailure, ...]
    trials: tuple[Trial, ...]
    nominal: Trial | None = None
    cpu_seconds: float = 0.0

    @property
    def gate(self) -> str:
        """The first failed gate's name ("" : none)."""
        return self.gates[0].gate if self.gates else ""

    @property
    def culprits(self) -> tuple[str, ...]:
        """The groups without which the run passes."""
        return tuple(t.group for t in self.trials if t.passed)

    def line(self) -> str:
        """One line: ``tracking (ψ 0.313 > 0.25), + goal; passes without: com_offset (3.6 mm);
        still fails without: lag (23 ms), sensors (attitude 2°)``."""
        head = self.gates[0].text() if self.gates else "no gate failed"
        if len(self.gates) > 1:
            head += ", + " + ", ".join(g.gate for g in self.gates[1:])
        passing = [t.text() for t in self.trials if t.passed]
        failing = [t.text() for t in self.trials if not t.passed]
        parts = [head]
        if passing:
            parts.append("passes without: " + ", ".join(passing))
            if failing:
                parts.append("still fails without: " + ", ".join(failing))
        else:
            parts.append("no single fault: still fails without each of " + ", ".join(failing))
        if self.nominal is not None:
            n = self.nominal
            parts.append("without every fault: passes (the faults together)" if n.passed else
                         "fails without any fault too (" + (n.gates[0].text() if n.gates else "")
                         + "): the planner or the loop, not the faults")  # fmt: skip
        return "; ".join(parts)

    @property
    def gate_texts(self) -> tuple[str, ...]:
        return tuple(g.text() for g in self.gates)

    FIGURES: ClassVar[tuple[Figure, ...]] = (
        Figure("line", help="the attribution in one line", source="line()"),
        Figure("gate", help="the first gate the run failed"),
        Figure("gates", help="every gate the run failed, with its figure", source="gate_texts"),
        Figure("passes_without", help="the fault groups without which it passes",
               source="culprits"),
        Figure("trials", help="one run per fault group, that group removed"),
        Figure("nominal", help="the run without any fault (when no single removal passed)",
               optional=True),
        Figure("cpu_seconds", "s", "CPU seconds of the trials", clock=True),
    )  # fmt: skip

    def to_dict(self, *, clock: bool = True) -> dict:
        """The attribution as plain data (``play``'s record and a campaign row's ``attribution``
        columns); ``clock=False``: without CPU seconds, so that a record stays reproducible."""
        out = figures_dict(self, clock=clock)
        if not clock:
            out["trials"] = [t.to_dict(clock=False) for t in self.trials]
            if self.nominal is not None:
                out["nominal"] = self.nominal.to_dict(clock=False)
        return out


class AttributionError(ValueError):
    """Nothing to attribute: the scenario has no fault, or its run passed."""


def fault_groups(scenario: Scenario) -> tuple[FaultGroup, ...]:
    """The fault groups ``scenario`` has (:meth:`FaultGroup.active`)."""
    return tuple(g for g in FAULT_GROUPS if g.active(scenario))


def check_attributable(scenario: Scenario) -> tuple[FaultGroup, ...]:
    """The scenario's fault groups, or :class:`AttributionError` when it has none."""
    groups = fault_groups(scenario)
    if not groups:
        raise AttributionError(
            f"scenario {scenario.name!r} has no fault to remove (its [faults] are the defaults "
            "and its floor is the model's): there is nothing to attribute"
        )
    return groups


def _trial(scenario: Scenario, group: str, level: str, time_scale: float | None) -> Trial:
    cpu = time.process_time()
    run = run_pipeline(scenario, time_scale=time_scale)
    return Trial(group, level, run.passed, failed_gates(run), time.process_time() - cpu)


def attribute(
    scenario: Scenario,
    result: PipelineResult | None = None,
    *,
    time_scale: float | None = None,
    log: Callable[[str], None] | None = None,
) -> Attribution:
    """The faults a failed run of ``scenario`` needs to fail: one run per fault group it has,
    that group at its defaults, and when none of them passes, one without any fault.

    Parameters
    ----------
    scenario : Scenario
    result : PipelineResult, optional
        Its run, if already made (else it is run here).
    time_scale : float, optional
        The playback time scale the run used (``play --time-scale``).
    log : callable, optional
        One line per trial.

    Raises
    ------
    AttributionError
        The scenario has no fault, or its run passed.
    """
    say = log or (lambda _m: None)
    groups = check_attributable(scenario)
    if result is None:
        result = run_pipeline(scenario, time_scale=time_scale)
    if result.passed:
        raise AttributionError(f"scenario {scenario.name!r} passed: there is no failure to "
                               "attribute")  # fmt: skip
    R = (result.plant or result.robot).physical.R
    trials = []
    for g in groups:
        t = _trial(g.removed(scenario), g.name, g.level(scenario, R), time_scale)
        say(f"without   {t.text()}: {'passed' if t.passed else 'failed'}"
            + ("" if t.passed else f" ({', '.join(x.gate for x in t.gates)})")
            + f"; {t.cpu_seconds:.1f} s CPU")  # fmt: skip
        trials.append(t)
    nominal = None
    if len(trials) == 1 and not trials[0].passed:  # its one fault removed is the nominal run
        nominal = replace(trials[0], group=NOMINAL, level="")
    elif not any(t.passed for t in trials):
        clean = scenario
        for g in groups:
            clean = g.removed(clean)
        nominal = _trial(clean, NOMINAL, "", time_scale)
        say(f"without   every fault: {'passed' if nominal.passed else 'failed'}; "
            f"{nominal.cpu_seconds:.1f} s CPU")  # fmt: skip
    cpu = sum(t.cpu_seconds for t in trials) + (
        nominal.cpu_seconds if nominal is not None and len(trials) > 1 else 0.0
    )
    return Attribution(failed_gates(result), tuple(trials), nominal, cpu)
