"""Benchmark the minimum-time motion against the steering plan, the refinement and a direct solver.

Methods, on the paper case (k = 2.5, c = 0.021, from (0, 0, 3π/4, 2, 2) to rest at 0) and on
random pairs at 3, 10, 30 and 100 m (k 2.5, 4.4, 10; ϑ, ϕ uniform in (−1.3, 1.3), ψ in (−π, π),
the goal at the distance L in a random direction):

- ``steering``: :func:`sphere_rotors.planning.planner.plan_motion` with default options;
- ``refined``: the same refined for rotor effort (``optimize = "rotor_effort"``, planning/refine.py; it
  keeps the steering plan where it fails);
- ``motion``: the default, :func:`sphere_rotors.planning.methods.plan_by_method` with default
  options (the minimum-time plan of :mod:`sphere_rotors.planning.optimal`, or its steering fallback);
- ``direct``: a cold direct minimum-time solver written here, independent of the package's
  transcription: multiple shooting with RK4 (2 steps per interval) on the chart-free quaternion
  model, rotor accelerations piecewise constant, the same limits, N intervals growing with the
  distance, no cruise, best of 3 guesses (at rest, and two fixed-seed perturbations), IPOPT
  capped at 60 s per guess. Its controls are replayed by DOP853 to measure how far from the goal
  they end (it has no exact polish).

For each: the executed time in MuJoCo (``play_plan``: time-optimal timing under the default
margins; as in the pipeline, a run that fails by drifting alone is played again with LQR
tracking and judged with its correction gated: ``drift`` is then the open loop's largest error to
plan and ``δq max`` the largest correction [rad/s]), whether every gate passed, rolling distance, rotor effort × T, peak rotor speed (of the
executed timing), time to plan (wall; for ``motion`` the least of ``--repeats`` plans of the
pair, 3 by default, which must come back identical, with the first one's beside it: on this
shared virtual machine the same plan's time moves by up to 75 % from run to run, and the host's
load only adds; the machine is shared, say so when quoting) and the replay
error (the plan's rotor speeds integrated by DOP853, rtol 1e-12, on the pose ODE, against its
``final_state``). Ratios of ``motion`` to the others are printed per case and as medians, then
the issue's bars with PASS/FAIL: paper case executed ≤ 2.7 s with every gate; random pairs every
plan converged and passing the gates, executed ≤ 3 T_ref + 2 s (T_ref: rest to rest over L with
|a| ≤ μ g and |v| ≤ √2 R c ctrlrange), rolling ≤ 2L + 2πR, time to plan median ≤ 0.5 s and
max ≤ 2 s; and the peak actuator force measured in MuJoCo on every shipped scenario ≤ the force
margin + 1 %. Exit code 1 when a bar fails unless ``--no-fail``.

Usage::

    MUJOCO_GL=egl python scripts/bench_motion.py                  # 1 pair per (L, k): 12 pairs
    MUJOCO_GL=egl python scripts/bench_motion.py --pairs 2 --skip steering,refined
    MUJOCO_GL=egl python scripts/bench_motion.py --skip steering,refined,direct --cases \
        L100_k2.5_0,L100_k4.4_0,L100_k10_0,paper --closed-loop --no-scenarios
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import statistics
import sys
import time
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from sphere_rotors.interrupts import solve_interruptibly
from sphere_rotors.io.scenario_files import load_scenario, shipped_scenarios
from sphere_rotors.planning.feedback import FeedbackOptions
from sphere_rotors.planning.methods import plan_by_method
from sphere_rotors.planning.model import pose_derivative
from sphere_rotors.planning.optimal.motion import MotionOptions, bang_coast_bang
from sphere_rotors.planning.optimal.rotor_path import chain
from sphere_rotors.planning.optimal.transcription import _problem
from sphere_rotors.planning.orientation import orientation_matrix, quaternion_from_matrix
from sphere_rotors.planning.params import ParameterError
from sphere_rotors.planning.plan import Plan, Segment
from sphere_rotors.planning.planner import PlannerOptions, plan_motion
from sphere_rotors.planning.quality import plan_quality
from sphere_rotors.planning.schema import from_table
from sphere_rotors.planning.state import wrapped_difference
from sphere_rotors.planning.timing import FORCE_MARGIN, TimeLimits
from sphere_rotors.simulation.checks import check_run
from sphere_rotors.simulation.faults import Faults
from sphere_rotors.simulation.pipeline import robot_for, run_pipeline
from sphere_rotors.simulation.plant import PlantRun
from sphere_rotors.simulation.playback import play_plan
from sphere_rotors.simulation.robot import SimRobot, build_robot
from sphere_rotors.simulation.tracking import play_tracked

METHODS = ("steering", "refined", "motion", "direct")
DISTANCES = (3.0, 10.0, 30.0, 100.0)
KS = (2.5, 4.4, 10.0)
#: Seed of the random pairs (``cases``).
SEED = 16
PAPER = ((0.0, 0.0, 3 * math.pi / 4, 2.0, 2.0), (0.0, 0.0, 0.0, 0.0, 0.0))


def _cpu() -> float:
    """CPU seconds of this process and of its waited-for children: the guesses the optimiser
    solves ahead run in forked processes (``planning.optimal.speculation``)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


@dataclass
class Row:
    case: str
    method: str
    status: str
    plan_seconds: float
    cpu_seconds: float = math.nan
    executed: float = math.nan
    passed: bool = False
    rolling: float = math.nan
    effort: float = math.nan
    peak: float = math.nan
    replay: float = math.nan
    goal_error: float = math.nan
    actuator: float = math.nan
    why: str = ""
    first_seconds: float = math.nan  # the first of the repeated plans (plan_seconds: the least)
    open_loop: float = math.nan  # the open loop's largest error to plan when it drifted
    correction: float = math.nan  # then the tracked run's largest LQR correction [rad/s]


def replay_error(plan: Plan) -> float:
    """End of the plan's rotor speeds integrated by DOP853 (rtol 1e-12) on the pose ODE against
    ``plan.final_state`` (largest of the orientation matrix entries and the centre)."""
    p = plan.params
    s = np.asarray(plan.start)
    y = np.concatenate([orientation_matrix(*s[:3]).ravel(), s[3:5]])
    for seg in plan.segments:
        for piece in seg.pieces:
            cuts = getattr(piece, "knots", np.array([0.0, piece.duration]))

            def rhs(t, yy, piece=piece):
                d_rot, d_xy = pose_derivative(yy[:9].reshape(3, 3),
                                              piece.rotor_speeds(np.array([t]), p.c)[0], p)  # fmt: skip
                return np.concatenate([d_rot.ravel(), d_xy])

            for a, b in itertools.pairwise(cuts):
                y = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=1e-12, atol=1e-13).y[:, -1]
    end = np.asarray(plan.final_state)
    return max(float(np.abs(y[:9].reshape(3, 3) - orientation_matrix(*end[:3])).max()),
               float(np.abs(y[9:] - end[3:5]).max()))  # fmt: skip


def execute(row: Row, plan: Plan, robot: SimRobot, goal) -> Row:
    """Play ``plan`` time-optimally in MuJoCo and fill in the measures; as the pipeline does
    with default options, an open loop that fails by drifting alone is played again with LQR
    tracking and that run is judged (``[simulation] track_drift``)."""
    pb = play_plan(plan, robot)
    checks = check_run(pb, robot)
    if checks.drift_only:
        row.open_loop = max(checks.gates.max_error)
        run = PlantRun(robot, Faults(), 0, plan.start, goal)
        pb = play_tracked(plan, pb, robot, run, FeedbackOptions())
        checks = check_run(pb, robot)
        row.correction = checks.gates.correction_max
    timed = pb.time_plan.plan if pb.time_plan is not None else plan
    q = plan_quality(timed)
    row.executed = pb.time_plan.executed_duration if pb.time_plan is not None else math.nan
    row.passed = checks.passed
    row.rolling, row.effort, row.peak = q.rolling_distance, q.rotor_effort, q.peak_rotor_speed
    row.actuator = pb.actuator_peak
    row.goal_error = float(np.abs(wrapped_difference(pb.final_state, goal)).max())
    if not checks.passed:
        row.why = "; ".join(checks.reasons)[:160]
    return row


# ----------------------------------------------------------------------------------------------
# The direct solver (independent of sphere_rotors.planning.optimal)


class Direct:
    """Multiple shooting (RK4) of the minimum-time problem on the quaternion model."""

    def __init__(self, n: int) -> None:
        import casadi as ca

        self.n = n
        P = ca.SX.sym("P", 6)  # k, c q̇max, A0 / q̇max, friction bound, 1/A0, —
        q, v, a, h = ca.SX.sym("q", 4), ca.SX.sym("v", 2), ca.SX.sym("a", 2), ca.SX.sym("h")

        def cols(qq):
            w, x, y, z = qq[0], qq[1], qq[2], qq[3]
            return (ca.vertcat(1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)),
                    ca.vertcat(2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)))  # fmt: skip

        def omega(qq, vv):
            n1, n2 = cols(qq)
            hv = vv[0] * n1 + vv[1] * n2
            return -P[1] * ca.vertcat(hv[0], hv[1], P[0] * hv[2]), n1, n2

        def f(qq, vv):
            w = omega(qq, vv)[0]
            wq = ca.vertcat(0, w)
            prod = ca.vertcat(-ca.dot(wq[1:], qq[1:]), qq[0] * wq[1:] + ca.cross(wq[1:], qq[1:]))
            return ca.vertcat(0.5 * prod, w[1], -w[0])

        x = ca.vertcat(q, ca.SX.zeros(2))
        vv, sub = v, 2
        for _ in range(sub):
            hs = h / sub
            vm, ve = vv + 0.5 * hs * P[2] * a, vv + hs * P[2] * a
            k1 = f(x[:4], vv)
            k2 = f(x[:4] + 0.5 * hs * k1[:4], vm)
            k3 = f(x[:4] + 0.5 * hs * k2[:4], vm)
            k4 = f(x[:4] + hs * k3[:4], ve)
            x = x + hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            vv = ve
        F = ca.Function("F", [q, v, a, h, P], [x, vv])
        w, n1, n2 = omega(q, v)
        acc = P[2] * a
        hd = acc[0] * n1 + acc[1] * n2 + v[0] * ca.cross(w, n1) + v[1] * ca.cross(w, n2)
        wd = -P[1] * ca.vertcat(hd[0], hd[1], P[0] * hd[2])
        G = ca.Function("G", [q, v, a, P], [ca.vertcat((wd[0] ** 2 + wd[1] ** 2) / P[3] ** 2,
                                                        a[0] + P[4] * ca.dot(n1, wd),
                                                        a[1] + P[4] * ca.dot(n2, wd))])  # fmt: skip
        X, U, T = ca.MX.sym("X", 8, n + 1), ca.MX.sym("U", 2, n), ca.MX.sym("T")
        S, Pm = ca.MX.sym("S", 12), ca.MX.sym("Pm", 6)
        xn, vn = F.map(n)(X[:4, :-1], X[6:, :-1], U, T / n, Pm)
        qg = S[6:10]
        conj = ca.vertcat(qg[0], -qg[1], -qg[2], -qg[3])
        qe = X[:4, -1]
        err = ca.vertcat(conj[0] * qe[1:] + qe[0] * conj[1:] + ca.cross(conj[1:], qe[1:]))
        eq = [ca.vec(X[:4, 1:] - xn[:4, :]), ca.vec(X[4:6, 1:] - X[4:6, :-1] - xn[4:6, :]),
              ca.vec(X[6:, 1:] - vn), X[:4, 0] - S[:4], X[4:6, 0] - S[4:6], X[6:, 0], X[6:, -1],
              err, X[4:6, -1] - S[10:12]]  # fmt: skip
        Gm = G.map(n)
        ineq = [ca.vec(Gm(X[:4, :-1], X[6:, :-1], U, Pm)), ca.vec(Gm(X[:4, 1:], X[6:, 1:], U, Pm))]
        self.neq = sum(int(e.shape[0]) for e in eq)
        self.nin = sum(int(e.shape[0]) for e in ineq)
        wv = ca.vertcat(ca.vec(X), ca.vec(U), T)
        nlp = {"x": wv, "f": T + 1e-4 * ca.sumsqr(U), "g": ca.vertcat(*eq, *ineq),
               "p": ca.vertcat(S, Pm)}  # fmt: skip
        self.solver = solve_interruptibly(
            ca.nlpsol, "direct", "ipopt", nlp,
            {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes", "expand": True,
             "ipopt.max_iter": 1000, "ipopt.tol": 1e-6, "ipopt.max_cpu_time": 60.0},
        )  # fmt: skip
        self.nw = int(wv.shape[0])

    def solve(self, start, goal, params, limits: TimeLimits, rng) -> tuple[Plan | None, str]:
        n = self.n
        R = params.R
        a0 = limits.torque.accel
        P = np.array([params.k, params.c * limits.speed.bound, a0 / limits.speed.bound,
                      limits.friction.roll_accel(R), 1 / a0, 0.0])  # fmt: skip
        qs = quaternion_from_matrix(orientation_matrix(*start[:3]))
        qg = quaternion_from_matrix(orientation_matrix(*goal[:3]))
        S = np.concatenate([qs, np.asarray(start[3:5]) / R, qg, np.asarray(goal[3:5]) / R])
        L = float(np.hypot(*(np.asarray(goal[3:5]) - start[3:5])))
        T0 = 1.5 * bang_coast_bang(L, limits.friction.centre_accel, math.sqrt(2) * R * P[1]) + 1.0
        lbx, ubx = np.full(self.nw, -np.inf), np.full(self.nw, np.inf)
        nX = 8 * (n + 1)
        for j in (6, 7):
            lbx[j:nX:8], ubx[j:nX:8] = -1.0, 1.0
        lbx[-1], ubx[-1] = 0.05, 200.0
        lbg = np.concatenate([np.zeros(self.neq), np.tile([-np.inf, -1.0, -1.0], 2 * n)])
        ubg = np.concatenate([np.zeros(self.neq), np.ones(self.nin)])
        best = None
        for guess in range(3):
            X = np.zeros((n + 1, 8))
            X[:, :4] = qs
            s = np.linspace(0.0, 1.0, n + 1)[:, None]
            X[:, 4:6] = S[4:6] + s * (S[10:12] - S[4:6])
            U = np.zeros((n, 2)) if guess == 0 else 0.3 * rng.standard_normal((n, 2))
            sol = solve_interruptibly(self.solver, x0=np.concatenate([X.ravel(), U.ravel(), [T0]]),
                                      p=np.concatenate([S, P]), lbx=lbx, ubx=ubx, lbg=lbg,
                                      ubg=ubg)  # fmt: skip
            if not self.solver.stats()["success"]:
                continue
            w = np.asarray(sol["x"]).ravel()
            if best is None or w[-1] < best[-1]:
                best = w
        if best is None:
            return None, "no guess converged"
        nodes = best[:nX].reshape(n + 1, 8)
        knots = np.linspace(0.0, best[-1], n + 1)
        piece = chain(start, [("direct", knots, nodes[:, 6:8] * limits.speed.bound)], params)[0]
        plan = Plan(params=params, start=tuple(map(float, start)),
                    segments=(Segment("direct", 0, 0.0, (piece,)),))  # fmt: skip
        return plan, "converged"


# ----------------------------------------------------------------------------------------------


def cases(pairs: int, seed: int) -> list[tuple[str, float, float, tuple, tuple]]:
    out = [("paper", 2.5, math.hypot(2, 2), *PAPER)]
    for i, L in enumerate(DISTANCES):
        for j, k in enumerate(KS):
            rng = np.random.default_rng([seed, i, j])
            for m in range(pairs):
                b = rng.uniform(-math.pi, math.pi)
                s = (*rng.uniform(-1.3, 1.3, 2), rng.uniform(-math.pi, math.pi), 0.0, 0.0)
                g = (*rng.uniform(-1.3, 1.3, 2), rng.uniform(-math.pi, math.pi),
                     L * math.cos(b), L * math.sin(b))  # fmt: skip
                out.append((f"L{L:g}_k{k:g}_{m}", k, L, tuple(map(float, s)), tuple(map(float, g))))
    return out


def motion_options(text: str) -> MotionOptions:
    """``field=value,...`` as :class:`MotionOptions`, through the options schema (an unknown
    field or a bad value raises ParameterError naming it)."""
    data: dict = {}
    for item in filter(None, text.split(",")):
        key, sep, value = item.partition("=")
        if not sep:
            raise ParameterError(f"{item!r} is not field=value")
        low = value.strip().lower()
        data[key.strip()] = (low == "true" if low in ("true", "false")
                             else int(low) if low.lstrip("-").isdigit() else float(low))  # fmt: skip
    return from_table(MotionOptions, data, number=lambda v, _key: float(v))


def motion_options_arg(text: str, flag: str) -> MotionOptions | None:
    """:func:`motion_options` of a command-line value, or None after saying on stderr what is
    wrong with it (the caller exits 2)."""
    try:
        return motion_options(text)
    except (ParameterError, ValueError) as e:
        print(f"error: {flag}: {e}", file=sys.stderr)
        return None


def run_case(name, k, L, start, goal, robot, skip, direct_cache, rng, repeats=1,
             motion: MotionOptions | None = None) -> list[Row]:  # fmt: skip
    rows = []
    lim = robot.time_limits()
    p = robot.planner_params
    wall = time.perf_counter()
    steer = plan_motion(start, goal, p)
    t_steer = time.perf_counter() - wall
    if "steering" not in skip:
        rows.append(execute(Row(name, "steering", steer.status.value, t_steer), steer.plan, robot,
                            goal))  # fmt: skip
    if "refined" not in skip:
        wall = time.perf_counter()
        ref = plan_motion(start, goal, p, PlannerOptions(optimize="rotor_effort"))
        row = Row(name, "refined", ref.status.value, time.perf_counter() - wall)
        if ref.refinement is not None and not ref.refinement.converged:
            row.status = f"steering ({ref.refinement.status.value})"
        done = [r for r in rows if r.method == "steering"]
        if row.status.startswith("steering") and done:  # the same plan: reuse its run
            for name_ in ("executed", "passed", "rolling", "effort", "peak", "actuator",
                          "goal_error", "why"):  # fmt: skip
                setattr(row, name_, getattr(done[0], name_))
            rows.append(row)
        else:
            rows.append(execute(row, ref.plan, robot, goal))
    # The default: plan_by_method with default options (method "optimal"; it plans the steering
    # fallback itself, so its time includes the steering's).
    # The time to plan is the least of ``repeats`` plans (timeit's rule: the host's noise only
    # adds; the same plan must come back each time), the first one's kept beside it.
    times = []
    for i in range(repeats):
        wall, cpu = time.perf_counter(), _cpu()
        again = plan_by_method(start, goal, p, PlannerOptions(), lim, motion=motion)
        times.append((time.perf_counter() - wall, _cpu() - cpu))
        if i == 0:
            mot = again
        elif again.final_state != mot.final_state or again.plan.duration != mot.plan.duration:
            raise SystemExit(f"{name}: planning is not reproducible (repeat {i})")
    best = min(times)
    row = Row(name, "motion", mot.method, best[0], best[1], first_seconds=times[0][0])
    row.replay = replay_error(mot.plan) if mot.method == "optimal" else math.nan
    rows.append(execute(row, mot.plan, robot, goal))
    if "direct" not in skip and L <= 30.0:
        n = int(min(200, max(40, 6 * L)))
        if n not in direct_cache:
            direct_cache[n] = Direct(n)
        wall = time.perf_counter()
        plan, status = direct_cache[n].solve(np.asarray(start), np.asarray(goal), p, lim, rng)
        row = Row(name, "direct", status, time.perf_counter() - wall)
        if plan is not None:
            row.replay = float(np.abs(wrapped_difference(plan.final_state, goal)).max())
            rows.append(execute(row, plan, robot, goal))
        else:
            rows.append(row)
    return rows


def show(rows: list[Row]) -> None:
    print(f"{'case':<14} {'method':<9} {'status':<22} {'plan s':>7} {'first':>6} {'cpu s':>6} {'exec s':>8} {'gates':>5} "
          f"{'rolling':>8} {'effort·T':>10} {'peak':>7} {'replay':>8} {'act.':>5} "
          f"{'drift':>8} {'δq max':>8}")  # fmt: skip
    for r in rows:
        print(f"{r.case:<14} {r.method:<9} {r.status[:22]:<22} {r.plan_seconds:7.3f} {r.first_seconds:6.3f} {r.cpu_seconds:6.3f} "
              f"{r.executed:8.3f} {('yes' if r.passed else 'no'):>5} {r.rolling:8.2f} "
              f"{r.effort:10.3e} {r.peak:7.1f} {r.replay:8.1e} {r.actuator:5.3f} "
              f"{r.open_loop:8.1e} {r.correction:8.1e}"
              + (f"  {r.why}" if r.why else ""))  # fmt: skip


def closed_loop_rows(chosen: list[tuple[str, float, float, tuple, tuple]]) -> None:
    """The pairs ``chosen`` (rows of :func:`cases`) through the closed loop (``[simulation]
    closed_loop = true``, exact model, default options): the pipeline's open loop and the loop
    on the same plant."""
    from sphere_rotors.io.scenario_files import parse_scenario

    print("\nopen-loop failures again through the closed loop (exact model, default options):")
    for name, k, _L, s, g in chosen:
        data = {"name": name, "start": list(s), "goal": list(g),
                "simulation": {"closed_loop": True}}  # fmt: skip
        if k != 4.4:  # 4.4: the shipped model (k = 4.40213), as in the bench above
            data["robot"] = {"k": k}
        wall = time.perf_counter()
        run = run_pipeline(parse_scenario(data))
        cl = run.closed_loop
        print(f"  {name:<14} passed {run.passed}  error to goal {max(cl.errors):.2e} (open loop "
              f"{max(run.goal_error):.2e})  tracking max {max(cl.tracking_error):.2e}  plans "
              f"{cl.iterations['plans']}  stretches {cl.iterations['stretches']}  "
              f"{time.perf_counter() - wall:.1f} s wall")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=1, help="random pairs per (L, k) cell")
    ap.add_argument("--seed", type=int, default=SEED)
    ap.add_argument("--skip", default="", help="comma-separated methods to leave out")
    ap.add_argument("--no-scenarios", action="store_true", help="skip the shipped scenarios")
    ap.add_argument("--no-fail", action="store_true", help="always exit 0")
    ap.add_argument("--cases", default="", help="comma-separated case names to run (default all)")
    ap.add_argument(
        "--repeats",
        type=int,
        default=3,
        help="plans per pair for the time to plan (the least counts; default 3)",
    )
    ap.add_argument("--closed-loop", action="store_true",
                    help="run the random pairs whose open-loop run fails a gate again through the "
                    "closed loop (exact model; not part of the bars)")  # fmt: skip
    ap.add_argument("--motion-option", default="",
                    help="field=value,... of the optimiser's options (MotionOptions) for the "
                    "motion method, e.g. stall_stop=true (default: the defaults)")  # fmt: skip
    args = ap.parse_args(argv)
    motion = motion_options_arg(args.motion_option, "--motion-option")
    if motion is None:
        return 2
    skip = {s for s in args.skip.split(",") if s}
    print(f"load average at the start: {' '.join(f'{x:.2f}' for x in os.getloadavg())} (2 cores)")
    wall = time.perf_counter()
    _problem(MotionOptions().intervals)  # the NLP is built once per process
    print(f"CasADi NLP build (once per process, not in the times below): "
          f"{time.perf_counter() - wall:.2f} s")  # fmt: skip
    robots = {k: build_robot(k=None if k == 4.4 else k) for k in KS}
    paper_robot = robot_for(load_scenario("paper_k2.5"))
    rng = np.random.default_rng(args.seed)
    direct_cache: dict[int, Direct] = {}
    rows: list[Row] = []
    refs: dict[str, float] = {}
    chosen = {c for c in args.cases.split(",") if c}
    ran = {}
    for name, k, L, s, g in cases(args.pairs, args.seed):
        if chosen and name not in chosen:
            continue
        ran[name] = (name, k, L, s, g)
        robot = paper_robot if name == "paper" else robots[k]
        pr = robot.params
        refs[name] = bang_coast_bang(L, robot.mu * robot.gravity,
                                     math.sqrt(2) * pr.R * pr.c * robot.ctrl_limit)  # fmt: skip
        out = run_case(name, k, L, s, g, robot, skip, direct_cache, rng, max(1, args.repeats),
                       motion)  # fmt: skip
        rows.extend(out)
        show(out)
        sys.stdout.flush()
    print()
    show(rows)
    by = {(r.case, r.method): r for r in rows}
    print("\nratios motion / other (median over cases where both ran):")
    for other in METHODS:
        if other == "motion":
            continue
        for field in ("executed", "rolling", "effort", "peak", "plan_seconds"):
            vals = [getattr(by[c, "motion"], field) / getattr(by[c, other], field)
                    for c in refs if (c, other) in by and (c, "motion") in by
                    and math.isfinite(getattr(by[c, other], field))
                    and getattr(by[c, other], field) > 0]  # fmt: skip
            if vals:
                print(
                    f"  {field:<12} vs {other:<9} median {statistics.median(vals):8.3f}  "
                    f"range {min(vals):.3f} - {max(vals):.3f}  ({len(vals)} cases)"
                )
    ok = True

    def bar(good: bool, text: str) -> None:
        nonlocal ok
        ok &= good
        print(f"{'PASS' if good else 'FAIL'} {text}")

    print("\nbars (the issue's):")
    m = {c: by[c, "motion"] for c in refs}
    if "paper" in m:
        pp = m["paper"]
        bar(
            pp.passed and pp.executed <= 2.7,
            f"paper case executed {pp.executed:.3f} s ≤ 2.7 s, every gate passed: {pp.passed}",
        )
    rand = [c for c in refs if c != "paper"]
    if rand:  # the random pairs' bars (none when --cases names only the paper case)
        conv = [c for c in rand if m[c].status == "optimal"]
        bar(
            len(conv) == len(rand),
            f"random pairs converged (optimal plan): {len(conv)}/{len(rand)}",
        )
        gates = [c for c in rand if m[c].passed]
        bar(len(gates) == len(rand), f"random pairs passing every MuJoCo gate: {len(gates)}/{len(rand)} "
            f"(failed: {', '.join(c for c in rand if not m[c].passed) or 'none'})")  # fmt: skip
        worst = max(m[c].executed / (3 * refs[c] + 2) for c in rand)
        bar(worst <= 1.0, f"executed ≤ 3 T_ref + 2 s: worst {worst:.3f} of it; executed / T_ref "
            f"median {statistics.median(m[c].executed / refs[c] for c in rand):.2f} (goal 1.5)")  # fmt: skip
        lengths = {c: float(c.split("_")[0][1:]) for c in rand}
        worst = max(m[c].rolling / (2 * lengths[c] + 2 * math.pi) for c in rand)
        bar(worst <= 1.0, f"rolling ≤ 2L + 2πR: worst {worst:.3f} of it")
        secs = [m[c].plan_seconds for c in rand]
        first = [m[c].first_seconds for c in rand]
        bar(
            statistics.median(secs) <= 0.5 and max(secs) <= 2.0,
            f"time to plan median {statistics.median(secs):.3f} s ≤ 0.5, max {max(secs):.3f} s ≤ 2 "
            f"(least of {max(1, args.repeats)} plans; the first ones: median "
            f"{statistics.median(first):.3f} s, max {max(first):.3f} s)",
        )
    reps = [m[c].replay for c in refs if math.isfinite(m[c].replay)]
    if reps:
        bar(max(reps) <= 1e-8, f"replay error (DOP853) max {max(reps):.2e} ≤ 1e-8")
    if args.closed_loop:
        closed_loop_rows([ran[c] for c in rand if not m[c].passed])
    if not args.no_scenarios:
        print("\npeak actuator force / forcerange on the shipped scenarios (their own planner):")
        worst = 0.0
        for path in shipped_scenarios():
            sc = load_scenario(str(path))
            run = run_pipeline(sc)
            worst = max(worst, run.playback.actuator_peak)
            ck = run.checks
            print(f"  {sc.name:<24} {run.playback.actuator_peak:.4f}  passed {run.passed}  "
                  f"{run.plan.method:<8} executed {run.playback.executed_duration:7.2f} s  max "
                  f"error to plan {max(ck.gates.max_error):.1e}  friction {ck.gates.friction_demand_max:.3f}"
                  f" μ  slip {ck.gates.slip_max:.1e} m/s")  # fmt: skip
        bar(worst <= FORCE_MARGIN * 1.01, f"peak actuator force {worst:.4f} ≤ {FORCE_MARGIN} + 1 %")
    return 0 if ok or args.no_fail else 1


if __name__ == "__main__":
    sys.exit(main())
