"""The real-time closed loop (``[feedback] loop = "realtime"``, issue 33): its options in the one
schema, bad input refused naming the option, and MuJoCo driving the real-time controller, whose
plans take effect one budget after their measurement and never when over the budget."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from sphere_rotors.cli import main
from sphere_rotors.control import Controller, RealtimeController
from sphere_rotors.io.scenario_files import parse_scenario
from sphere_rotors.planning.feedback import FeedbackOptions
from sphere_rotors.planning.optimal.replan import SOLVERS
from sphere_rotors.planning.params import ParameterError
from sphere_rotors.planning.status import Status
from sphere_rotors.simulation.closed_loop import APPROACH
from sphere_rotors.simulation.pipeline import run_pipeline
from sphere_rotors.simulation.realtime import Charged

START = [0.0, 0.0, 0.6, 0.4, 0.3]
GOAL = [0.0, 0.0, 0.0, 0.0, 0.0]


def realtime(k_scale=1.0, **feedback):
    data = {"name": "rt", "start": START, "goal": GOAL,
            "simulation": {"closed_loop": True, "planner_k_scale": k_scale},
            "feedback": {"loop": "realtime", **feedback}}  # fmt: skip
    return run_pipeline(parse_scenario(data))


def test_the_stop_and_replan_loop_stays_the_default():
    o = FeedbackOptions()
    assert o.loop == "stop"
    assert 0.0 < o.budget <= 0.05 and o.solver in SOLVERS


@pytest.mark.parametrize(
    ("value", "words"),
    [(0.0, r"budget must be in \(0, 60\]"), (-0.01, r"budget must be in \(0, 60\]"),
     (math.nan, "budget.* finite"), ("fast", "budget.*'fast'")],
)  # fmt: skip
def test_a_budget_that_is_not_a_positive_number_is_refused(value, words):
    with pytest.raises(ParameterError, match=words):
        FeedbackOptions(budget=value)  # type: ignore[arg-type]


def test_an_unknown_solver_or_loop_is_refused_naming_the_option():
    with pytest.raises(ParameterError, match=r"solver must be one of .*'fatrop'.*got 'snopt'"):
        FeedbackOptions(solver="snopt")
    with pytest.raises(ParameterError, match=r"loop must be one of .*got 'fast'"):
        FeedbackOptions(loop="fast")


@pytest.mark.parametrize(
    ("body", "words"),
    [("budget = 0", "[feedback] budget must be in (0, 60], got 0"),
     ('budget = "soon"', "[feedback] budget: 'soon' is not a number"),
     ('solver = "snopt"', "[feedback] solver must be one of"),
     ('loop = "fast"', "[feedback] loop must be one of"),
     ("replan_deviation = -0.1", "[feedback] replan_deviation: -0.1 is outside the supported range [0, 1000]")],
)  # fmt: skip
def test_bad_realtime_options_exit_2_from_the_command_line(body, words, capsys, tmp_path):
    scenario = tmp_path / "s.toml"
    scenario.write_text(f'name = "s"\nstart = [0, 0, 0.4, 0.3, 0.2]\ngoal = [0, 0, 0, 0, 0]\n'
                        f"[feedback]\n{body}\n", encoding="utf-8")  # fmt: skip
    assert main(["plan", str(scenario)]) == 2
    assert words in capsys.readouterr().err


@pytest.mark.parametrize("flag", [["--budget", "-1"], ["--budget", "abc"], ["--solver", "x"]])
def test_bad_realtime_flags_exit_2(flag, capsys, tmp_path):
    scenario = tmp_path / "s.toml"
    scenario.write_text('name = "s"\nstart = [0, 0, 0.4, 0.3, 0.2]\ngoal = [0, 0, 0, 0, 0]\n',
                        encoding="utf-8")  # fmt: skip
    try:  # argparse refuses a bad choice itself (SystemExit), the schema a bad value (2)
        code = main(["play", str(scenario), "--no-video", "--out", str(tmp_path / "o"), *flag])
    except SystemExit as e:
        code = e.code
    assert code == 2
    err = capsys.readouterr().err
    assert flag[0] in err or f"[feedback] {flag[0][2:]}" in err, err


def test_the_realtime_controller_is_a_controller():
    assert issubclass(RealtimeController, Controller)


@pytest.fixture(scope="module")
def run():
    # The planner's k 30 % off: the plant leaves the plan, so the loop re-plans. (Re-planning
    # every period without faults, replan_deviation = 0, this start ends in a brake at 1.76 s
    # and a final approach that does not converge: docs/guide/closed-loop.md.)
    return realtime(k_scale=1.3)


@pytest.mark.slow
def test_a_plan_that_is_tracked_is_not_replanned():
    """Without faults the first plan is tracked within the default ``replan_deviation``: no
    re-plan, and the motion takes the open loop's time plus the rest at the end (the run, the
    default hold at the goal after it)."""
    cl = realtime().closed_loop
    assert cl.passed, cl.reasons
    assert not cl.replans and cl.iterations["plans"] == 1
    rest = FeedbackOptions().settle_time
    assert cl.motion_duration <= cl.open_loop_time + rest + 0.01, (cl.motion_duration,
                                                                   cl.open_loop_time)  # fmt: skip
    assert cl.duration == pytest.approx(cl.motion_duration + FeedbackOptions().hold_time)


@pytest.mark.slow
def test_the_hand_over_is_at_rest():
    """Re-planning every period without faults, this start brakes at 1.76 s (the unfinished
    re-plans drift off the plan) and hands over. At rest the controller takes its servos'
    set-point error out (the integral of its commands less the encoder angles), so the final
    approach starts with the rotors still and converges (before: a rotor pair ran on at
    27 rad/s with its command at 0, and the final approach diverged to 5 m)."""
    cl = realtime(replan_deviation=0.0).closed_loop
    assert cl.fallback and cl.passed, (cl.fallback, cl.reasons)


@pytest.mark.slow
def test_a_model_too_wrong_to_track_brakes_to_rest_and_hands_over():
    """With the planner's k half the plant's, the error to the plan passes BRAKE_SHARE of the
    tracking gate: the rotors are braked to rest at the brake's deceleration, and the
    stop-and-replan loop takes over (stretches from rest) instead of the run ending."""
    from sphere_rotors.control.realtime import BRAKE_SHARE

    data = {"name": "rt", "start": [0, 0, 1.5, 1, 1], "goal": GOAL,
            "simulation": {"closed_loop": True, "planner_k_scale": 0.5},
            "feedback": {"loop": "realtime", "max_replans": 3}}  # fmt: skip
    cl = run_pipeline(parse_scenario(data)).closed_loop
    assert "braked to rest" in cl.fallback and f"{BRAKE_SHARE:g} × tracking_tolerance" in \
        cl.fallback, cl.fallback  # fmt: skip
    assert "lost its plan" not in cl.message
    assert cl.iterations["stretches"] >= 1  # the stop loop ran
    # The brake: from the fallback's time the command falls, never rising, for as long as its
    # ramp lasts (0.2 s here: it starts above 60 rad/s and loses < 1 rad/s a period); then the
    # rotors come to rest (the servos' set-point error taken out) before the hand-over.
    t_brake = float(cl.fallback.split("at t = ")[1].split(" s")[0])
    tr = cl.trace
    i, j = (int(np.searchsorted(tr.t, t_brake + d)) for d in (0.0, 0.2))
    mag = np.abs(tr.command[i:j]).max(axis=1)
    assert mag[0] > 10.0 and np.all(np.diff(mag) <= 1e-9)
    assert (np.abs(tr.rotor_speed[j:]).max(axis=1) < 0.2).any()


@pytest.mark.slow
def test_the_realtime_loop_reaches_the_goal_and_reports_its_timing(run):
    cl = run.closed_loop
    assert cl.loop == "realtime" and cl.passed and run.passed, cl.reasons
    moving = [r for r in cl.replans if not r.correction]
    assert moving, "no re-plan from the moving state"
    budget = FeedbackOptions().budget
    cap = FeedbackOptions().replan_iterations
    assert cap > 0  # the budget as an iteration cap: reproducible
    for r in moving:
        # Planned from the state predicted one budget ahead, in effect then and only then.
        assert r.effective == pytest.approx(r.time + budget)
        # The cap is the budget: a solve stopped there without a usable point is an overrun,
        # not taken (the current plan runs on).
        assert r.iterations <= cap and not (r.taken and r.overrun)
    assert cl.overruns == sum(r.status is Status.OVER_BUDGET for r in cl.replans)
    assert any(r.taken for r in moving)
    # Over the budget on this machine: counted, not acted on.
    assert cl.late == sum(r.cpu_seconds > budget for r in cl.replans)
    # The first plan, the re-plans taken, and the final approach's plans from rest (if any).
    assert cl.iterations["plans"] == 1 + sum(r.taken for r in cl.replans) + cl.corrections
    summary = cl.summary()
    for key in ("replan_ms_median", "replan_ms_p99", "overruns", "late", "realtime_factor",
                "time_ratio", "open_loop_time", "controller_cpu"):  # fmt: skip
        assert key in summary, key
    assert math.isfinite(cl.time_ratio) and cl.time_ratio > 0.5
    assert cl.controller_cpu > 0 and math.isfinite(cl.realtime_factor)


@pytest.mark.slow
def test_over_budget_replans_leave_the_current_plan_running():
    """With the budget as measured CPU (``replan_iterations = 0``), a budget no solve fits in:
    every moving re-plan overruns, none is taken, and the first plan (from rest, made before
    the motion) is tracked to the goal all the same."""
    cl = realtime(budget=1e-5, replan_iterations=0, replan_deviation=0.0).closed_loop
    moving = [r for r in cl.replans if not r.correction]
    assert moving and all(r.overrun and not r.taken for r in moving)
    assert cl.overruns == len(moving)
    assert cl.converged, cl.message
    # Only the final approach from rest (if any) changed the plan.
    assert cl.iterations["plans"] == 1 + cl.corrections
    np.testing.assert_array_less(cl.errors, cl.tolerance)


@pytest.mark.slow
def test_a_loop_that_loses_its_plan_ends_at_once_with_the_cause():
    """An error to the plan beyond the tracking gate fails the run anyway: it ends there."""
    tol = 1e-7
    cl = realtime(tracking_tolerance=tol).closed_loop
    assert cl.status is Status.FAILED and "lost its plan" in cl.message, cl.message
    assert cl.duration < 0.1 * cl.open_loop_time
    assert not cl.passed


@pytest.mark.slow
def test_the_realtime_loop_is_reproducible():
    """With the budget as an iteration cap (the default) the same scenario gives the same run,
    whatever the machine's load: the measured CPU is reported, never acted on."""
    a, b = (realtime(k_scale=1.3).closed_loop for _ in range(2))
    assert a.replans and len(a.replans) == len(b.replans)
    assert [r.taken for r in a.replans] == [r.taken for r in b.replans]
    np.testing.assert_array_equal(a.trace.state, b.trace.state)
    assert a.final_state == b.final_state


def _spin(seconds: float = 1e-3) -> None:
    """Burn ``seconds`` of CPU (``time.process_time``)."""
    end = time.process_time() + seconds
    while time.process_time() < end:
        pass


def test_the_hand_overs_planner_keeps_receding_and_steering_and_charges_its_cpu():
    """The final approach's planner (``Charged``) is the scenario's with its CPU counted: it keeps
    what the stop loop reads of a ``LoopPlanner`` (``receding``, ``steering``), so the approach
    switches to steering plans within ``APPROACH`` as the stop loop does; both calls are
    charged. A plain function stays a plain planner (no receding, no steering)."""
    calls: list[str] = []

    class Planner:
        receding = True

        def __call__(self, x, target, tol):
            calls.append("optimal")
            _spin()

        def steering(self, x, target, tol):
            calls.append("steering")
            _spin()

    cpu = [0.0]
    charged = Charged(Planner(), cpu)
    assert charged.receding and charged.steering is not None
    charged(None, None, 1e-3)
    charged.steering(None, None, 1e-3)
    assert calls == ["optimal", "steering"]
    assert cpu[0] >= 2e-3
    plain = Charged(lambda x, target, tol: None, [0.0])
    assert not plain.receding and plain.steering is None


@pytest.mark.slow
def test_the_final_approach_steers_from_the_hand_over_without_a_probe(run):
    """Handed over at rest within ``APPROACH`` of the goal (k 30 % off: 6e-3), the final approach
    is the stop loop's own: steering plans only (before: step-capped minimum-time plans from
    rest, each a loop of about √δ), and its first steps aim the whole way (the model was fitted
    to the motion): the step caps start at the hand-over's error, not at ``initial_step``."""
    cl = run.closed_loop
    assert cl.stretches, "no hand-over"
    first = cl.stretches[0].rule.step
    assert first[0] == first[1] and FeedbackOptions().initial_step < first[0] <= APPROACH
    assert all("optimal" not in s.parts for s in cl.stretches), [s.parts for s in cl.stretches]
