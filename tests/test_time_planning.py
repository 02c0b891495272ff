"""Time planning: the re-timed plan keeps the path, respects the limits, and beats uniform scaling."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sphere_rotors.app.report import plot_binding
from sphere_rotors.planning.model import angular_velocity, control_matrix_H
from sphere_rotors.planning.orientation import orientation_matrix
from sphere_rotors.planning.params import ParameterError
from sphere_rotors.planning.plan import Plan
from sphere_rotors.planning.planner import PlannerOptions, plan_motion
from sphere_rotors.planning.state import wrapped_difference
from sphere_rotors.planning.status import Status
from sphere_rotors.planning.timing import LIMITS, time_plan, time_plan_report
from sphere_rotors.planning.timing.options import TimingOptions
from sphere_rotors.simulation.playback import play_plan
from sphere_rotors.simulation.robot import build_robot

#: A short manoeuvre: one heading and a few position iterations.
START = (0.0, 0.0, 0.3, 0.1, 0.1)
GOAL = (0.0, 0.0, 0.0, 0.0, 0.0)
K = 5.0
#: solve_ivp on the original model against the plan's final state.
FINAL_TOL = 1e-8
#: Independent finite-difference demand vs the limit: grid discretisation and FD error.
LIMIT_SLACK = 0.03


@pytest.fixture(scope="module")
def model():
    """The simulated robot."""
    return build_robot(k=K)


@pytest.fixture(scope="module")
def plans(model):
    p = model.params
    out = {}
    for timing in ("linear", "quintic"):
        res = plan_motion(START, GOAL, p, PlannerOptions(eta=0.9, dT=1.0, tol=1e-2, timing=timing))
        assert res.converged
        out[timing] = res.plan
    return out


@pytest.fixture(scope="module")
def optimal(plans, model):
    return time_plan(plans["quintic"], model.time_limits())


def test_retimed_plan_is_a_plan_that_ends_where_the_source_ends(optimal, plans):
    src = plans["quintic"]
    assert optimal.ok, optimal.message
    assert isinstance(optimal.plan, Plan)
    assert optimal.time_scale == 1.0
    assert [(s.part, s.iteration) for s in optimal.plan.segments] == [
        (s.part, s.iteration) for s in src.segments
    ]
    assert np.max(np.abs(np.subtract(optimal.plan.final_state, src.final_state))) < 1e-12
    # Rotor speeds are zero at both ends and at every segment boundary (the inputs jump there).
    b = optimal.plan.boundaries()
    q = optimal.plan.sample(np.concatenate([b, b[1:-1] - 1e-9, b[1:-1] + 1e-9])).rotor_speeds
    assert np.abs(q).max() < 1e-3


@pytest.mark.slow
def test_rotor_speeds_drive_the_original_model_along_the_path_to_the_final_state(model, plans):
    """solve_ivp (DOP853) of ẋ = H(x) q̇(t) with the re-timed rotor speeds, between the kinks of
    q̇ (the grid points, where s̈ jumps), lands on the final state; a coarse grid keeps it short
    (the property holds for any grid)."""
    tp = time_plan(plans["quintic"], model.time_limits(), density=30).plan
    params = plans["quintic"].params
    x = np.array(tp.start)
    n_checked = 0
    for seg in tp.segments:
        for piece in seg.pieces:

            def rhs(t, s, piece=piece):
                return control_matrix_H(s, params) @ piece.rotor_speeds(np.array([t]), params.c)[0]

            k = piece.law.t - piece.t_start
            k = np.unique(np.r_[0.0, k[(k > 0) & (k < piece.duration)], piece.duration])
            for a, b in itertools.pairwise(k):
                x = solve_ivp(rhs, (a, b), x, method="DOP853", rtol=1e-12, atol=1e-13).y[:, -1]
            # On the path at every piece end.
            assert np.abs(wrapped_difference(x, piece.state(piece.duration))).max() < 1e-9
            n_checked += 1
    assert n_checked >= 3
    assert np.abs(wrapped_difference(x, tp.final_state)).max() < FINAL_TOL
    assert np.abs(wrapped_difference(x, plans["linear"].final_state)).max() < FINAL_TOL


def test_sampled_states_lie_on_the_original_path(optimal, plans):
    """Every re-timed state is the linear-timing plan's state at some time of the same segment
    (dense search refined by a bounded scalar minimisation), so only time is re-planned."""
    from scipy.optimize import minimize_scalar

    src = plans["linear"]
    tp = optimal.plan
    for seg_r, seg_s in zip(tp.segments, src.segments, strict=True):
        dense = np.linspace(seg_s.t0, seg_s.t1, 2001)
        ref = src.sample(dense).state
        step = dense[1] - dense[0]
        for t in np.linspace(seg_r.t0, seg_r.t1, 7):
            x = tp.sample(t).state[0]
            i = int(np.argmin(np.abs(wrapped_difference(ref, x)).max(axis=1)))

            def dist(tau, x=x):
                return float(np.sum(wrapped_difference(src.sample(tau).state[0], x) ** 2))

            lo, hi = max(seg_s.t0, dense[i] - step), min(seg_s.t1, dense[i] + step)
            best = minimize_scalar(dist, bounds=(lo, hi), method="bounded",
                                   options={"xatol": 1e-12})  # fmt: skip
            # A minimiser locates t to ~sqrt(eps): a distance of ~1e-8 is the floor.
            assert math.sqrt(min(best.fun, dist(dense[i]))) < 1e-7


def test_limits_hold_and_one_binds(optimal, model):
    """Independent finite differences of the executed motion: friction R|ω̇_h|/g, |q̇| and
    Jr|q̈ + ω̇_i| within their margins, and the binding limit within a few % almost always
    (otherwise the motion could be faster)."""
    lim = model.time_limits()
    mp = model.params
    h = 1e-3
    t = np.arange(0.0, optimal.plan.duration, h)
    s = optimal.plan.sample(t)
    rot = orientation_matrix(s.state[:, 0], s.state[:, 1], s.state[:, 2])
    w = angular_velocity(rot, s.rotor_speeds, mp)
    wd = np.gradient(w, h, axis=0)
    body = np.einsum("nji,nj->ni", rot, w)[:, :2] + s.rotor_speeds
    torque = mp.Jr * np.abs(np.gradient(body, h, axis=0)).max(axis=1)
    fric = mp.R * np.hypot(wd[:, 0], wd[:, 1]) / lim.friction.g
    speed = np.abs(s.rotor_speeds).max(axis=1)
    # Away from the jumps of s̈ (where the finite difference straddles two accelerations).
    ratio = np.stack([fric / lim.friction.bound, speed / lim.speed.bound,
                      torque / lim.torque.bound], -1)  # fmt: skip
    assert np.quantile(ratio.max(axis=1), 0.99) <= 1 + LIMIT_SLACK
    assert ratio[:, 1].max() <= 1 + 1e-9
    assert np.mean(ratio.max(axis=1) >= 0.9) > 0.9
    shares = optimal.binding.shares()
    assert set(shares) == {*LIMITS, "none"}
    assert shares["none"] < 0.1


def test_optimal_is_faster_than_uniform_and_report_is_plain_data(optimal, plans, tmp_path):
    src = plans["quintic"]
    uni = optimal.uniform
    assert uni.fits
    assert optimal.executed_duration < uni.needed * src.duration
    rep = time_plan_report(optimal)
    assert rep["law"] == "optimal" and rep["status"] == "ok"
    assert math.isclose(rep["executed_duration"], optimal.plan.duration)
    assert rep["uniform"]["duration"] == uni.scale * src.duration
    assert len(rep["binding_series"]["t"]) == len(rep["binding_series"]["active"])
    import json

    json.dumps(rep, allow_nan=False)
    png = plot_binding(optimal, tmp_path / "binding.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_uniform_law_and_infeasibility_are_statuses(plans, model):
    src = plans["quintic"]
    uni = time_plan(src, model.time_limits(), "uniform")
    assert uni.ok and uni.plan is src and uni.time_scale == uni.uniform.scale
    # A uniform factor too small for the limits: reported, naming the limit.
    bad = time_plan(src, model.time_limits(), "uniform", time_scale=1.0)
    assert bad.status is Status.INFEASIBLE and bad.binding_limit in LIMITS
    # No candidate fits (a ten-thousandth of the friction, and of the torque limit the MJCF
    # derives from it): not silently "ok", and the message names the binding limit.
    slippery = build_robot(k=K, mu=1e-4)
    none = time_plan(src, slippery.time_limits(), "uniform")
    assert none.status is Status.INFEASIBLE and none.binding_limit in LIMITS
    assert none.binding_limit in none.message
    assert none.uniform.needed > 10.0


def test_bad_options_raise_naming_the_field():
    with pytest.raises(ParameterError, match="friction_margin"):
        TimingOptions(friction_margin=0.0)
    with pytest.raises(ParameterError, match="time_law"):
        TimingOptions(law="fast")


def test_playback_plays_the_time_plan_by_default(plans, model):
    """play_plan without time_scale executes the time-optimal motion; MuJoCo follows it."""
    pb = play_plan(plans["quintic"], model)
    assert pb.status is Status.OK, pb.message
    assert pb.time_plan is not None and pb.time_plan.law == "optimal"
    assert pb.time_scale == 1.0
    err = np.abs(wrapped_difference(pb.trace.state, pb.trace.planned)).max()
    assert err < 1e-3


def test_figure_eights_are_traced_without_stopping_and_the_grid_is_converged(optimal, plans, model):
    """The two circles of a position iteration join smoothly: the re-timed motion keeps moving
    through the joint. A twice finer grid changes the duration by under 1 %."""
    joints = [
        seg.t0 + seg.pieces[0].duration for seg in optimal.plan.segments if len(seg.pieces) == 2
    ]
    assert joints
    q = optimal.plan.sample(np.array(joints)).rotor_speeds
    assert np.all(np.abs(q).max(axis=1) > 1.0)
    finer = time_plan(plans["quintic"], model.time_limits(), density=800)
    assert abs(finer.plan.duration - optimal.plan.duration) < 0.01 * optimal.plan.duration
