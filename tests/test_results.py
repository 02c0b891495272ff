"""The result schema (planning/results.py): every declared result's plain data is its declared
figures, each with a unit and a help, and the keys the files read keep their order."""

from __future__ import annotations

import dataclasses
import importlib
import json
import math
import pkgutil
from types import SimpleNamespace

import numpy as np
import pytest

import sphere_rotors
from sphere_rotors.batch.rows import COLUMN_UNITS, OUTCOME, outcome_columns
from sphere_rotors.planning.controllability import ControllabilityReport
from sphere_rotors.planning.optimal.motion import MotionResult
from sphere_rotors.planning.params import RobotParams
from sphere_rotors.planning.planner import PartSummary, PlanResult, at_goal
from sphere_rotors.planning.planner_options import PlannerOptions
from sphere_rotors.planning.quality import PlanQuality
from sphere_rotors.planning.refine import RefineResult
from sphere_rotors.planning.results import Figure, Outcome, figure_of, figures_of, plain
from sphere_rotors.planning.status import Status
from sphere_rotors.planning.timing.demand import LimitUse
from sphere_rotors.simulation.attribution import Attribution, GateFailure, Trial
from sphere_rotors.simulation.closed_loop import FeedbackResult
from sphere_rotors.simulation.pipeline import PipelineResult
from sphere_rotors.simulation.playback import Playback
from sphere_rotors.simulation.reports import CheckReport, GateReport

FIVE = (0.1, 0.2, 0.3, 0.4, 0.5)


def _gates() -> GateReport:
    return GateReport(passed=False, reasons=("slip",), max_error=FIVE, slip_max=2e-4,
                      friction_demand_max=0.4, friction_demand_t=1.0, mu=0.8, run_tolerance=1e-3,
                      slip_tolerance=1e-4, friction_gate=0.9, brief=("slip",), drifted=0)  # fmt: skip


def _checks() -> CheckReport:
    return CheckReport(passed=False, reasons=("a", "b"), final_error=FIVE, fidelity_error=FIVE,
                       slip_rms=1e-5, momentum_drift=1e-6, momentum_scale=2.0,
                       realisability_residual=1e-7, tolerance=1e-3, fidelity_tolerance=2e-3,
                       gates=_gates(), brief=("b",))  # fmt: skip


def _feedback() -> FeedbackResult:
    trace = type("T", (), {"t": np.array([0.5, 1.0, 3.25]), "__len__": lambda self: 3})()
    return FeedbackResult(status=Status.CONVERGED, message="ok", final_state=FIVE, errors=FIVE,
                          iterations={"plans": 2, "stretches": 5}, estimate=FIVE,
                          tracking_error=FIVE, gates=_gates(), checks=_checks(), tolerance=1e-2,
                          stretches=(), trace=trace, playback=None)  # type: ignore[arg-type]  # fmt: skip


def _motion() -> MotionResult:
    return MotionResult(status=Status.FALLBACK, method="steering", message="m", plan=None,
                        steering=None, final_state=FIVE, errors=FIVE, duration=math.nan,
                        lower_bound=1.5, turns=0, starts=4, iterations=99, solver_seconds=0.5,
                        plan_seconds=0.7)  # type: ignore[arg-type]  # fmt: skip


def _quality() -> PlanQuality:
    return PlanQuality(rolling_distance=1.0, rotor_effort=2.0, peak_rotor_speed=3.0, duration=4.0,
                       singular_distance=0.5, max_abs_theta=0.1, max_abs_phi=0.2)  # fmt: skip


def _limit() -> LimitUse:
    return LimitUse(limit="torque", pair="x", peak=42.2, at=10.7, allowed=38.0, bound=30.4,
                    first_over=9.9, seconds_over=0.78)  # fmt: skip


def _plan() -> PlanResult:
    return at_goal(np.zeros(5), np.zeros(5), RobotParams(R=1.0, k=2.5, c=0.1), PlannerOptions())


def _part() -> PartSummary:
    return PartSummary.exact("trivial_start", FIVE, 1.5)


def _refine() -> RefineResult:
    return RefineResult(Status.FALLBACK, "no", None, _quality(), _quality(), "rotor_effort", 0.1,
                        0.2, 3, 40, 1)  # type: ignore[arg-type]  # fmt: skip


def _controllability() -> ControllabilityReport:
    return ControllabilityReport(FIVE, False, 5, 5, (2, 3, 5), 3, True)


def _playback() -> Playback:
    trace = type("T", (), {"__len__": lambda self: 11, "state": np.array([FIVE])})()
    return Playback(status=Status.OK, message="", trace=trace, qpos=np.zeros((11, 9)),
                    qvel=np.zeros((11, 8)), time_scale=2.0, dt=5e-4, actuator="intvelocity",
                    rest_height=1.0, demand={}, final_physics_state=np.zeros(3),
                    actuator_demand=0.5)  # type: ignore[arg-type]  # fmt: skip


def _pipeline() -> PipelineResult:
    ns = SimpleNamespace
    physical = ns(physically_possible=True, note="ok", R=1.0, M=2.0, Jzz=0.5, Jxx=0.4, Jr=0.01,
                  k=2.5, c=0.1)  # fmt: skip
    scenario = ns(name="s", goal=FIVE, simulation=ns(tolerance=1e-2), faults=ns(nominal=True))
    return PipelineResult(scenario=scenario, robot=ns(physical=physical,
                          planner_params=ns(k=2.5)), plan=_plan(), playback=_playback(),
                          checks=_checks())  # type: ignore[arg-type]  # fmt: skip


def _trial() -> Trial:
    return Trial("lag", "actuator_lag 30 ms", False, (GateFailure("plan budget", "100 plans"),),
                 12.5)  # fmt: skip


def _attribution() -> Attribution:
    passed = Trial("com_offset", "2.5 mm", True, (), 3.5)
    return Attribution((GateFailure("goal", "ψ 0.3 > 0.001"),), (passed, _trial()), None, 16.0)


RESULTS = {"gates": _gates, "checks": _checks, "closed loop": _feedback, "optimal": _motion,
           "quality": _quality, "limit use": _limit, "plan": _plan, "plan part": _part,
           "refinement": _refine, "controllability": _controllability, "playback": _playback,
           "run": _pipeline, "attribution": _attribution, "attribution trial": _trial}  # fmt: skip


def _plain_data(result):
    """The result's own plain data (``to_dict`` or ``summary``), else its figures as a nested
    result's (:func:`plain`)."""
    for method in ("to_dict", "summary"):
        if hasattr(result, method):
            return getattr(result, method)()
    return plain(result)


@pytest.mark.parametrize("make", RESULTS.values(), ids=list(RESULTS))
def test_a_results_plain_data_is_its_declared_figures(make):
    result = make()
    figures = figures_of(type(result))
    keys = [f.key for f in figures]
    assert len(set(keys)) == len(keys)
    assert all(isinstance(f, Figure) and f.help for f in figures)
    data = _plain_data(result)
    # Every declared figure, in order; an optional one only when the result has it.
    assert list(data) == [f.key for f in figures if not (f.optional and f.value(result) is None)]
    for f in figures:
        if f.key not in data:
            continue
        value = f.value(result)
        assert data[f.key] == plain(value) or (isinstance(value, float) and math.isnan(value))
        assert not isinstance(data[f.key], tuple | Status | np.ndarray)  # JSON-ready
    json.dumps(data)  # plain data all the way down


def _declared_results():
    """Every frozen dataclass of the package with a plain-data method of its own."""
    for info in pkgutil.walk_packages(sphere_rotors.__path__, "sphere_rotors."):
        if info.name.startswith(("sphere_rotors.app.", "sphere_rotors.reproduction.")):
            continue  # front ends and the paper's reproduction: no result of the library
        try:
            module = importlib.import_module(info.name)
        except ImportError:  # an optional extra that is not installed
            continue
        for cls in vars(module).values():
            if (isinstance(cls, type) and cls.__module__ == info.name
                    and dataclasses.is_dataclass(cls)
                    and any(m in vars(cls) for m in ("to_dict", "summary"))):  # fmt: skip
                yield cls


def test_every_result_with_plain_data_declares_its_figures_and_is_covered_here():
    classes = set(_declared_results())
    assert classes, "no result found"
    undeclared = sorted(c.__qualname__ for c in classes if "FIGURES" not in vars(c))
    assert not undeclared, f"results with a hand-written plain data: {undeclared}"
    covered = {type(make()) for make in RESULTS.values()}
    assert classes <= covered, sorted(c.__qualname__ for c in classes - covered)


def test_the_run_records_plan_and_model_are_declared_and_the_rows_units_come_from_there():
    rec = _pipeline().to_dict()
    assert list(rec["plan"]) == [f.key for f in PlanResult.RECORD]
    assert list(rec["model"]) == [f.key for f in PipelineResult.MODEL]
    assert "time_plan" not in rec and "closed_loop" not in rec  # optional: the run has none
    for column in OUTCOME:  # a numeric column's unit: its figure's, its reduction's or its own
        if column.kind in ("float", "int"):
            assert column.figure_unit(), column.name
            assert COLUMN_UNITS[column.name] == column.figure_unit()
    assert COLUMN_UNITS["slip_max"] == figure_of(GateReport, "slip_max").unit
    assert COLUMN_UNITS["model_mu"] == figure_of(GateReport, "mu").unit
    row = outcome_columns(rec, _plan().plan, {})
    assert row["slip_max"] == rec["slip_max"] and row["final_error_psi"] == FIVE[2]
    assert row["plan_converged"] is True and row["goal_position_error"] == math.hypot(
        *rec["goal_error"][3:]
    )
    assert "correction_max" not in row or math.isfinite(row["correction_max"])


def test_the_check_reports_keys_and_order_are_those_the_files_have():
    # report.json, validation rows and the campaign's rows read these keys (c85190e's order).
    assert list(_checks().to_dict()) == [
        "passed", "reasons", "symptoms", "final_error", "max_error", "fidelity_error", "slip_max",
        "slip_rms", "momentum_drift", "momentum_scale", "realisability_residual", "tolerance",
        "fidelity_tolerance", "run_tolerance", "slip_tolerance", "friction_gate", "mu",
        "friction_demand_max", "force_gate", "actuator_force_max", "correction_gate",
        "correction_max", "gates_passed"]  # fmt: skip
    assert list(_feedback().summary()) == [
        "status", "message", "passed", "iterations", "final_state", "goal_error", "estimate",
        "tolerance", "tracking_error", "tracking_tolerance", "gates_passed", "gate_reasons",
        "slip_max", "friction_demand_max", "mu", "actuator_force_max", "fidelity_error",
        "momentum_drift", "duration", "steps", "hold_time", "hold_error", "hold_max_error",
        "hold_headroom", "hold_message", "estimate_margin", "verdict_tolerance"]  # fmt: skip
    assert list(_limit().to_dict()) == [
        "limit", "pair", "peak", "at", "allowed", "bound", "first_over", "seconds_over", "unit",
        "exceeded", "text"]  # fmt: skip
    assert _limit().to_dict()["text"] == _limit().sentence() and _limit().to_dict()["exceeded"]
    fb = _feedback().summary()
    assert fb["duration"] == 2.75 and fb["steps"] == 2 and fb["status"] == "converged"
    assert list(_motion().to_dict(clock=False))[-1] == "iterations"
    assert _motion().to_dict()["plan_seconds"] == 0.7


def test_a_figure_declared_once_serves_two_results():
    assert figure_of(CheckReport, "slip_max") == figure_of(GateReport, "slip_max",
                                                            source="gates.slip_max")  # fmt: skip
    assert figure_of(CheckReport, "slip_max").unit == "m/s"
    with pytest.raises(KeyError, match="no figure 'nope'"):
        figure_of(GateReport, "nope")


def test_the_outcome_base_says_converged_and_the_largest_error():
    o = Outcome(Status.CONVERGED, "ok", FIVE, FIVE)
    assert o.converged and o.final_error == 0.5
    assert not Outcome(Status.FALLBACK, "", FIVE, FIVE).converged
    assert isinstance(_motion(), Outcome) and isinstance(_feedback(), Outcome)
