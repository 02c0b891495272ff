"""End-to-end checks of the planner (Fig. 3): every plan, driven by its own rotor speeds through the
chart-free model, ends where it says; the paper's example; the timing law of remark 2; inputs and
rotor speeds; a randomised property test; input validation; the hypothetical k = 0."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from numpy.polynomial import chebyshev as C
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from sphere_rotors.planning.model import pose_derivative
from sphere_rotors.planning.orientation import contact_angles_from_matrix, orientation_matrix
from sphere_rotors.planning.params import ParameterError, RobotParams
from sphere_rotors.planning.planner import PlannerOptions, plan_motion
from sphere_rotors.planning.status import Status
from sphere_rotors.planning.steering import (
    SteeringOptions,
    steer_heading,
    steer_position,
)

#: The "bar": integrating the plan's rotor speeds on the original model lands on final_state.
BAR_TOL = 1e-8
#: Integration tolerance of the pose ODE (DOP853).
POSE_RTOL = 1e-12
#: Agreement of the rotor-speed interpolant with Plan.sample (relative to the largest speed);
#: measured 3e-12 to 3e-11. Its effect on the end state is far below BAR_TOL.
INTERP_RTOL = 1e-10
#: Quintic vs linear timing: same states along the path.
TIMING_TOL = 1e-10
PAPER_START = (0.0, 0.0, 3 * math.pi / 4, 2.0, 2.0)
PAPER_GOAL = (0.0,) * 5
GENERAL_START = (0.5, -0.4, 1.0, -1.0, 0.5)
GENERAL_GOAL = (0.4, -0.5, -2.0, 1.5, -1.0)
WIDE_START = (2.3, 0.4, 0.8, 1.0, 2.0)  # |ϑ| > π/2: the first roll crosses the singular line
WIDE_GOAL = (-0.7, 0.6, 2.5, -1.5, 0.8)


def smoothstep(s):
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


def wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


# ------------------------------------------------------------------------------------------------
# Helpers: piece intervals in real time, rotor-speed interpolants, the chart-free integration


def piece_intervals(plan):
    """Real-time intervals of the plan's pieces (rotor speeds are smooth inside each)."""
    out = []
    for seg in plan.segments:
        T = seg.duration
        fr = np.concatenate([[0.0], np.cumsum([p.duration for p in seg.pieces]) / T])
        if plan.timing == "quintic":
            s = [0.0] + [brentq(lambda s, f=f: smoothstep(s) - f, 0.0, 1.0, xtol=1e-15)
                         for f in fr[1:-1]] + [1.0]  # fmt: skip
        else:
            s = fr
        times = seg.t0 + T * np.asarray(s)
        out.extend(itertools.pairwise(times))
    return out


class Interpolant:
    """Chebyshev interpolant (first-kind nodes, interior only) of the plan's rotor speeds on one
    piece interval; evaluated as cos(n arccos x) @ coef for speed."""

    DEG = 96

    def __init__(self, plan, a, b, c=None):
        self.a, self.b = a, b
        self.coef = C.chebinterpolate(
            lambda x: plan.sample(a + (x + 1) * (b - a) / 2, c=c).rotor_speeds, self.DEG
        )
        self.n = np.arange(self.DEG + 1)

    def __call__(self, t):
        x = np.clip(2 * (t - self.a) / (self.b - self.a) - 1, -1, 1)
        return np.cos(self.n * math.acos(x)) @ self.coef


def integrate_plan_chart_free(plan, c=None):
    """Drive Ṙ = Ω(ω) R, ẋy = R (ωy, −ωx) with the plan's rotor speeds, piece by piece (so also
    segment by segment, plan.boundaries() being among the piece ends); returns the end state and
    the worst relative interpolation error seen in the checks."""
    params = plan.params
    s = plan.start
    y = np.concatenate([orientation_matrix(*s[:3]).ravel(), s[3:]])
    rng = np.random.default_rng(0)
    worst = 0.0
    intervals = piece_intervals(plan)
    ends = {round(b, 9) for _, b in intervals}
    assert all(round(b, 9) in ends for b in plan.boundaries()[1:])
    for a, b in intervals:
        q = Interpolant(plan, a, b, c)
        check = rng.uniform(a, b, 8)
        ref = plan.sample(check, c=c).rotor_speeds
        got = np.array([q(t) for t in check])
        scale = max(1.0, np.abs(ref).max())
        worst = max(worst, np.abs(got - ref).max() / scale)

        def rhs(t, y, q=q):
            rd, xyd = pose_derivative(y[:9].reshape(3, 3), q(t), params)
            return np.concatenate([rd.ravel(), xyd])

        sol = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=POSE_RTOL, atol=1e-13)
        assert sol.success
        y = sol.y[:, -1]
    rot = y[:9].reshape(3, 3)
    assert np.abs(rot @ rot.T - np.eye(3)).max() < 1e-9
    ang = contact_angles_from_matrix(rot, reference=np.asarray(plan.final_state[:3]))
    return np.concatenate([ang, y[9:]]), worst


def assert_bar(result, c=None):
    end, worst = integrate_plan_chart_free(result.plan, c)
    assert worst < INTERP_RTOL, worst
    diff = end - np.asarray(result.final_state)
    diff[[0, 2]] = wrap(diff[[0, 2]])  # ϑ and ψ modulo 2π
    print(f"\nBAR: |integrated − final_state| = {np.abs(diff).max():.1e} "
          f"(interpolant rel. error {worst:.1e})")  # fmt: skip
    assert np.abs(diff).max() < BAR_TOL, diff
    return np.abs(diff).max()


# ------------------------------------------------------------------------------------------------
# Plans, built once


def _plan(start, goal, k, eta, **kw):
    """The paper's constant-η law (these fixtures check its numbers; test_steering.py checks the
    automatic law)."""
    opts = PlannerOptions(eta=eta, dT=1.0, eta_law="constant", **kw)
    return plan_motion(start, goal, RobotParams(R=1.0, k=k), opts)


@pytest.fixture(scope="module")
def paper_k25():
    return _plan(PAPER_START, PAPER_GOAL, 2.5, 0.6)


@pytest.fixture(scope="module")
def paper_k25_quintic():
    return _plan(PAPER_START, PAPER_GOAL, 2.5, 0.6, timing="quintic")


@pytest.fixture(scope="module")
def paper_k10():
    return _plan(PAPER_START, PAPER_GOAL, 10.0, 0.5)


@pytest.fixture(scope="module")
def general():
    return _plan(GENERAL_START, GENERAL_GOAL, 2.5, 0.4)


@pytest.fixture(scope="module")
def wide():
    return _plan(WIDE_START, WIDE_GOAL, 2.5, 0.4)


# ------------------------------------------------------------------------------------------------
# The bar


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper_k25", "paper_k10", "general", "wide"])
def test_plan_rotor_speeds_on_original_model_end_at_final_state(name, request):
    result = request.getfixturevalue(name)
    assert result.converged
    assert_bar(result)


@pytest.fixture(scope="module")
def wide_quintic():
    return _plan(WIDE_START, WIDE_GOAL, 2.5, 0.4, timing="quintic")


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper_k25_quintic", "wide_quintic"])
def test_quintic_plan_rotor_speeds_end_at_final_state(name, request):
    result = request.getfixturevalue(name)
    assert result.converged
    assert_bar(result)


def test_wide_start_first_roll_crosses_singular_line(wide):
    seg = wide.plan.segments[0]
    assert seg.part == "trivial_start"
    th = wide.plan.sample(np.linspace(seg.t0, seg.t1, 41)).state[:, 0]
    assert th.max() > math.pi / 2 > th.min()


# ------------------------------------------------------------------------------------------------
# The paper's example (Section III-C)


@pytest.mark.parametrize(("k", "eta"), [(2.5, 0.6), (10.0, 0.5)])
def test_paper_example_converges(k, eta, paper_k25, paper_k10):
    result = paper_k25 if k == 2.5 else paper_k10
    assert result.status is Status.CONVERGED and result.converged
    names = [p.name for p in result.parts]
    assert names == ["trivial_start", "heading", "position", "trivial_end"]
    its = {p.name: p.iterations for p in result.parts}
    print(f"\npaper example k={k} η={eta}: iterations {its}, final error {result.final_error:.2e}, "
          f"duration {result.duration:g} s")  # fmt: skip
    assert its["trivial_start"] == 0 and its["trivial_end"] == 0  # start and goal at the pole
    assert 1 <= its["heading"] <= 60 and 1 <= its["position"] <= 60
    # constant η shrinks the ψ error by ≈ (1 − η) per iteration: at least log(tol/ψ0)/log(1 − η)
    assert its["heading"] >= math.floor(math.log(1e-3 / (3 * math.pi / 4)) / math.log(1 - eta))
    assert result.final_error < 1e-3 * (1 + 1e-9)
    assert result.duration == pytest.approx(its["heading"] + 2 * its["position"], abs=1e-9)


# ------------------------------------------------------------------------------------------------
# Timing law (remark 2)


def test_quintic_timing_keeps_the_path(paper_k25, paper_k25_quintic):
    lin, qui = paper_k25.plan, paper_k25_quintic.plan
    np.testing.assert_array_equal(lin.boundaries(), qui.boundaries())
    b = lin.boundaries()
    np.testing.assert_allclose(qui.sample(b).state, lin.sample(b).state, atol=0)
    assert paper_k25.final_state == paper_k25_quintic.final_state
    rng = np.random.default_rng(5)
    for seg in lin.segments:
        tau = np.sort(rng.uniform(seg.t0, seg.t1, 10))
        s = (tau - seg.t0) / seg.duration
        t_lin = seg.t0 + seg.duration * smoothstep(s)
        np.testing.assert_allclose(qui.sample(tau).state, lin.sample(t_lin).state, atol=TIMING_TOL)


def test_quintic_rotor_speeds_vanish_at_segment_boundaries(paper_k25, paper_k25_quintic):
    qui = paper_k25_quintic.plan
    b = qui.boundaries()
    smp = qui.sample(b)
    assert np.abs(smp.rotor_speeds).max() == 0.0 and np.abs(smp.inputs).max() == 0.0
    scale = np.abs(qui.sample(np.linspace(0, qui.duration, 2001)).rotor_speeds).max()
    for h in (1e-4, -1e-4):
        near = qui.sample(np.clip(b + h, 0, qui.duration)).rotor_speeds
        assert np.abs(near).max() < 1e-6 * scale  # ~30 s² (1 − s)² → 0 from both sides
    # the linear law jumps there (the paper's constant-speed circles start at u = (r, 0))
    lin = paper_k25.plan
    assert np.abs(lin.sample(b[1:-1]).rotor_speeds).max() > 1.0


# ------------------------------------------------------------------------------------------------
# Inputs and rotor speeds


def _gauss(a, b, n=48):
    x, w = np.polynomial.legendre.leggauss(n)
    return a + (x + 1) * (b - a) / 2, w * (b - a) / 2


@pytest.mark.parametrize("name", ["general", "wide", "paper_k25_quintic"])
def test_inputs_integrate_to_contact_angles(name, request):
    plan = request.getfixturevalue(name).plan
    worst = 0.0
    rng = np.random.default_rng(3)
    for a, b in piece_intervals(plan):
        for end in (b, rng.uniform(a, b)):
            t, w = _gauss(a, end)
            du = w @ plan.sample(t).inputs
            eps = 1e-9 * (b - a)  # stay inside the piece: at b the next piece starts
            x0 = plan.sample(a + eps).state[0, :2] - eps * plan.sample(a + eps).inputs[0]
            x1 = plan.sample(end - eps).state[0, :2] + eps * plan.sample(end - eps).inputs[0]
            worst = max(worst, np.abs(x1 - x0 - du).max())
    print(f"\n{name}: max |∫u dt − Δ(ϑ, ϕ)| = {worst:.1e}")
    assert worst < 1e-9


def test_rotor_speeds_scale_as_inverse_c(general):
    plan = general.plan
    t = np.linspace(0, plan.duration, 301)
    base = plan.sample(t)
    for c in (0.05, 0.3, 2.0):
        smp = plan.sample(t, c=c)
        np.testing.assert_allclose(smp.rotor_speeds * c, base.rotor_speeds * plan.params.c,
                                   rtol=1e-13, atol=1e-13)  # fmt: skip
        np.testing.assert_array_equal(smp.inputs, base.inputs)
        np.testing.assert_array_equal(smp.state, base.state)
    np.testing.assert_allclose(plan.rotor_speeds(t, 0.3), plan.sample(t, c=0.3).rotor_speeds)


def test_plan_path_does_not_depend_on_c(general):
    """c only scales the rotor speeds: planning with another c gives the same path."""
    params = RobotParams(R=1.0, k=2.5, c=0.37)
    res = plan_motion(
        GENERAL_START, GENERAL_GOAL, params, PlannerOptions(eta=0.4, eta_law="constant")
    )
    assert res.final_state == general.final_state
    t = np.linspace(0, general.plan.duration, 101)
    np.testing.assert_array_equal(res.plan.sample(t).state, general.plan.sample(t).state)
    np.testing.assert_allclose(res.plan.sample(t).rotor_speeds * 0.37,
                               general.plan.sample(t).rotor_speeds * general.plan.params.c,
                               rtol=1e-13, atol=1e-13)  # fmt: skip


# ------------------------------------------------------------------------------------------------
# Rotation equivariance of one steering iteration (catches ψ-dependent sign errors in Γ at large
# amplitude, where the nilpotent tests are blind)


def test_steering_iterations_are_rotation_equivariant():
    p = RobotParams(R=1.0, k=2.5)
    o = SteeringOptions(eta=0.4, max_iterations=1, eta_law="constant")

    def Rz(b):
        return np.array([[math.cos(b), -math.sin(b)], [math.sin(b), math.cos(b)]])

    g = np.array([1.5, -2.0])
    base_p = steer_position([0, 0, 0.3, 0, 0], g, p, o).end_state
    base_h = steer_heading([0, 0, 0.3, 0, 0], 1.5, p, o).end_state
    for b in (0.5, 1.3, -2.0, 3.0):
        r = steer_position([0, 0, 0.3 - b, 0, 0], Rz(b) @ g, p, o).end_state
        np.testing.assert_allclose(r[3:], Rz(b) @ np.asarray(base_p[3:]), atol=1e-12)
        assert r[2] == pytest.approx(0.3 - b, abs=1e-12)
        h = steer_heading([0, 0, 0.3 - b, 0, 0], 1.5 - b, p, o).end_state
        np.testing.assert_allclose(h[3:], Rz(b) @ np.asarray(base_h[3:]), atol=1e-12)
        assert h[2] - (0.3 - b) == pytest.approx(base_h[2] - 0.3, abs=1e-12)


# ------------------------------------------------------------------------------------------------
# Property test


angle = st.floats(-1.2, 1.2, allow_nan=False)
state_st = st.tuples(angle, angle, st.floats(-math.pi, math.pi), st.floats(-3, 3), st.floats(-3, 3))
TOL = 1e-3


@pytest.mark.slow
@settings(max_examples=25, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])  # fmt: skip
@given(start=state_st, goal=state_st, eta=st.floats(0.2, 0.6), k=st.sampled_from([2.5, 5.0, 10.0]))
def test_planner_property(start, goal, eta, k):
    """Either converged within the tolerance the algorithm guarantees, or a non-converged status
    with a message; never an exception, a hang or a NaN.

    Tolerance: the heading part stops at |δψ| < tol; the figure eights leave ψ unchanged on the
    original model (test_integration); the position part stops at |δp| < tol; the final roll
    keeps ϑ, ϕ exact, keeps δψ, and turns its displacement (length R α, α the goal's distance to
    the south pole) by δψ: position error ≤ tol + R α tol.
    """
    params = RobotParams(R=1.0, k=k)
    opts = PlannerOptions(eta=eta, tol=TOL, max_iterations=60, eta_law="constant")
    res = plan_motion(start, goal, params, opts)
    assert isinstance(res.status, Status)
    event(res.status.value)
    assert np.all(np.isfinite(res.final_state)) and np.all(np.isfinite(res.errors))
    d = res.to_dict()
    text = json.dumps(d, allow_nan=False)
    assert "NaN" not in text and "Infinity" not in text
    assert d["status"] == res.status.value and d["converged"] == res.converged
    assert sum(p.iterations for p in res.parts) <= 2 * 60
    if res.converged:
        alpha = math.acos(math.cos(goal[0]) * math.cos(goal[1]))
        e = res.errors
        assert e[0] < 1e-9 and e[1] < 1e-9
        assert e[2] < TOL + 1e-9
        assert math.hypot(e[3], e[4]) < TOL * (1 + params.R * alpha) + 1e-9
    else:
        assert res.status in (Status.MAX_ITERATIONS, Status.DIVERGED, Status.SINGULAR)
        assert res.message and res.status.message in res.message
        t = np.linspace(0, res.plan.duration, 7)
        assert np.all(np.isfinite(res.plan.sample(t).state))


# ------------------------------------------------------------------------------------------------
# Bad input


P = RobotParams(R=1.0, k=2.5)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("which", ["start", "goal"])
@pytest.mark.parametrize("index", [0, 2, 4])
def test_non_finite_state_rejected(bad, which, index):
    s = list(PAPER_START)
    s[index] = bad
    args = (s, PAPER_GOAL) if which == "start" else (PAPER_START, s)
    with pytest.raises(ParameterError, match=rf"{which}.*finite"):
        plan_motion(*args, P)


@pytest.mark.parametrize("k", [0.5, 1.0, 1e-9, -2.0])
def test_k_in_forbidden_range_rejected(k):
    with pytest.raises(ParameterError, match=r"\bk\b"):
        RobotParams(R=1.0, k=k)


@pytest.mark.parametrize("R", [0.0, -1.0, math.nan])
def test_bad_radius_rejected(R):
    with pytest.raises(ParameterError, match=r"\bR\b"):
        RobotParams(R=R, k=2.5)


@pytest.mark.parametrize("eta", [0.0, 1.5, -0.1, math.nan])
def test_bad_eta_rejected(eta):
    with pytest.raises(ParameterError, match="eta"):
        PlannerOptions(eta=eta)


@pytest.mark.parametrize("dT", [0.0, -1.0, math.inf])
def test_bad_dT_rejected(dT):
    with pytest.raises(ParameterError, match="dT"):
        PlannerOptions(dT=dT)


def test_bad_timing_rejected():
    with pytest.raises(ParameterError, match="timing"):
        PlannerOptions(timing="cubic")


@pytest.mark.parametrize("bad", [(math.pi / 2, 0.3), (-math.pi / 2, 0.0), (0.2, math.pi / 2)])
@pytest.mark.parametrize("which", ["start", "goal"])
def test_singular_line_rejected(bad, which):
    s = (*bad, 0.0, 0.0, 0.0)
    args = (s, PAPER_GOAL) if which == "start" else (PAPER_START, s)
    with pytest.raises(ParameterError, match=rf"{which}.*singular"):
        plan_motion(*args, P)


def test_from_inertia_ratios():
    """(9)-(10): Jxx = Jzz + M R², k = Jxx/Jzz, c = Jr/Jxx; a thin shell (Jzz = 2/3 M R²) gives
    k = 2.5, the smallest physical value."""
    p = RobotParams.from_inertia(R=0.2, M=3.0, Jzz=2 / 3 * 3.0 * 0.04, Jr=0.001)
    assert p.k == pytest.approx(2.5, rel=1e-14)
    assert p.Jxx == pytest.approx(0.08 + 0.12, rel=1e-14)
    assert p.c == pytest.approx(0.001 / 0.2, rel=1e-14)
    assert p.physically_realisable and not p.kinematic
    with pytest.raises(ParameterError):
        RobotParams.from_inertia(R=0.2, M=-1.0, Jzz=0.1, Jr=0.01)


def test_trivial_cases_give_valid_plans():
    """start == goal (at the pole: an empty plan; off it: a roll there and back)."""
    for s in [(0.0,) * 5, (0.3, 0.2, 0.1, 1.0, 1.0)]:
        res = plan_motion(s, s, P)
        assert res.converged and res.final_error < 1e-12
        t = np.linspace(0, res.plan.duration, 5)
        np.testing.assert_allclose(res.plan.sample(t).state[[0, -1]], [s, s], atol=1e-12)
        json.dumps(res.to_dict(), allow_nan=False)


def test_parameter_error_is_value_error():
    assert issubclass(ParameterError, ValueError)
    with pytest.raises(ValueError):
        plan_motion((0, 0, 0, 0), PAPER_GOAL, P)


# ------------------------------------------------------------------------------------------------
# The hypothetical k = 0


@pytest.mark.slow
def test_kinematic_k0_converges_with_reversed_sigma():
    res = _plan(PAPER_START, PAPER_GOAL, 0.0, 0.6)
    assert res.converged
    its = {p.name: p.iterations for p in res.parts}
    print(f"\nk = 0, η = 0.6: iterations {its}, final error {res.final_error:.2e}")
    heading = next(p for p in res.parts if p.name == "heading").steering
    assert heading.iterations
    for log in heading.iterations:
        dpsi = 0.0 - log.start_state[2]
        # σ = sign Ψ^d = sign((ψf − ψi)/(2k − 1)) = −sign(ψf − ψi) for k = 0
        assert log.sigma == -math.copysign(1.0, dpsi)
        assert log.target[0] == pytest.approx(-0.6 * dpsi, rel=1e-12)
    assert_bar(res)
