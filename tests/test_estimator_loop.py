"""The closed loop on the filter (``[faults] estimator = "eskf"``): the sensor options are
checked (exit 2 naming the field, nothing written), the default path is untouched, and the
filter's estimates are reproducible from the seed and closer to the truth than the sensors'."""

from __future__ import annotations

import math
from dataclasses import replace

import mujoco
import numpy as np
import pytest

from sphere_rotors.app.report import report_markdown
from sphere_rotors.batch.rows import outcome_columns
from sphere_rotors.cli import main
from sphere_rotors.io.markdown import fmt
from sphere_rotors.io.scenario_files import ScenarioError, parse_scenario
from sphere_rotors.planning.state import wrapped_difference
from sphere_rotors.simulation.faults import Faults
from sphere_rotors.simulation.hold import HOLD_PART
from sphere_rotors.simulation.pipeline import robot_for, run_pipeline
from sphere_rotors.simulation.plant import PlantRun
from sphere_rotors.simulation.sensing import goal_margin, sensor_suite

START = (0.0, 0.0, 0.3, 0.2, 0.1)
GOAL = (0.0, 0.0, 0.0, 0.0, 0.0)
ESKF = Faults(estimator="eskf", sensor_settle=0.5)


@pytest.fixture(scope="module")
def nominal():
    return robot_for(parse_scenario({"name": "e", "start": list(START), "goal": list(GOAL),
                                     "robot": {"k": 4.0}}))  # fmt: skip


@pytest.mark.parametrize(("table", "field"), [
    ("attitude_noise = -0.01", "attitude_noise"),
    ("gyro_noise = -1e-3", "gyro_noise"),
    ("gyro_bias = nan", "gyro_bias"),
    ("xy_delay = -0.02", "xy_delay"),
    ("attitude_delay = inf", "attitude_delay"),
    ("gyro_rate = 0", "gyro_rate"),
    ('estimator = "ukf"', "estimator"),
    ('estimator = "eskf"\nangle_noise = 0.01', "angle_noise"),
])  # fmt: skip
def test_bad_sensor_options_are_exit_2_with_nothing_written(tmp_path, capsys, table, field):
    f = tmp_path / "bad.toml"
    f.write_text(f"start = [0, 0, 0, 0, 0]\ngoal = [0, 0, 0, 0.2, 0]\n[faults]\n{table}\n")
    out = tmp_path / "out"
    code = main(["play", str(f), "--no-video", "--out", str(out)])
    _, err = capsys.readouterr()
    assert code == 2, err
    assert field in err and "Traceback" not in err
    assert not out.exists()
    with pytest.raises(ScenarioError, match=field):
        parse_scenario({"start": [0] * 5, "goal": [0] * 5,
                        "faults": dict(_toml_pairs(table))})  # fmt: skip


def _toml_pairs(table: str):
    import tomllib

    return tomllib.loads(table).items()


def test_a_bad_sensor_flag_is_exit_2(tmp_path, capsys):
    f = tmp_path / "ok.toml"
    f.write_text("start = [0, 0, 0, 0, 0]\ngoal = [0, 0, 0, 0.2, 0]\n")
    out = tmp_path / "out"
    code = main(["play", str(f), "--no-video", "--out", str(out), "--gyro-bias", "-1"])
    _, err = capsys.readouterr()
    assert code == 2 and "gyro_bias" in err, err
    assert not out.exists()


def test_the_default_is_the_raw_path():
    f = Faults()
    assert f.estimator == "none" and not f.filtered and f.nominal
    # The sensor fields act only with the filter: set alone, they are still no fault.
    assert Faults(attitude_noise=0.1, gyro_bias=0.0, xy_delay=0.0).nominal
    assert ESKF.estimation and not ESKF.nominal


def _rest_estimates(nominal, faults, seed, steps=600, every=10):
    """A plant run held at rest at START: the estimates every ``every`` steps."""
    run = PlantRun(nominal, faults, seed, START, GOAL)
    run.reset(START)
    out = []
    for i in range(steps):
        if i % every == 0:
            quat, x, y = run.estimate()
            out.append((*quat, x, y, *run.momentum(nominal)))
        mujoco.mj_step(run.model, run.data)
        run.observe()
    return run, np.array(out)


def test_the_filter_on_a_plant_at_rest_is_seeded_and_beats_its_sensors(nominal):
    a_run, a = _rest_estimates(nominal, ESKF, 5)
    _, b = _rest_estimates(nominal, ESKF, 5)
    _, c = _rest_estimates(nominal, ESKF, 6)
    assert np.array_equal(a, b)  # the same seed: the same estimates, bit for bit
    assert not np.array_equal(a, c)
    acc = a_run.estimator_accuracy()
    assert acc is not None and acc.samples == len(a)
    # The sensors' own error (2.5° per axis: an angle RMS of √3 × 2.5°), and the filter's: after
    # 0.5 s of settling and 0.3 s at rest (80 attitude readings) with the gyro bias still being
    # learnt, the end of a line fit has about 2σ/√N per axis, a fifth of σ (seeds 5-7 measured
    # 0.15-0.22 of the sensors' RMS); a third leaves room for the seed.
    assert acc.raw_attitude_rms == pytest.approx(math.sqrt(3) * ESKF.attitude_noise, rel=0.2)
    assert acc.attitude_rms < acc.raw_attitude_rms / 3
    assert acc.position_rms < acc.raw_position_rms
    assert acc.tolerance() == (acc.attitude_p99, acc.position_p99)
    # The raw path has no filter to report on.
    assert PlantRun(nominal, Faults(), 5, START, GOAL).estimator_accuracy() is None


def test_the_filter_starts_on_a_run_that_was_not_reset(nominal):
    run = PlantRun(nominal, ESKF, 2, START, GOAL)
    mujoco.mj_forward(run.model, run.data)
    quat, x, y = run.estimate()
    assert np.isfinite([*quat, x, y]).all() and run.filter is not None and run.filter.started


def test_a_plant_set_back_in_time_is_refused(nominal):
    run = PlantRun(nominal, ESKF, 2, START, GOAL)
    state = run.reset(START)
    for _ in range(40):
        mujoco.mj_step(run.model, run.data)
        run.observe()
    run.set_physics_state(state)  # back to t = 0 without a reset
    with pytest.raises(ValueError, match="before the sensors' last"):
        run.observe()
    run.reset(START)  # a reset starts the sensors again
    assert np.isfinite(run.estimate()[0]).all()


def test_the_suite_follows_the_faults_fields():
    s = sensor_suite(replace(ESKF, gyro_rate=400.0, attitude_delay=0.01, xy_noise=5e-4))
    assert s.gyro.rate == 400.0 and s.attitude[0].delay == 0.01 and s.position.noise == 5e-4


def test_the_goal_margin_follows_the_sensor_levels():
    """The margin a goal test on the estimate adds: the filter's p99 coordinate error at rest,
    from the sensor levels alone (the same levels, the same margin), smaller for better
    sensors, 0 on the raw path; at the default levels (BNO085 2.5°, 1 mm) about 1e-2."""
    goal = np.array([0.1, -0.2, 0.5, 2.0, -1.0])
    default = goal_margin(ESKF, 1.0, goal)
    assert default == goal_margin(replace(ESKF, plant_k_scale=1.1), 1.0, goal)
    better = goal_margin(replace(ESKF, attitude_noise=math.radians(0.5)), 1.0, goal)
    assert 0.0 < better < default / 2 and 3e-3 < default < 3e-2
    assert goal_margin(Faults(angle_noise=1e-4), 1.0, goal) == 0.0


def _closed_loop(faults):
    data = {"name": "eskf_loop", "start": [0, 0, 0, 0, 0], "goal": [0, 0, 0, 0.3, 0],
            "robot": {"k": 4.0}, "simulation": {"closed_loop": True}, "faults": faults}  # fmt: skip
    return run_pipeline(parse_scenario(data))


@pytest.mark.slow
def test_the_closed_loop_on_the_filter_is_reproducible_and_judged_on_the_truth():
    faults = {"estimator": "eskf", "seed": 3}
    a, b = _closed_loop(faults), _closed_loop(faults)
    ca, cb = a.closed_loop, b.closed_loop
    assert np.array_equal(ca.trace.state, cb.trace.state)
    assert ca.summary() == cb.summary()
    e = ca.estimator
    assert e is not None and e.attitude_rms < e.raw_attitude_rms / 5
    assert e.position_rms < e.raw_position_rms
    rec = ca.summary()["estimator"]
    assert rec["tolerance"] == [e.attitude_p99, e.position_p99]
    # The run's report states the accuracy and the tolerance that follows.
    md = report_markdown(a.to_dict(), "eskf_loop")
    assert f"error angle RMS {fmt(e.attitude_rms)} rad (p99 {fmt(e.attitude_p99)})" in md
    assert f"adds up to {fmt(e.attitude_p99)} rad and {fmt(e.position_p99)} m" in md
    # The truth is judged at the goal tolerance plus the filter's margin at these sensors,
    # known before the run (rest runs of the same filter), stated in the report.
    margin = goal_margin(Faults(estimator="eskf"), 1.0, np.array([0, 0, 0, 0.3, 0]))
    assert ca.estimate_margin == margin > ca.tolerance
    assert ca.verdict_tolerance == ca.tolerance + margin
    assert f"the truth judged at {fmt(ca.verdict_tolerance)} (+ {fmt(margin)}" in md
    # A campaign row has them as columns.
    row = outcome_columns(a.to_dict(), a.plan.plan, {})
    assert row["closed_loop_estimator_attitude_p99"] == e.attitude_p99
    assert row["closed_loop_estimator_position_rms"] == e.position_rms
    assert row["closed_loop_estimate_margin"] == margin
    # A true error between the goal tolerance and the verdict's bar passes; beyond it fails,
    # naming both parts of the bar.
    between = (ca.tolerance + margin / 2, *ca.errors[1:])
    beyond = (ca.verdict_tolerance * 1.01, *ca.errors[1:])
    assert ca.passed and replace(ca, errors=between).passed
    assert not replace(ca, errors=beyond).passed
    assert any("estimate margin" in r for r in replace(ca, errors=beyond).reasons)
    # The goal test is on the estimate, the verdict on MuJoCo's state where the loop ended: the
    # sample before the (default) hold, the trace's last segment.
    tr = ca.trace
    assert ca.hold_time > 0 and tr.segment_part[tr.segment[-1]] == HOLD_PART
    end = np.flatnonzero(tr.segment == tr.segment[-1])[0] - 1
    true_error = np.abs(wrapped_difference(tr.state[end], [0, 0, 0, 0.3, 0]))
    assert np.array_equal(np.asarray(ca.errors), true_error)
    assert not np.array_equal(np.asarray(ca.estimate), np.asarray(ca.final_state))
    # The raw path's record has no estimator part.
    raw_run = _closed_loop({"angle_noise": 1e-4, "seed": 3})
    raw = raw_run.closed_loop
    assert raw.estimator is None and "estimator" not in raw.summary()
    assert raw.estimate_margin == 0.0 and raw.verdict_tolerance == raw.tolerance
    assert "closed_loop_estimator_attitude_rms" not in outcome_columns(
        raw_run.to_dict(), raw_run.plan.plan, {}
    )
