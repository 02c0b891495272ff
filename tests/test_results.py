"""The result schema (planning/results.py): every declared result's plain data is its declared
figures, each with a unit and a help, and the keys the files read keep their order."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sphere_rotors.planning.optimal.motion import MotionResult
from sphere_rotors.planning.quality import PlanQuality
from sphere_rotors.planning.results import Figure, Outcome, figure_of, figures_of, plain
from sphere_rotors.planning.status import Status
from sphere_rotors.planning.timing.demand import LimitUse
from sphere_rotors.simulation.closed_loop import FeedbackResult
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


RESULTS = {"gates": _gates, "checks": _checks, "closed loop": _feedback, "optimal": _motion,
           "quality": _quality, "limit use": _limit}  # fmt: skip


def _plain_data(result):
    return result.summary() if isinstance(result, FeedbackResult) else result.to_dict()


@pytest.mark.parametrize("make", RESULTS.values(), ids=list(RESULTS))
def test_a_results_plain_data_is_its_declared_figures(make):
    result = make()
    figures = figures_of(type(result))
    keys = [f.key for f in figures]
    assert len(set(keys)) == len(keys)
    assert all(isinstance(f, Figure) and f.help for f in figures)
    data = _plain_data(result) if not isinstance(result, GateReport) else None
    if data is None:  # the gates have no plain data of their own: read figure by figure
        data = {f.key: f.read(result) for f in figures}
    assert list(data) == keys
    for f in figures:
        value = result
        for name in (f.source or f.key).split("."):
            value = getattr(value, name)
        assert data[f.key] == plain(value) or (isinstance(value, float) and math.isnan(value))
        assert not isinstance(data[f.key], tuple | Status)  # JSON-ready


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
        "momentum_drift", "duration", "steps"]  # fmt: skip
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
