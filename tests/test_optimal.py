"""The minimum-time planner (sphere_rotors.planning.optimal): its states are the original model's solution
(independent DOP853 replay), it crosses the singular line, respects the limits, is deterministic,
reaches 100 m and every k, and falls back to the steering plan with a reason."""

from __future__ import annotations

import itertools
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sphere_rotors.io.scenario_files import load_scenario
from sphere_rotors.planning.model import pose_derivative
from sphere_rotors.planning.optimal.motion import (
    MotionOptions,
    bang_coast_bang,
    plan_fastest,
)
from sphere_rotors.planning.optimal.rotor_path import SplitPlan, chain, split_plan
from sphere_rotors.planning.optimal.speculation import WORKERS_ENV
from sphere_rotors.planning.orientation import orientation_matrix
from sphere_rotors.planning.params import ParameterError, RobotParams
from sphere_rotors.planning.quality import plan_quality
from sphere_rotors.planning.state import wrapped_difference
from sphere_rotors.planning.status import Status
from sphere_rotors.planning.timing import time_plan
from sphere_rotors.simulation.pipeline import robot_for
from sphere_rotors.simulation.robot import build_robot

from .support import CRUISE_PAIR_K10, L100_K10_11

PAPER_START = (0.0, 0.0, 3 * math.pi / 4, 2.0, 2.0)
ORIGIN = (0.0, 0.0, 0.0, 0.0, 0.0)
#: The issue's bar: replay of the rotor speeds ends within this of ``final_state``.
REPLAY_TOL = 1e-8
#: The polish puts the end on the goal to about this (state units).
POLISH_TOL = 1e-9


def replay(plan) -> tuple[np.ndarray, np.ndarray]:
    """The plan's rotor speeds integrated by DOP853 (rtol 1e-12) on the pose ODE of
    ``model.pose_derivative``, restarted at every knot (the speeds have kinks there); the end
    orientation matrix and centre."""
    p = plan.params
    s = np.asarray(plan.start)
    y = np.concatenate([orientation_matrix(*s[:3]).ravel(), s[3:5]])
    for seg in plan.segments:
        for piece in seg.pieces:

            def rhs(t, yy, piece=piece):
                rot = yy[:9].reshape(3, 3)
                q = piece.rotor_speeds(np.array([t]), p.c)[0]
                d_rot, d_xy = pose_derivative(rot, q, p)
                return np.concatenate([d_rot.ravel(), d_xy])

            for a, b in zip(piece.knots[:-1], piece.knots[1:], strict=True):
                y = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=1e-12, atol=1e-13).y[:, -1]
    return y[:9].reshape(3, 3), y[9:]


def replay_error(plan) -> float:
    rot, xy = replay(plan)
    end = np.asarray(plan.final_state)
    return max(float(np.abs(rot - orientation_matrix(*end[:3])).max()),
               float(np.abs(xy - end[3:5]).max()))  # fmt: skip


@pytest.fixture(scope="module")
def paper_robot():
    return robot_for(load_scenario("paper_k2.5"))  # k = 2.5, c = 0.021


@pytest.fixture(scope="module")
def paper(paper_robot):
    return plan_fastest(PAPER_START, ORIGIN, paper_robot.planner_params, paper_robot.time_limits())


@pytest.fixture(scope="module")
def default_robot():
    return build_robot()


def test_rotor_path_is_the_model_solution():
    """Piecewise-linear rotor speeds (fast, k = 10, R = 1.3) integrated by the cascade match
    DOP853 on the pose ODE at the end and inside a knot interval."""
    p = RobotParams(k=10.0, c=0.027, R=1.3)
    rng = np.random.default_rng(1)
    knots = np.concatenate([[0.0], np.cumsum(rng.uniform(0.05, 0.3, 20))])
    speeds = rng.uniform(-160, 160, (21, 2))
    s0 = np.array([0.4, -0.3, 2.0, 1.0, -2.0])
    piece = chain(s0, [("optimal", knots, speeds)], p)[0]
    assert np.allclose(piece.state(0.0), s0, atol=1e-14)

    def rhs(t, y):
        d_rot, d_xy = pose_derivative(y[:9].reshape(3, 3), piece.rotor_speeds(t, p.c), p)
        return np.concatenate([d_rot.ravel(), d_xy])

    y = np.concatenate([orientation_matrix(*s0[:3]).ravel(), s0[3:]])
    stop = 0.5 * (knots[7] + knots[8])
    for a, b in itertools.pairwise(knots):
        if a < stop < b:
            mid = solve_ivp(rhs, (a, stop), y, method="DOP853", rtol=1e-13, atol=1e-14).y[:, -1]
            rot, xy = piece.pose(stop)
            assert np.abs(rot - mid[:9].reshape(3, 3)).max() < 1e-10
            assert np.abs(xy - mid[9:]).max() < 1e-10
        y = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=1e-13, atol=1e-14).y[:, -1]
    rot, xy = piece.pose(piece.duration)
    assert np.abs(rot - y[:9].reshape(3, 3)).max() < 1e-10
    assert np.abs(xy - y[9:]).max() < 1e-10
    # Another rotor ratio: the same path needs c q̇ unchanged.
    assert np.allclose(piece.rotor_speeds(1.0, 2 * p.c), 0.5 * piece.rotor_speeds(1.0, p.c))


def test_paper_case_is_exact_crosses_the_singular_line_and_rests_at_both_ends(paper):
    assert paper.status is Status.CONVERGED and paper.method == "optimal", paper.message
    assert paper.final_error <= POLISH_TOL
    assert replay_error(paper.plan) <= REPLAY_TOL
    t = np.linspace(0.0, paper.plan.duration, 4001)
    x = paper.plan.state(t)
    assert np.abs(x[:, 0]).max() > math.pi / 2  # through the singular line, not around it
    assert np.abs(x[:, 1]).max() <= math.pi / 2 - MotionOptions().chart_margin + 1e-3
    q = paper.plan.rotor_speeds(np.array([0.0, paper.plan.duration]))
    assert np.abs(q).max() < 1e-9
    # The joint optimum under the margins is 2.45 s (independent direct solutions, the issue).
    assert paper.duration < 2.6


def test_time_plan_respects_the_limits_and_finds_little_to_gain(paper, paper_robot):
    """TOPP-RA (what playback applies) re-times the optimal path within the limits and ends within
    a per cent of the optimiser's own timing: path and timing were optimised together."""
    tp = time_plan(paper.plan, paper_robot.time_limits())
    assert tp.ok, tp.message
    assert tp.binding.ratio.max() <= 1.0 + 1e-5  # TOPP-RA's own tolerance
    assert abs(tp.executed_duration - paper.duration) <= 0.01 * paper.duration


def test_the_plan_is_deterministic(paper, paper_robot):
    again = plan_fastest(PAPER_START, ORIGIN, paper_robot.planner_params, paper_robot.time_limits())
    assert again.duration == paper.duration
    t = np.linspace(0.0, paper.plan.duration, 777)
    assert np.array_equal(again.plan.rotor_speeds(t), paper.plan.rotor_speeds(t))
    assert np.array_equal(again.plan.state(t), paper.plan.state(t))


@pytest.mark.slow
def test_hundred_metres_by_whole_turns(default_robot):
    start = (0.3, -0.2, 1.0, 0.0, 0.0)
    goal = (-0.5, 0.4, -2.0, 60.0, 80.0)
    res = plan_fastest(start, goal, default_robot.planner_params, default_robot.time_limits())
    assert res.converged and res.method == "optimal", res.message
    assert res.turns >= 10
    assert [s.part for s in res.plan.segments] == ["optimal", "cruise", "optimal"]
    assert replay_error(res.plan) <= REPLAY_TOL
    p = default_robot.params
    t_ref = bang_coast_bang(100.0, default_robot.mu * default_robot.gravity,
                            math.sqrt(2) * p.R * p.c * default_robot.ctrl_limit)  # fmt: skip
    assert res.duration <= 1.5 * t_ref + 2.0
    assert plan_quality(res.plan).rolling_distance <= 2 * 100.0 + 2 * math.pi * p.R


@pytest.mark.parametrize("k", [2.5, 10.0])
def test_any_k_of_the_mjcf_variants(k):
    robot = build_robot(k=k)
    start, goal = (0.5, -0.4, 1.0, 1.0, -1.0), (-0.6, 0.5, -2.0, -1.0, 1.5)
    res = plan_fastest(start, goal, robot.planner_params, robot.time_limits())
    assert res.converged and res.method == "optimal", res.message
    assert max(abs(e) for e in wrapped_difference(res.plan.final_state, goal)) <= POLISH_TOL


@pytest.mark.slow
def test_falls_back_to_the_steering_plan_and_says_why(paper_robot):
    """A time cap at the rigorous lower bound leaves no feasible optimum: the steering plan is
    returned (converged) with the status ``fallback`` and the reason."""
    opts = MotionOptions(starts=1, time_cap=1.0, time_slack=0.0)
    res = plan_fastest(PAPER_START, ORIGIN, paper_robot.planner_params, paper_robot.time_limits(),
                       opts)  # fmt: skip
    assert res.method == "steering" and res.status is Status.FALLBACK and not res.converged
    assert res.steering.converged and res.plan is res.steering.plan
    assert "steering plan kept: no guess converged within the time cap" in res.message
    assert res.to_dict()["status"] == "fallback"


def test_bad_options_are_refused():
    with pytest.raises(ParameterError, match="intervals"):
        MotionOptions(intervals=2)
    with pytest.raises(ParameterError, match="chart_margin"):
        MotionOptions(chart_margin=0.0)


@pytest.mark.parametrize("span", [0.05, 0.3])
def test_a_split_plan_is_the_same_motion_in_short_segments(paper, span):
    """The closed loop executes a minimum-time plan a few short segments at a time: cut at knots
    (and inside longer intervals), it is the same motion with the same rotor speeds, and every
    segment is the model's solution from where the previous one ended (DOP853 replay)."""
    plan = paper.plan
    parts = split_plan(plan, span)
    assert len(parts.segments) >= math.ceil(plan.duration / span)
    assert max(s.duration for s in parts.segments) <= span * (1 + 1e-9)
    assert parts.duration == pytest.approx(plan.duration, abs=1e-12)
    t = np.linspace(0.0, plan.duration, 3001)
    assert np.abs(parts.state(t) - plan.state(t)).max() <= 1e-12
    assert np.abs(parts.rotor_speeds(t) - plan.rotor_speeds(t)).max() <= 1e-9
    assert [s.part for s in parts.segments] == ["optimal"] * len(parts.segments)
    assert replay_error(parts) <= REPLAY_TOL
    with pytest.raises(ValueError, match="span"):
        split_plan(plan, 0.0)


def test_the_lazy_split_integrates_only_what_is_asked_and_gives_the_same_numbers(paper):
    """SplitPlan (the closed loop's) cuts as split_plan does but integrates a part only when it
    is first indexed, in order from the previous part's end: the segments it gives are
    split_plan's to the last bit (times, knots, speeds, end states)."""
    plan = paper.plan
    eager = split_plan(plan, 0.02).segments
    lazy = SplitPlan(plan, 0.02)
    assert len(lazy) == len(eager) > 100
    assert lazy.params is plan.params and lazy.start == plan.start and lazy.timing == plan.timing
    cuts = list({id(cut[0]): cut[0] for *_, cut in lazy._rows}.values())  # one per piece
    assert len(cuts) == 2
    assert all(not c.parts for c in cuts)  # nothing integrated yet
    first = lazy[:3]
    assert sum(len(c.parts) for c in cuts) == 3  # the first three parts, of the first piece
    assert lazy[-1] is lazy[len(lazy) - 1] and first[0] is lazy[0]
    with pytest.raises(IndexError):
        lazy[len(lazy)]
    for a, b in zip(lazy, eager, strict=True):
        (pa,), (pb,) = a.pieces, b.pieces
        assert (a.part, a.iteration, a.t0) == (b.part, b.iteration, b.t0)
        assert np.array_equal(pa.knots, pb.knots) and np.array_equal(pa.speeds, pb.speeds)
        assert a.final_state == b.final_state


@pytest.mark.slow
def test_a_straight_roll_along_x_converges(default_robot):
    """From the pole straight along x (an exactly symmetric problem): over 3 m IPOPT stalls on
    the straight guess, and the same guess perturbed (the second guess) converges (under the
    direct transcription every unperturbed guess stalled). Over 100 m it used to fall back to
    a 334 s steering plan; it converges on its first guess."""
    lim = default_robot.time_limits()
    near = plan_fastest((0.0, 0.0, 0.0, 3.0, 0.0), ORIGIN, default_robot.planner_params, lim)
    assert near.converged and near.method == "optimal", near.message
    assert near.starts == 2  # the straight guess, then the straight guess perturbed
    assert max(near.errors) <= POLISH_TOL
    assert near.duration <= 3 * near.lower_bound + 2.0  # the bar on executed time
    far = plan_fastest((0.0, 0.0, 0.0, 100.0, 0.0), ORIGIN, default_robot.planner_params, lim)
    assert far.converged and far.method == "optimal", far.message
    assert max(far.errors) <= POLISH_TOL
    assert far.duration <= 1.5 * far.lower_bound


@pytest.mark.slow
@pytest.mark.parametrize(
    ("k", "start", "goal", "turns", "starts", "bound"),
    [
        # L100_k2.5_7: the first guess with the 14 cruise turns the distance suggests hits
        # IPOPT's iteration limit, and the first guess with 15 (the second guess) converges
        # (with 13 it converges too).
        (2.5, (0.41697431736728663, -0.7302543694185522, 0.5180396210416442, 0.0, 0.0),
         (-1.0229050398174147, -0.3077890713016106, -1.5865704684171835, -97.66352128027546,
          -21.490384155179292), 15, 2, 1.2),
        # L100_k10_11: the first guesses with 13 turns and with 12 hit the limit (as do nine of
        # the other twelve guesses, so the plan took 6.1 s when the split of 14 came last), and
        # that with 14, now the second guess, converges.
        (10.0, *L100_K10_11, 14, 2, 1.2),
    ],
    ids=["turn_more_second", "turn_more_second_where_fewer_fails"],
)  # fmt: skip
def test_a_neighbouring_split_converges_where_the_first_guess_fails(
    k, start, goal, turns, starts, bound
):
    """bench_motion's pairs (seed 16, twelve pairs per cell) whose first guess fails: the
    splits with a cruise turn more, then a turn fewer, are tried next."""
    robot = build_robot(k=k)
    res = plan_fastest(start, goal, robot.planner_params, robot.time_limits())
    assert res.converged and res.method == "optimal", res.message
    assert (res.turns, res.starts) == (turns, starts)
    assert max(res.errors) <= POLISH_TOL
    assert res.duration <= bound * res.lower_bound
    assert sum(s.part == "cruise" for s in res.plan.segments) == 1


def test_each_cruise_junction_is_a_guess(monkeypatch):
    """With a cruise, a round's guesses are the four junction orientations of
    ``seeds.cruise_pose`` (under the direct transcription one 30 m pair at k = 10 needed the
    fourth), all different, with the splits of a turn more and of a turn fewer second and third
    (then the first guess perturbed); without a cruise, the three lateral bends. Every solve is
    made to fail, so every guess of both rounds is seen."""
    from sphere_rotors.planning.optimal import motion
    from sphere_rotors.planning.optimal.transcription import Solution

    seen: list[tuple[int, np.ndarray]] = []

    def failing(n, boundary, scaling, seed, **kw):
        seen.append((int(boundary[-1]), seed[0][n, :4].copy()))  # (turns, junction quaternion)
        return Solution(False, "spied", 0, 0.0, seed[0], seed[2], (1.0, 1.0), 0.0, math.nan)

    monkeypatch.setattr(motion, "solve", failing)
    # The spy records in this process: no guess solved ahead in a forked one (the order seen
    # then is test_speculation's).
    monkeypatch.setenv(WORKERS_ENV, "1")
    robot = build_robot(k=10.0)
    lim, (start, goal) = robot.time_limits(), CRUISE_PAIR_K10
    res = plan_fastest(start, goal, robot.planner_params, lim)
    assert res.method == "steering" and "spied" in res.message
    turns = seen[0][0]
    assert turns >= 2 and [t for t, _ in seen[:4]] == [turns, turns + 1, turns - 1, turns]
    assert np.array_equal(seen[0][1], seen[3][1])  # the perturbation leaves the junction alone
    assert all(t == turns for t, _ in seen[4:7])
    first = np.array([seen[0][1]] + [q for _, q in seen[4:7]])
    assert first.shape == (4, 4)
    unit = first / np.linalg.norm(first, axis=1, keepdims=True)
    overlap = np.abs(unit @ unit.T)  # |cos| of half the angle between two junction orientations
    assert np.all(overlap[~np.eye(4, dtype=bool)] < 1 - 1e-6)
    assert len(seen) == 2 + 4 * 4  # the two neighbours, then two rounds of eight
    seen.clear()
    plan_fastest(start, (-0.96, -1.16, -1.12, 1.2, -0.8), robot.planner_params, lim)
    assert len(seen) == 4 * 3 and all(t == 0 for t, _ in seen)


@pytest.mark.slow
def test_the_perturbed_round_is_tried():
    """bench_motion's pair L3_k2.5_10 (seed 16, twelve pairs per cell): the straight guess and
    both lateral bends hit IPOPT's iteration limit, and the straight guess perturbed converges.
    It is tried second: the plan takes one failed guess (250 iterations) instead of three."""
    robot = build_robot(k=2.5)
    start = (-1.1031810487101168, -0.9341482133909953, 2.3785796739251257, 0.0, 0.0)
    goal = (-0.17230906812576108, -0.9791821473655626, 2.6701858971664274, 1.7064795267002304,
            2.467372615749992)  # fmt: skip
    res = plan_fastest(start, goal, robot.planner_params, robot.time_limits())
    assert res.converged and res.method == "optimal", res.message
    assert (res.turns, res.starts) == (0, 2)
    assert max(res.errors) <= POLISH_TOL
    assert res.duration <= 1.5 * res.lower_bound + 2.0


_BITS = """
from sphere_rotors.planning.optimal.motion import plan_fastest
from sphere_rotors.simulation.robot import build_robot
robot = build_robot(k=4.0)
r = plan_fastest([0.156, -0.055, -0.378, 0.0, 0.0], [0.0, 0.0, 0.0, -1.226, 0.323],
                 robot.planner_params, robot.time_limits())
print(r.plan.duration.hex(), *(float(v).hex() for v in r.plan.final_state))
"""


@pytest.mark.slow
@pytest.mark.parametrize(("x", "guess"), [(1e-3, 3), (0.0, 1)])
def test_a_reorientation_in_place_converges_under_the_relaxed_cap(x, guess):
    """The reorientation needs 2.31 s; with the centres 1 mm apart the plain cap is 1.6 × 0.029
    + 2 = 2.05 s: with one guess per round both rounds under it fail and the first under the
    relaxed cap converges (it used to fall back to the steering plan after 6 failed guesses).
    With the centres equal (a zero rest-to-rest bound) it starts under the relaxed cap. The plans
    are exact, and the report has no ratio to a zero bound (which raised ZeroDivisionError
    whenever an in-place motion converged)."""
    robot = build_robot(k=2.5, c=0.02)
    opts = MotionOptions(starts=1)
    res = plan_fastest((0.0, 0.3, 0.05, x, 0.0), ORIGIN, robot.planner_params,
                       robot.time_limits(), opts)  # fmt: skip
    assert res.converged and res.method == "optimal", res.message
    plain_cap = opts.time_cap * res.lower_bound + opts.time_slack
    assert res.starts == guess and plain_cap < res.duration <= 2 * opts.time_slack
    assert (res.lower_bound == 0.0) == (x == 0.0)
    assert max(res.errors) <= POLISH_TOL
    assert replay_error(res.plan) <= REPLAY_TOL
    assert ("× the rest-to-rest" in res.message) == (x > 0)


def test_plan_of_an_in_place_goal_on_the_command_line(capsys):
    """The default robot's in-place goal converges under the plain cap (a perturbed guess); the
    command printed a ZeroDivisionError traceback for it."""
    from sphere_rotors.cli import main

    code = main(["plan", "--start", "0.2,0,0,0,0", "--goal", "0,0,0,0,0", "--json"])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert '"method": "optimal"' in out.out and "Traceback" not in out.err


def _plan_bits(threads):
    env = {
        k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")
    }
    if threads is not None:
        env["OPENBLAS_NUM_THREADS"] = str(threads)
    out = subprocess.run([sys.executable, "-c", _BITS], env=env, capture_output=True, text=True,
                         check=True, timeout=300)  # fmt: skip
    return out.stdout.split()


@pytest.mark.slow
def test_plans_do_not_depend_on_the_blas_threads():
    # casadi's own OpenBLAS (under IPOPT's MUMPS) sums in another order on two threads, and the
    # closed loop amplifies last-bit differences, so a plan must not depend on the thread count
    # (play and a campaign's Dask worker would disagree). The default is one thread; with the
    # quasi-Newton Hessian the factorizations stay below OpenBLAS's threading sizes, and one and
    # two threads give the same bits (with exact Hessians they differed).
    default = _plan_bits(None)
    assert default == _plan_bits(1)
    assert default == _plan_bits(2)


@pytest.mark.slow
def test_the_guess_study_solves_each_guess_as_the_optimiser_would(tmp_path):
    """``scripts/study_guesses.py`` (the measurement behind the guess order): on the paper case
    its first guess is the one ``plan_fastest`` takes (the same iterations and duration), and
    every solve of the JSON carries its outcome, iterations and, asked for, IPOPT's history."""
    script = os.path.join(os.path.dirname(__file__), "..", "scripts", "study_guesses.py")
    out = tmp_path / "guesses.json"
    proc = subprocess.run([sys.executable, script, "--cases", "paper", "--guesses", "2",
                           "--history", "--out", str(out)], capture_output=True, text=True,
                          timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "first guesses 1/1" in proc.stdout, proc.stdout
    (pair,) = json.loads(out.read_text())["pairs"]
    first, second = pair["guesses"]
    robot = build_robot(k=2.5)  # the benchmark's robots
    ref = plan_fastest(PAPER_START, ORIGIN, robot.planner_params, robot.time_limits())
    assert ref.starts == 1 and first["plan"] and first["iterations"] == ref.iterations
    assert first["duration"] == ref.duration
    assert second["iterations"] > 0 and len(second["history"]["inf_pr"]) == second["iterations"] + 1
    # --plans: plan_fastest itself, the same guess and iterations.
    proc = subprocess.run([sys.executable, script, "--cases", "paper", "--plans"],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert f"optimal  1 guesses, {ref.iterations} iterations" in proc.stdout, proc.stdout
    assert "1 pairs: time to plan median" in proc.stdout
    assert "0 kept the steering plan" in proc.stdout


def test_the_stall_stop_takes_the_same_optimum_in_fewer_iterations(default_robot):
    """``stall_stop`` only decides where IPOPT's iterates stop: on a pair whose solve spends a
    long tail refining the dual (bench_motion's L10_k4.4_0, 195 iterations by default) it stops
    sooner, at a plan as fast to within the solver's tolerance, just as exact and as
    reproducible."""
    start = (1.159748556509138, -1.1621669641676817, 2.287252804377095, 0.0, 0.0)
    goal = (1.0680292569395837, 0.6327616257739255, 1.6838751049095944, 0.17861071250899668,
            -9.998404783433056)  # fmt: skip
    p, lim = default_robot.planner_params, default_robot.time_limits()
    base = plan_fastest(start, goal, p, lim)
    stall = plan_fastest(start, goal, p, lim, MotionOptions(stall_stop=True))
    assert base.method == stall.method == "optimal", (base.message, stall.message)
    assert stall.iterations < base.iterations
    assert stall.duration <= base.duration * (1 + 1e-3)
    assert stall.final_error <= POLISH_TOL
    again = plan_fastest(start, goal, p, lim, MotionOptions(stall_stop=True))
    assert again.duration == stall.duration and again.final_state == stall.final_state
