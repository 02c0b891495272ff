"""The optimal refinement: refined plans driven by their own rotor speeds through the original model
(scipy DOP853 on H(x) of (7)-(8)) end where they say; rotor speeds start and end at zero; the
singular-line margin holds; the issue's bars on the paper example; duration scaling and the
minimum-duration variant; failures are statuses; bad options name the field."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sphere_rotors.cli import main
from sphere_rotors.planning.model import control_matrix_H
from sphere_rotors.planning.params import ParameterError, RobotParams
from sphere_rotors.planning.planner import PlannerOptions, plan_motion
from sphere_rotors.planning.quality import plan_quality
from sphere_rotors.planning.refine import RefineOptions, refine_plan
from sphere_rotors.planning.state import wrapped_difference
from sphere_rotors.planning.status import Status

PARAMS = RobotParams(k=2.5, c=0.02, R=1.0)
PAPER_START = (0.0, 0.0, 3 * math.pi / 4, 2.0, 2.0)
GENERAL_START = (0.5, -0.4, 1.0, -1.0, 0.5)
GENERAL_GOAL = (0.4, -0.5, -2.0, 1.5, -1.0)
#: Replay of the plan's rotor speeds on the original model (the project's bar).
REPLAY_TOL = 1e-8
#: Issue 10's bars for the paper example refined for rotor effort.
EFFORT_BAR = 8.2e4
DISTANCE_BAR = 5.0
MAX_THETA = 1.4
#: Starts of the quick refinements (the tests of properties that hold for any local optimum).
QUICK_STARTS = 3


def replay(plan, t_eval=None):
    """Integrate ẋ = H(x) q̇(t) with the plan's rotor speeds (DOP853, tight tolerances)."""

    def rhs(t, x):
        return control_matrix_H(x, plan.params) @ plan.rotor_speeds(t)[0]

    return solve_ivp(rhs, (0.0, plan.duration), np.asarray(plan.start), method="DOP853",
                     rtol=1e-12, atol=1e-12, t_eval=t_eval)  # fmt: skip


@pytest.fixture(scope="module")
def paper():
    steer = plan_motion(
        PAPER_START, (0,) * 5, PARAMS, PlannerOptions(eta_law="constant", timing="quintic")
    )
    return steer, refine_plan(steer.plan, (0,) * 5, RefineOptions(objective="rotor_effort"))


@pytest.mark.slow
def test_paper_example_meets_the_bars(paper):
    steer, ref = paper
    assert ref.converged, ref.message
    q, q0 = ref.quality, plan_quality(steer.plan)
    assert q.rotor_effort <= EFFORT_BAR
    assert q.rolling_distance <= DISTANCE_BAR
    assert q.rotor_effort < q0.rotor_effort and q.rolling_distance < q0.rolling_distance
    assert q.duration == pytest.approx(steer.duration)
    err = np.abs(wrapped_difference(ref.plan.final_state, (0,) * 5)).max()
    assert err <= steer.options.tol and err == pytest.approx(ref.final_error, abs=1e-15)
    # Margin: the analytic check and a dense sample of the plan's own states.
    assert max(q.max_abs_theta, q.max_abs_phi) <= MAX_THETA
    x = ref.plan.state(np.linspace(0.0, ref.plan.duration, 20_001))
    assert np.abs(x[:, :2]).max() <= MAX_THETA


@pytest.mark.slow
def test_refined_plan_replays_on_the_original_model(paper):
    _, ref = paper
    t = np.linspace(0.0, ref.plan.duration, 12)
    sol = replay(ref.plan, t)
    assert sol.success
    assert np.abs(sol.y[:, -1] - np.asarray(ref.plan.final_state)).max() <= REPLAY_TOL
    assert np.abs(sol.y.T - ref.plan.state(t)).max() <= REPLAY_TOL


def test_rotor_speeds_start_and_end_at_zero_and_match_the_inputs(paper):
    _, ref = paper
    T = ref.plan.duration
    q = ref.plan.rotor_speeds([0.0, T])
    assert np.abs(q).max() <= 1e-12
    # Rotor speeds and inputs agree through the first two rows of H (ϑ̇, ϕ̇ = H[:2] q̇).
    s = ref.plan.sample(np.linspace(0.0, T, 101))
    u = np.einsum("nij,nj->ni", control_matrix_H(s.state, PARAMS)[:, :2], s.rotor_speeds)
    assert np.abs(u - s.inputs).max() <= 1e-10
    # ... and the inputs are the derivative of the plan's (ϑ, ϕ).
    h = 1e-5
    tt = np.linspace(0.1, T - 0.1, 7)
    num = (ref.plan.state(tt + h)[:, :2] - ref.plan.state(tt - h)[:, :2]) / (2 * h)
    assert np.abs(num - ref.plan.inputs(tt)).max() <= 1e-7


@pytest.mark.slow
def test_general_pair_with_trivial_parts_absorbed():
    steer = plan_motion(GENERAL_START, GENERAL_GOAL, PARAMS)
    ref = refine_plan(steer.plan, GENERAL_GOAL, RefineOptions(objective="rolling_distance",
                                                              starts=4))  # fmt: skip
    assert ref.converged, ref.message
    assert [s.part for s in ref.plan.segments] == ["refined"]
    assert np.abs(wrapped_difference(ref.plan.final_state, GENERAL_GOAL)).max() <= 1e-9
    q0 = plan_quality(steer.plan)
    assert ref.quality.rolling_distance < q0.rolling_distance
    sol = replay(ref.plan)
    assert np.abs(sol.y[:, -1] - np.asarray(ref.plan.final_state)).max() <= REPLAY_TOL


@pytest.fixture(scope="module")
def general():
    """A quick refinement (3 starts) of a pair off the south pole, for the duration tests."""
    steer = plan_motion(GENERAL_START, GENERAL_GOAL, PARAMS)
    return steer, refine_plan(steer.plan, GENERAL_GOAL, RefineOptions(starts=QUICK_STARTS))


@pytest.mark.slow
def test_duration_scaling_and_minimum_duration(general):
    steer, ref = general
    q = ref.quality
    # Twice the duration: same path, effort × T unchanged, peak halved (driftless system).
    slow = refine_plan(steer.plan, GENERAL_GOAL,
                       RefineOptions(starts=QUICK_STARTS, duration=2 * steer.duration))  # fmt: skip
    assert slow.converged
    assert slow.quality.rotor_effort == pytest.approx(q.rotor_effort, rel=1e-9)
    assert slow.quality.peak_rotor_speed == pytest.approx(q.peak_rotor_speed / 2, rel=1e-6)
    s = np.linspace(0.0, 1.0, 9)
    diff = slow.plan.state(s * slow.plan.duration) - ref.plan.state(s * q.duration)
    assert np.abs(diff).max() < 1e-10
    # Minimum duration at a rotor speed limit: the peak is the limit.
    limit = 50.0
    fast = refine_plan(steer.plan, GENERAL_GOAL,
                       RefineOptions(starts=QUICK_STARTS, max_rotor_speed=limit))  # fmt: skip
    assert fast.converged
    assert fast.quality.peak_rotor_speed == pytest.approx(limit, rel=1e-9)
    assert fast.quality.duration == pytest.approx(q.duration * q.peak_rotor_speed / limit, rel=1e-6)


@pytest.mark.slow
def test_minimum_time_path_is_no_slower_than_the_effort_optimum(general):
    # The peak objective starts from the effort optimum and keeps it as a candidate, so its
    # minimum duration at a rotor speed limit can only be shorter; the limit is met exactly.
    steer, ref = general
    limit = 145.0
    fast = refine_plan(steer.plan, GENERAL_GOAL, RefineOptions(
        objective="peak_rotor_speed", max_rotor_speed=limit, starts=QUICK_STARTS))  # fmt: skip
    assert fast.converged, fast.message
    t_effort = ref.quality.duration * ref.quality.peak_rotor_speed / limit
    assert fast.quality.duration <= t_effort * (1 + 1e-9)
    assert fast.quality.peak_rotor_speed == pytest.approx(limit, rel=1e-9)
    q = fast.plan.rotor_speeds(np.linspace(0, fast.plan.duration, 5001))
    assert np.abs(q).max() <= limit * (1 + 1e-9)


@pytest.mark.slow
def test_planner_option_and_json():
    opts = PlannerOptions(optimize="rotor_effort", max_theta=1.3)
    res = plan_motion(GENERAL_START, GENERAL_GOAL, PARAMS, opts)
    assert res.converged and res.refinement is not None and res.refinement.converged
    assert res.final_error <= opts.tol
    d = json.loads(json.dumps(res.to_dict(), allow_nan=False))
    assert d["refinement"]["status"] == "converged"
    assert d["quality"]["max_abs_theta"] <= 1.3 and d["quality"]["max_abs_phi"] <= 1.3
    assert d["quality"]["rotor_effort"] < d["refinement"]["initial_quality"]["rotor_effort"]
    assert d["options"]["optimize"] == "rotor_effort"


def test_start_beyond_the_margin_keeps_the_steering_plan():
    start = (1.45, 0.0, 0.0, 0.0, 0.0)
    res = plan_motion(start, (0,) * 5, PARAMS, PlannerOptions(optimize="rotor_effort"))
    assert res.converged  # the steering plan stands
    assert res.refinement.status is Status.SINGULAR
    assert res.plan is res.refinement.plan and res.plan.segments[0].part != "refined"
    assert any("refinement" in w for w in res.warnings)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [({"optimize": "speed"}, "optimize"), ({"optimize": "rotor_effort", "max_theta": 1.6},
     "max_theta"), ({"optimize": "rotor_effort", "refine_duration": -1.0}, "refine_duration"),
     ({"optimize": "rotor_effort", "max_rotor_speed": 0.0}, "max_rotor_speed")],
)  # fmt: skip
def test_bad_options_name_the_field(kwargs, field):
    with pytest.raises(ParameterError, match=field):
        PlannerOptions(**kwargs)


@pytest.mark.slow
def test_cli_optimize(capsys):
    code = main(["plan", "--start", "0.5,-0.4,1,-1,0.5", "--goal", "0.4,-0.5,-2,1.5,-1",
                 "--k", "2.5", "--c", "0.02", "--optimize", "rolling_distance", "--json"])  # fmt: skip
    assert code == 0
    d = json.loads(capsys.readouterr().out)
    assert d["refinement"]["status"] == "converged"
    assert d["final_error"] <= 1e-3
    assert d["quality"]["rolling_distance"] < d["refinement"]["initial_quality"]["rolling_distance"]


@pytest.mark.parametrize("objective", ["rotor_effort", "rolling_distance"])
def test_analytic_gradients_match_finite_differences(objective):
    # The optimiser's objective gradient and terminal Jacobian (chain rule through the bounded
    # chart and the ψ quadrature) against central differences of the same discretisation.
    from sphere_rotors.planning.refine import _Ritz

    ritz = _Ritz(np.array(GENERAL_START), np.zeros(5), PARAMS, RefineOptions(objective=objective))
    a = np.random.default_rng(3).standard_normal(2 * ritz.M) * 0.3
    f, g = ritz.cost(a)
    ritz.evaluate(a)
    jac = ritz.jac.copy()
    h = 1e-6
    for i in range(a.size):
        d = np.zeros_like(a)
        d[i] = h
        assert (ritz.cost(a + d)[0] - ritz.cost(a - d)[0]) / (2 * h) == pytest.approx(
            g[i], rel=1e-6, abs=1e-7 * abs(f)
        )
        ritz.evaluate(a + d)
        fp = ritz.final.copy()
        ritz.evaluate(a - d)
        np.testing.assert_allclose((fp - ritz.final) / (2 * h), jac[:, i], rtol=1e-6, atol=1e-8)
