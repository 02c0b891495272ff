"""The step laws of the iterative steering: the automatic-η law (default) and the paper's constant
law, one iteration at a time (``steering_iteration``) and whole plans (issue 9).

Independent computations: every accepted iteration is recomputed from ``heading_step`` /
``position_step`` and ``integrate_triangular``; the contraction and the step bound are checked
against their definitions; plans are driven by their own rotor speeds through ``ẋ = H(x) q̇``
(solve_ivp DOP853) in the seeded property test.
"""

from __future__ import annotations

import importlib.util
import itertools
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from sphere_rotors.planning.params import ParameterError, RobotParams
from sphere_rotors.planning.planner import PlannerOptions, plan_motion
from sphere_rotors.planning.quadrature import integrate_triangular
from sphere_rotors.planning.status import Status
from sphere_rotors.planning.steering import (
    HALF_PI,
    MAX_BUDGET,
    SteeringOptions,
    heading_step,
    part_error,
    position_step,
    steer_position,
    steering_iteration,
    step_radius,
)

PAPER_START = (0.0, 0.0, 3 * math.pi / 4, 2.0, 2.0)
ORIGIN = (0.0,) * 5
#: Quadrature reproduces itself exactly; different degrees agree to ~1e-13.
SAME = 1e-12
BENCH = Path(__file__).resolve().parents[1] / "scripts" / "bench_reach.py"


def _bench():
    spec = importlib.util.spec_from_file_location("bench_reach", BENCH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def _integrate(circles, state, params):
    x = np.asarray(state, dtype=float)
    for c in circles:
        x = integrate_triangular(c.inputs, x, c.duration, params).end
    return x


# ------------------------------------------------------------------------------------------------
# One iteration


@pytest.mark.parametrize("part", ["heading", "position"])
def test_constant_law_iteration_is_the_papers_step(part):
    """η_k = η, the circles of (32)-(38) / (41)-(55), integrated on the original model."""
    p = RobotParams(R=1.0, k=2.5)
    o = SteeringOptions(eta=0.6, eta_law="constant")
    s = np.array([0.0, 0.0, 0.4, 1.0, -2.0])
    goal = -1.1 if part == "heading" else np.array([-0.5, 1.5])
    it = steering_iteration(s, goal, part, p, o)
    assert it.accepted and it.eta == 0.6 and it.rejected == 0
    if part == "heading":
        circles = (heading_step(s, goal, p, o)[0],)
    else:
        circles = position_step(s, goal, p, o)[:2]
    assert it.circles == circles
    np.testing.assert_allclose(it.end_state, _integrate(circles, s, p), atol=SAME, rtol=0)
    assert it.error == pytest.approx(part_error(part, it.end_state, goal), abs=0)


@pytest.mark.parametrize("k", [0.0, 2.5, 4.4, 10.0])
@pytest.mark.parametrize("part", ["heading", "position"])
def test_auto_iteration_contracts_within_the_step_bound(part, k):
    """Accepted: e' ≤ (1 − β η) e on the original model, circle radius ≤ ρ, excursion < π/2,
    η ≤ η_max, and the sub-goal is x + η (x_f − x)."""
    p = RobotParams(R=1.0, k=k)
    o = SteeringOptions()
    s = np.array([0.0, 0.0, -0.7, 3.0, 1.0])
    goal = 2.9 if part == "heading" else np.array([-25.0, 14.0])
    rho = None
    for _ in range(4):
        it = steering_iteration(s, goal, part, p, o, rho=rho)
        assert it.accepted, it.refused
        e = part_error(part, s, goal)
        assert it.error <= (1.0 - o.contraction * it.eta) * e
        assert 0.0 < it.eta <= o.eta_max
        radius = step_radius(part, float(np.linalg.norm(it.target)))
        assert radius <= it.rho * (1 + 1e-12) and it.rho <= o.max_radius
        assert max(it.excursion) < HALF_PI
        want = (
            s[2] + it.eta * (goal - s[2]) if part == "heading" else s[3:] + it.eta * (goal - s[3:])
        )
        np.testing.assert_allclose(it.subgoal, np.atleast_1d(want), rtol=0, atol=1e-12)
        # the pieces are the exact integration of the circles from the start state
        np.testing.assert_allclose(it.end_state, _integrate(it.circles, s, p), atol=SAME, rtol=0)
        s, rho = np.asarray(it.end_state), it.next_rho


def test_auto_rejects_what_the_original_model_does_not_follow():
    """k = 10, a far goal: the full-bound step (ρ = max_radius) does not contract on the original
    model (checked here with the constant law at that η), so the law backtracks."""
    p = RobotParams(R=1.0, k=10.0)
    o = SteeringOptions()
    s, goal = np.array([0.0, 0.0, 0.3, 0.0, 0.0]), np.array([40.0, -30.0])
    it = steering_iteration(s, goal, "position", p, o)
    assert it.accepted and it.rejected >= 1 and it.rho < o.max_radius
    e = part_error("position", s, goal)
    full = float(np.hypot(*position_step(s, goal, p, SteeringOptions(eta=1.0))[3]))
    eta_max_radius = 2 * math.pi * o.max_radius**3 / full
    first = steering_iteration(s, goal, "position", p,
                               SteeringOptions(eta=eta_max_radius, eta_law="constant"))  # fmt: skip
    assert first.error > (1.0 - o.contraction * eta_max_radius) * e


def test_auto_never_takes_a_circle_to_the_singular_line():
    """k = 0 makes the heading circles large (|2k − 1| = 1): the constant law gives 'singular'
    where the automatic one stays within max_radius < π/4 (excursion ≤ 2ρ < π/2)."""
    p = RobotParams(R=1.0, k=0.0)
    s = np.array([0.0, 0.0, 0.0, 0.0, 0.0])
    const = steering_iteration(s, 3.0, "heading", p, SteeringOptions(eta=1.0, eta_law="constant"))
    assert const.refused.status is Status.SINGULAR and not const.pieces
    auto = steering_iteration(s, 3.0, "heading", p, SteeringOptions())
    assert auto.accepted and max(auto.excursion) <= 2 * SteeringOptions().max_radius + 1e-12


@pytest.mark.parametrize(
    ("field", "bad"),
    [("eta_law", "fast"), ("eta_max", 0.0), ("eta_max", 1.5), ("max_radius", 0.0),
     ("max_radius", 0.8), ("contraction", 1.0), ("contraction", math.nan)],
)  # fmt: skip
def test_bad_law_options_rejected(field, bad):
    with pytest.raises(ParameterError, match=field):
        PlannerOptions(**{field: bad})


# ------------------------------------------------------------------------------------------------
# Whole plans


def test_paper_numbers_unchanged_under_the_constant_law():
    """The recorded Section III-C results of the constant law (docs/results.md, reproduction report)."""
    opts = PlannerOptions(eta=0.6, dT=1.0, tol=1e-3, max_iterations=100, eta_law="constant")
    res = plan_motion(PAPER_START, ORIGIN, RobotParams(R=1.0, k=2.5), opts)
    parts = {p.name: p for p in res.parts}
    assert (parts["heading"].iterations, parts["position"].iterations) == (9, 12)
    assert parts["heading"].end_state[3:] == pytest.approx((1.84, 2.71), abs=5e-3)


@pytest.mark.parametrize("k", [0.0, 10.0])
def test_long_moves_reach_the_goal_by_default(k):
    """100 m: more iterations than the constant law's fixed cap of 100, budget from distance."""
    res = plan_motion((0.2, -0.3, 1.0, 0.0, 0.0), (0.1, 0.4, -2.0, 80.0, -60.0),
                      RobotParams(R=1.0, k=k))  # fmt: skip
    pos = res.parts[2].steering
    print(f"\nk = {k}: {pos.status.value} in {len(pos.iterations)} position iterations "
          f"(budget {pos.budget}, rejected {pos.rejected}), duration {res.duration:.0f} s")  # fmt: skip
    assert res.converged, res.message
    assert len(pos.iterations) <= pos.budget
    alpha = math.acos(math.cos(0.1) * math.cos(0.4))  # the final roll turns the residual
    assert res.errors[2] < 1e-3 and math.hypot(*res.errors[3:]) < 1e-3 * (1 + alpha) + 1e-9
    errs = [log.error for log in pos.iterations]
    assert all(b < a for a, b in itertools.pairwise(errs))  # every accepted step contracts


def test_issue_case_cut_by_the_stall_rule_converges():
    """Issue 9: the constant law's 8-iteration stall rule aborted this k = 10 case (η = 0.3)."""
    start = (-0.6255, 0.7425, 0.9075, 7.4014, -9.1941)
    goal = (0.5348, -0.7083, 0.5159, -0.8559, -8.2625)
    p = RobotParams(R=1.0, k=10.0)
    const = plan_motion(start, goal, p, PlannerOptions(eta=0.3, eta_law="constant"))
    assert const.status is Status.DIVERGED
    assert 'eta_law = "auto"' in const.hint and const.hint in const.message
    assert plan_motion(start, goal, p).converged


def test_failure_is_best_effort_with_closest_state_and_hint():
    """A step bound too small for the distance stops at once, says why, and keeps the best."""
    res = plan_motion(ORIGIN, (0.0, 0.0, 0.0, 100.0, 0.0), RobotParams(R=1.0, k=0.0),
                      PlannerOptions(max_radius=0.01))  # fmt: skip
    assert res.status is Status.MAX_ITERATIONS
    assert str(MAX_BUDGET) in res.message and "max_radius" in res.hint
    d = json.loads(json.dumps(res.to_dict(), allow_nan=False))
    assert d["hint"] == res.hint and d["closest"]["state"] == list(res.closest_state)
    # the closest state is the plan's best segment end (here the end of the single step taken)
    ends = [np.asarray(s.pieces[-1].state(s.pieces[-1].duration)) for s in res.plan.segments]
    best = min(max(abs(e[3] - 100.0), abs(e[4])) for e in ends)
    assert res.closest_error == pytest.approx(best, abs=1e-12) and res.closest_error < 100.0
    assert d["closest"]["position_distance"] == pytest.approx(math.hypot(*res.closest_errors[3:]))


def test_auto_law_is_deterministic():
    a = steer_position((0, 0, 0.5, 0, 0), (12.0, -7.0), RobotParams(k=4.4), SteeringOptions())
    b = steer_position((0, 0, 0.5, 0, 0), (12.0, -7.0), RobotParams(k=4.4), SteeringOptions())
    assert a.end_state == b.end_state and a.budget == b.budget and a.rejected == b.rejected


# ------------------------------------------------------------------------------------------------
# Seeded property test (the full count is scripts/bench_reach.py)


@pytest.mark.slow
def test_random_pairs_converge_and_are_honest():
    """4 pairs per (L, k) cell, L ∈ {1, 3, 10, 30}, k ∈ {0, 2.5, 4.4, 10}, default options: all
    64 converge; the rotor speeds, driven through ẋ = H(x) q̇ (solve_ivp DOP853, rtol 1e-13),
    land on final_state to 1e-8 and within the tolerance of the goal (every pair for L ≤ 10, one
    per k for L = 30, the longest plans: ~1 s each)."""
    bench = _bench()
    assert bench.check_h_matrix(np.random.default_rng(1), 50) < 1e-13
    tasks = [(L, k, n, s, g, L < 30 or n == 0) for L, k, n, s, g in bench.pairs(4, seed=7)]
    rows = [bench.run_pair(t, constant=False) for t in tasks]
    assert len(rows) == 64
    bad = [(r["L"], r["k"], r["auto_message"]) for r in rows if not r["auto_converged"]]
    assert not bad, bad
    checked = [r for r in rows if r["checked"]]
    assert len(checked) == 52
    assert max(r["honest_diff"] for r in checked) < bench.HONEST_TOL
    assert all(r["within_tol"] for r in checked)


# ------------------------------------------------------------------------------------------------
# The circle integrator against the general quadrature


def test_circle_integration_matches_the_general_quadrature():
    """integrate_circle and the batched figure eight give the series integrate_triangular gives
    (same degree, values to rounding) for random circles, k, R and start states."""
    from sphere_rotors.planning.steering import Circle, integrate_circle
    from sphere_rotors.planning.steering import integrate_iteration as _integrate

    rng = np.random.default_rng(11)
    worst = 0.0
    for _ in range(60):
        p = RobotParams(R=float(rng.uniform(0.3, 2.0)), k=float(rng.choice([0.0, 2.5, 4.4, 10.0])))
        w = 2 * math.pi / float(rng.uniform(0.5, 2.0))
        c = Circle(r=w * float(rng.uniform(1e-3, 0.7)), theta=float(rng.uniform(-4, 4)),
                   sigma=float(rng.choice([-1.0, 1.0])), omega=w)  # fmt: skip
        x0 = np.r_[rng.uniform(-0.05, 0.05, 2), rng.uniform(-4, 4), rng.uniform(-50, 50, 2)]
        a = integrate_circle(c, x0, p)
        b = integrate_triangular(c.inputs, x0, c.duration, p)
        assert a.degree == b.degree
        t = np.linspace(0, c.duration, 9)
        worst = max(worst, float(np.abs(a(t) - b(t)).max()) / max(1.0, float(np.abs(x0).max())))
        # the figure eight of the same radius, both circles at once
        c2 = Circle(r=c.r, theta=c.theta, sigma=-c.sigma, omega=w)
        pieces, end, _ = _integrate("position", (c, c2), x0, p, 32)
        b2 = integrate_triangular(c2.inputs, b.end, c2.duration, p)
        for piece, ref in zip(pieces, (b, b2), strict=True):
            worst = max(
                worst, float(np.abs(piece.path(t) - ref(t)).max()) / max(1.0, np.abs(x0).max())
            )
        np.testing.assert_array_equal(end, pieces[1].path.end)
    assert worst < 1e-14, worst


def test_constant_law_options_under_the_automatic_law_are_named_in_a_warning():
    res = plan_motion(ORIGIN, (0.0, 0.0, 0.0, 3.0, 0.0), RobotParams(k=2.5),
                      PlannerOptions(eta=0.4, max_iterations=30))  # fmt: skip
    assert res.converged
    assert any("eta = 0.4" in w and "max_iterations = 30" in w for w in res.warnings)
    quiet = plan_motion(ORIGIN, (0.0, 0.0, 0.0, 3.0, 0.0), RobotParams(k=2.5))
    assert not quiet.warnings
