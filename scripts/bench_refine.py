"""Side-by-side benchmark: steering plan vs refined plan vs a cold-started optimal-control solver.

The baseline is the one of issue 10: direct multiple shooting (CasADi + IPOPT, RK4, N = 150) of the
same reduced model (12) with controls u = (ϑ̇, ϕ̇) piecewise constant, the same start, goal and
duration T as the steering plan, |ϑ|, |ϕ| ≤ 1.4, cold-started from a handful of guesses (the
straight line in the state space and fixed-seed perturbations of it). Its end speeds are free.

Printed, in one run: time to plan (wall and CPU seconds: the machine is shared), each quality
measure and the final error of the three, as ratios (refined / steering, refined / best cold
optimum), and how often a cold start lands in a worse optimum than the best one found (more than
1 % above it). A cold optimum counts as a solution only when its controls, re-integrated on the
original model (DOP853), reach the goal within the planner's tol: RK4 on 150 intervals lets IPOPT
exploit the discretisation error on fast motions, and such "optima" miss the goal by 0.05-0.5 m.
Both comparisons are printed (against valid optima, and against every IPOPT success).

Usage::

    python scripts/bench_refine.py                 # paper example + 8 random pairs, 4 guesses each
    python scripts/bench_refine.py --pairs 20 --guesses 4 --objective rolling_distance
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from sphere_rotors.interrupts import solve_interruptibly
from sphere_rotors.planning.model import rotor_speeds_from_inputs, state_derivative
from sphere_rotors.planning.params import RobotParams
from sphere_rotors.planning.planner import PlannerOptions, plan_motion
from sphere_rotors.planning.quality import plan_quality
from sphere_rotors.planning.refine import RefineOptions, refine_plan
from sphere_rotors.planning.state import wrapped_difference

N_SHOOTING = 150
MAX_THETA = 1.4


@dataclass(frozen=True)
class ColdResult:
    seconds: float
    cpu_seconds: float
    success: bool
    effort_T: float
    rolling_distance: float
    peak: float
    objective: float
    final_error: float  # the controls re-integrated (DOP853) against the goal


def _rk4(f, x, u, h):
    k1 = f(x, u)
    k2 = f(x + h / 2 * k1, u)
    k3 = f(x + h / 2 * k2, u)
    k4 = f(x + h * k3, u)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


class ColdSolver:
    """Direct multiple shooting of (12), built once per (k, R, c, T, objective)."""

    def __init__(self, params: RobotParams, T: float, objective: str, substeps: int = 1) -> None:
        k, R, c = params.k, params.R, params.c
        self.params, self.T, self.h = params, T, T / N_SHOOTING
        x, u = ca.SX.sym("x", 5), ca.SX.sym("u", 2)
        th, ph, ps = x[0], x[1], x[2]
        rhs = ca.vertcat(
            u[0], u[1],
            (1 - k) * ca.sin(ph) * u[0] + k * ca.tan(th) / ca.cos(ph) * u[1],
            R * (-ca.cos(ph) * ca.cos(ps) * u[0] + ca.sin(ps) * u[1]),
            R * (ca.cos(ph) * ca.sin(ps) * u[0] + ca.cos(ps) * u[1]),
        )  # fmt: skip
        f = ca.Function("f", [x, u], [rhs])
        q = ca.vertcat(u[1] / (c * ca.cos(th)), (u[0] - ca.tan(th) * ca.tan(ph) * u[1]) / c)
        if objective == "rolling_distance":
            L = R**2 * ((ca.cos(ph) * u[0]) ** 2 + u[1] ** 2)
        else:
            L = ca.sumsqr(q) * c**2  # scaled; reported unscaled below
        xe, hs = x, self.h / substeps
        for _ in range(substeps):  # RK4 steps per shooting interval (the issue's: 1)
            xe = _rk4(f, xe, u, hs)
        step = ca.Function("step", [x, u], [xe, L * self.h])
        X = ca.SX.sym("X", 5, N_SHOOTING + 1)
        U = ca.SX.sym("U", 2, N_SHOOTING)
        P = ca.SX.sym("P", 10)
        J, g = 0, [X[:, 0] - P[:5], X[:, -1] - P[5:]]
        for i in range(N_SHOOTING):
            xn, li = step(X[:, i], U[:, i])
            J += li
            g.append(X[:, i + 1] - xn)
        w = ca.vertcat(ca.vec(X), ca.vec(U))
        self.solver = solve_interruptibly(
            ca.nlpsol, "dms", "ipopt", {"x": w, "f": J, "g": ca.vertcat(*g), "p": P},
            {"ipopt.print_level": 0, "print_time": 0, "ipopt.max_iter": 3000, "ipopt.tol": 1e-8},
        )  # fmt: skip
        nX = 5 * (N_SHOOTING + 1)
        lb, ub = -np.inf * np.ones(w.shape[0]), np.inf * np.ones(w.shape[0])
        for j in (0, 1):
            lb[j:nX:5], ub[j:nX:5] = -MAX_THETA, MAX_THETA
        self.lbx, self.ubx, self.nX, self.ng = lb, ub, nX, sum(gi.shape[0] for gi in g)

    def solve(self, start, goal, guess_X, guess_U) -> tuple[ColdResult, np.ndarray, np.ndarray]:
        w0 = np.concatenate([guess_X.T.ravel(), guess_U.T.ravel()])
        t, c0 = time.perf_counter(), time.process_time()
        sol = solve_interruptibly(self.solver, x0=w0, p=np.concatenate([start, goal]),
                                  lbx=self.lbx, ubx=self.ubx, lbg=0.0, ubg=0.0)  # fmt: skip
        dt, cpu = time.perf_counter() - t, time.process_time() - c0
        ok = self.solver.stats()["success"]
        w = np.asarray(sol["x"]).ravel()
        X = w[: self.nX].reshape(N_SHOOTING + 1, 5)
        U = w[self.nX :].reshape(N_SHOOTING, 2)
        q = rotor_speeds_from_inputs(X[:-1], U, self.params.c)
        effort_T = float(np.sum(q * q) * self.h * self.T)
        dist = float(np.sum(np.hypot(np.cos(X[:-1, 1]) * U[:, 0], U[:, 1])) * self.h)
        # Re-integrate the piecewise-constant controls on the original model.
        x = np.asarray(start, dtype=float)
        for i in range(N_SHOOTING):
            x = solve_ivp(lambda _t, s, u=U[i]: state_derivative(s, u, self.params), (0, self.h),
                          x, method="DOP853", rtol=1e-11, atol=1e-12).y[:, -1]  # fmt: skip
        err = float(np.abs(wrapped_difference(x, goal)).max())
        return (
            ColdResult(
                dt, cpu, bool(ok), effort_T, dist, float(np.abs(q).max()), float(sol["f"]), err
            ),
            X,
            U,
        )


def cold_guesses(start, goal, T, n, rng):
    """The straight line in the state space, then fixed-seed perturbations of its controls."""
    s = np.linspace(0.0, 1.0, N_SHOOTING + 1)[:, None]
    X = start + s * (goal - start)
    U0 = np.tile((goal[:2] - start[:2]) / T, (N_SHOOTING, 1))
    out = [(X, U0)]
    for _ in range(n - 1):
        out.append((X, U0 + rng.normal(0.0, 2.0 / T, U0.shape)))
    return out


def random_pair(rng) -> tuple[np.ndarray, np.ndarray]:
    def state():
        return np.array([rng.uniform(-0.8, 0.8), rng.uniform(-0.8, 0.8),
                         rng.uniform(-math.pi, math.pi), rng.uniform(-3, 3), rng.uniform(-3, 3)])  # fmt: skip

    return state(), state()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=8)
    ap.add_argument("--guesses", type=int, default=4)
    ap.add_argument("--objective", default="rotor_effort",
                    choices=("rotor_effort", "rolling_distance"))  # fmt: skip
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--substeps", type=int, default=1,
                    help="RK4 steps per shooting interval of the cold solver (issue 10: 1)")  # fmt: skip
    args = ap.parse_args()
    params = RobotParams(k=2.5, c=0.02, R=1.0)
    rng = np.random.default_rng(args.seed)
    cases = [("paper", np.array([0, 0, 3 * math.pi / 4, 2, 2.0]), np.zeros(5))]
    cases += [(f"random{i}", *random_pair(rng)) for i in range(args.pairs)]
    key = "rotor_effort" if args.objective == "rotor_effort" else "rolling_distance"
    rows, worse, total, within, never_worse = [], 0, 0, 0, 0
    within_any, n_any, n_valid, wins_fit = 0, 0, 0, 0
    hdr = (f"{'case':<9} {'measure':<8} {'steering':>10} {'refined':>10} {'cold best':>10} "
           f"{'ref/steer':>9} {'ref/cold':>8}")  # fmt: skip
    print(f"objective {args.objective}; cold start: DMS N={N_SHOOTING}, RK4 x {args.substeps}, IPOPT, "
          f"|ϑ|,|ϕ| <= {MAX_THETA}, {args.guesses} guesses; k = 2.5, c = 0.02")  # fmt: skip
    for name, xs, xg in cases:
        opts = PlannerOptions(eta_law="constant", eta=0.6, timing="quintic")
        t = time.perf_counter()
        steer = plan_motion(xs, xg, params, opts)
        t_steer = time.perf_counter() - t
        if not steer.converged:
            print(f"{name}: steering did not converge ({steer.message}); skipped")
            continue
        qs = plan_quality(steer.plan)
        t, c0 = time.perf_counter(), time.process_time()
        ref = refine_plan(steer.plan, xg, RefineOptions(objective=args.objective, tol=opts.tol))
        t_ref, cpu_ref = time.perf_counter() - t, time.process_time() - c0
        qr = ref.quality
        goal_b = np.asarray(xg, float).copy()
        for j in (0, 2):  # the cold solver gets the goal on the branch the steering plan reached
            goal_b[j] += 2 * math.pi * round((steer.final_state[j] - goal_b[j]) / (2 * math.pi))
        cold = ColdSolver(params, steer.duration, args.objective, args.substeps)
        results = []
        for X, U in cold_guesses(xs, goal_b, steer.duration, args.guesses, rng):
            res, _, _ = cold.solve(xs, goal_b, X, U)
            results.append(res)

        def val(r):
            return r.effort_T if key == "rotor_effort" else r.rolling_distance

        ipopt_ok = [r for r in results if r.success]
        good = [r for r in ipopt_ok if r.final_error <= opts.tol]  # reach the goal when replayed
        rval = getattr(qr, key)
        never_worse += ref.converged and rval <= getattr(qs, key)
        if ipopt_ok:
            within_any += ref.converged and rval <= 1.2 * min(val(r) for r in ipopt_ok)
            n_any += 1
        if not good:
            print(f"{name}: no cold start reached the goal on replay "
                  f"({len(ipopt_ok)}/{len(results)} IPOPT successes)")  # fmt: skip
            rows.append(name)
            continue
        best = min(good, key=val)
        bval = val(best)
        worse += sum(val(r) > 1.01 * bval for r in good) + (len(results) - len(good))
        total += len(results)
        within += ref.converged and rval <= 1.2 * bval
        n_valid += 1
        t_cold = sum(r.seconds for r in results) / len(results)
        cpu_cold = sum(r.cpu_seconds for r in results) / len(results)
        lines = [
            ("wall [s]", t_steer, t_steer + t_ref, t_cold),
            ("cpu [s]", t_steer, t_steer + cpu_ref, cpu_cold),
            ("effort*T", qs.rotor_effort, qr.rotor_effort, best.effort_T),
            ("distance", qs.rolling_distance, qr.rolling_distance, best.rolling_distance),
            ("peak", qs.peak_rotor_speed, qr.peak_rotor_speed, best.peak),
            ("final er", steer.final_error, ref.final_error, best.final_error),
        ]
        print(hdr if not rows else "", end="\n" if not rows else "")
        for m, a, b, c in lines:
            print(f"{name:<9} {m:<8} {a:10.3e} {b:10.3e} {c:10.3e} {b / a:9.3f} {b / c:8.3f}")
        print(f"{name:<9} refine: {ref.status.value} ({ref.message}, winning start "
              f"{ref.best_start}); max|ϑ| {qr.max_abs_theta:.6f}, max|ϕ| {qr.max_abs_phi:.6f}; "
              "cold optima (replay error): "
              + ", ".join(f"{val(r):.4g} ({r.final_error:.0e})" + ("" if r.success else " failed")
                          for r in results))  # fmt: skip
        wins_fit += ref.best_start == 0
        rows.append(name)
    n = len(rows)
    print(
        f"\nrefined within 1.2x of the best cold optimum that reaches the goal: {within}/{n_valid}; "
        f"of the best IPOPT success (replay error ignored): {within_any}/{n_any}; never worse "
        f"than the steering plan: {never_worse}/{n}; the steering plan's fit won {wins_fit}/"
        f"{n_valid}; cold starts in a worse optimum (>1 % above the best, failed, or missing the "
        f"goal on replay): {worse}/{total}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
