"""An open loop that fails by drifting alone is played again with LQR tracking of the same plan
(``[simulation] track_drift``, on by default), and that run is judged with its correction gated
(``correction_gate``): a 100 m roll that drifts 2.5e-3 open loop passes tracked with corrections
of 2e-5 rad/s, while a planner whose k is 1 % wrong still fails, on the correction it needs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sphere_rotors.app.scenario_files import parse_scenario
from sphere_rotors.simulation.pipeline import run_pipeline

#: The benchmark's pair L100_k10_0 (``bench_motion.py``, first draw of seed 16).
START_100 = [-0.8678204323722403, -1.0557652915816316, -0.24994636238997536, 0.0, 0.0]
GOAL_100 = [0.4495567624633505, 1.1722367234875641, -1.5455202706477684, 58.70149304436138,
            80.95761060186246]  # fmt: skip
#: A short motion (0.5 m, 2.2 s).
START = [0.3, -0.2, 0.5, 0.4, -0.3]
GOAL = [0.0, 0.0, 0.0, 0.0, 0.0]


def pipeline(start, goal, robot=None, **simulation):
    data = {"name": "drift", "start": start, "goal": goal, "simulation": simulation}
    if robot:
        data["robot"] = robot
    return run_pipeline(parse_scenario(data))


@pytest.mark.slow
def test_a_100_m_roll_that_drifts_open_loop_passes_tracked():
    run = pipeline(START_100, GOAL_100, robot={"k": 10.0})
    assert run.plan.method == "optimal"
    assert run.tracked
    playback, open_loop = run.open_loop
    assert playback.correction is None  # the open loop: nothing corrected
    assert not open_loop.passed and open_loop.drift_only
    assert max(open_loop.gates.max_error) > 1e-3  # 2.5e-3 when measured
    assert max(open_loop.fidelity_error) < 1e-3  # MuJoCo realises the plan: it drifted
    assert run.passed, run.checks.reasons
    assert 0.0 < run.checks.gates.correction_max < 1e-4  # 2.2e-5 rad/s when measured
    assert max(run.checks.gates.max_error) < 1e-4
    rec = json.loads(json.dumps(run.to_dict(series_points=0)))
    assert rec["playback"]["tracked"] is True
    assert rec["open_loop"]["passed"] is False
    assert max(rec["open_loop"]["max_error"]) == pytest.approx(max(open_loop.gates.max_error))
    assert rec["correction_max"] == run.checks.gates.correction_max
    assert not run.open_loop_reached  # the open loop's own goal error, not the tracked run's


@pytest.fixture(scope="module")
def wrong_k():
    """A planner whose k is 1 % too large: the open loop drifts 1.6e-2 off its plan."""
    return pipeline(START, GOAL, planner_k_scale=1.01)


@pytest.mark.slow
def test_the_tracking_does_not_hide_a_wrong_model(wrong_k):
    assert wrong_k.tracked
    assert wrong_k.open_loop[1].drift_only
    assert not wrong_k.passed
    gates = wrong_k.checks.gates
    assert gates.correction_max > 10 * gates.correction_gate  # 0.2 rad/s when measured
    assert "feedback correction" in wrong_k.cause


def test_without_track_drift_the_open_loop_is_judged(wrong_k):
    run = pipeline(START, GOAL, planner_k_scale=1.01, track_drift=False)
    assert not run.tracked and run.open_loop is None
    assert run.playback.correction is None
    assert not run.passed
    assert (
        run.checks.gates.max_error == wrong_k.open_loop[1].gates.max_error
    )  # the same open-loop run
    assert "open_loop" not in run.to_dict(series_points=0)


@pytest.mark.slow
def test_a_run_that_fails_another_gate_is_not_tracked():
    # The same drift, and the force gate below the time plan's 0.8 force margin.
    run = pipeline(START, GOAL, planner_k_scale=1.01, force_gate=0.5)
    assert not run.tracked
    assert not run.checks.drift_only
    assert any("actuator force" in r for r in run.checks.reasons)


def test_a_passing_open_loop_is_not_tracked():
    run = pipeline(START, GOAL)
    assert run.passed and not run.tracked and run.playback.correction is None
    assert not run.checks.drift_only


def test_the_report_shows_the_open_loop_and_the_correction_gate(wrong_k):
    from sphere_rotors.app.report import fmt, report_markdown

    rec = json.loads(json.dumps(wrong_k.to_dict(series_points=0)))
    text = report_markdown(rec, "drift")
    assert "## Open loop" in text and "## Other" not in text
    assert "LQR correction" in text
    psi = wrong_k.open_loop[1].gates.max_error[
        2
    ]  # the open loop's own error, not the tracked run's
    assert fmt(psi) in text.split("## Open loop")[1]


def test_the_validation_table_says_the_run_was_tracked(wrong_k):
    from sphere_rotors.batch.validation import result_row, table

    row = json.loads(json.dumps(result_row(wrong_k)))
    text = table([row])
    assert "(tracked; open loop " in text
    assert "open_loop" in row and row["playback"]["tracked"] is True


def test_the_campaign_report_counts_the_tracked_cases():
    import pyarrow as pa

    from sphere_rotors.batch.report import report_markdown, summary
    from sphere_rotors.batch.rows import arrow_schema, finish_row

    rows = [finish_row({"case_id": i, "name": f"c{i}", "status": "passed", "passed": True,
                        "plan_converged": True, "tracked": i < 2}) for i in range(5)]  # fmt: skip
    table = pa.Table.from_pylist(rows, schema=arrow_schema())
    assert summary(table)["tracked"] == 2
    assert "2 judged tracked after an open-loop drift" in report_markdown(table)
    old = table.drop_columns(["tracked"])  # a folder written before the column existed
    assert summary(old)["tracked"] == 0


def test_the_recording_description_says_the_run_shown_is_tracked(wrong_k):
    from sphere_rotors.app.views import description_markdown

    rec = json.loads(json.dumps(wrong_k.to_dict(series_points=0)))
    text = description_markdown(report=rec)
    assert "the run shown is the plan tracked with LQR" in text
    rec.pop("open_loop")
    assert "tracked with LQR" not in description_markdown(report=rec)


@pytest.mark.slow
def test_a_tracked_run_is_reproducible(wrong_k):
    again = pipeline(START, GOAL, planner_k_scale=1.01)
    assert again.tracked
    assert np.array_equal(again.playback.trace.state, wrong_k.playback.trace.state)
    assert np.array_equal(again.playback.correction, wrong_k.playback.correction)
