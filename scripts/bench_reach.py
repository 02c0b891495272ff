"""Reach benchmark (issue 9): how often the default planner reaches random goals, and honestly.

Random start/goal pairs: ϑ, ϕ uniform in (−1.3, 1.3), ψ in (−π, π), x, y in (−L, L), for every
L in {1, 3, 10, 30} and k in {0, 2.5, 4.4, 10} (R = 1, c = 0.1), each pair planned twice:

* ``auto``: default options (``eta_law = "auto"``, the automatic step law);
* ``constant``: the paper's constant law with the default η = 0.6.

Printed per (L, k): the fraction of ``auto`` plans that converged (bar: ≥ 99.5 % over all pairs),
the same for ``constant``, and the median ratio of motion durations auto/constant over the pairs
where the constant law converges (bar: ≤ 1). Honesty: the rotor speeds of every ``auto`` plan
(all pairs, or every ``--check-every``-th) are integrated with ``solve_ivp`` (DOP853, rtol 1e-13)
on the original model in its rotor-speed form ``ẋ = H(x) q̇`` (``model.control_matrix_H``,
eqs. (7)-(8), independent of the input transform (11) and of the planner's quadrature); the end
must agree with ``final_state`` to 1e-8, and a plan that says ``converged`` must be within the
planner's tolerance of the goal when recomputed this way (ψ within tol, (x, y) within
tol (1 + R α), α the goal's distance to the south pole: the final roll turns the residual).

Deterministic (seeded); exit code 1 if a bar fails (``--no-fail`` to only print). Usage::

    .venv/bin/python scripts/bench_reach.py [--pairs 63] [--workers 2] [--check-every 1]
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from numpy.polynomial import chebyshev as C
from scipy.integrate import solve_ivp

from sphere_rotors.planning.model import control_matrix_H
from sphere_rotors.planning.params import RobotParams
from sphere_rotors.planning.planner import (
    PlannerOptions,
    PlanResult,
    plan_motion,
    wrapped_difference,
)

LS: tuple[float, ...] = (1.0, 3.0, 10.0, 30.0)
KS: tuple[float, ...] = (0.0, 2.5, 4.4, 10.0)
ANGLE = 1.3
C_ROTOR = 0.1
BAR_CONVERGED = 0.995
#: |H-integrated end − final_state| allowed (the planner's quadrature is ~1e-13 per piece).
HONEST_TOL = 1e-8
IVP_RTOL, IVP_ATOL = 1e-13, 1e-13
#: Degree of the per-piece Chebyshev interpolant of the rotor speeds fed to solve_ivp.
INTERP_DEG = 64
DEGREES = np.arange(INTERP_DEG + 1)


def random_pair(rng: np.random.Generator, L: float) -> tuple[np.ndarray, np.ndarray]:
    """One start/goal pair as in issue 9."""

    def state() -> np.ndarray:
        return np.r_[rng.uniform(-ANGLE, ANGLE, 2), rng.uniform(-math.pi, math.pi),
                     rng.uniform(-L, L, 2)]  # fmt: skip

    return state(), state()


def pairs(n_per_cell: int, seed: int) -> list[tuple[float, float, int, np.ndarray, np.ndarray]]:
    """All (L, k, index, start, goal), seeded per cell so cells do not depend on each other."""
    out = []
    for i, L in enumerate(LS):
        for j, k in enumerate(KS):
            rng = np.random.default_rng([seed, i, j])
            for n in range(n_per_cell):
                s, g = random_pair(rng, L)
                out.append((L, k, n, s, g))
    return out


def h_matrix(x: np.ndarray, k: float, c: float, R: float) -> tuple[tuple[float, ...], ...]:
    """``H(x)`` of (7)-(8) in scalar arithmetic (numpy's per-call overhead dominates a 5 × 2
    matrix); :func:`check_h_matrix` compares it with ``model.control_matrix_H``."""
    st, ct = math.sin(x[0]), math.cos(x[0])
    sp, cp = math.sin(x[1]), math.cos(x[1])
    ss, cs = math.sin(x[2]), math.cos(x[2])
    n1x, n1y = ct * cs + st * sp * ss, -ct * ss + st * sp * cs
    n2x, n2y = cp * ss, cp * cs
    return (
        (c * st * sp / cp, c),
        (c * ct, 0.0),
        (c * st * (sp * sp + k * cp * cp) / cp, c * (1.0 - k) * sp),
        (-c * R * n1y, -c * R * n2y),
        (c * R * n1x, c * R * n2x),
    )


def check_h_matrix(rng: np.random.Generator, n: int = 200) -> float:
    """Largest |h_matrix − control_matrix_H| over random states and parameters."""
    worst = 0.0
    for _ in range(n):
        x = np.r_[rng.uniform(-1.4, 1.4, 2), rng.uniform(-4, 4, 3)]
        p = RobotParams(R=float(rng.uniform(0.2, 2)), k=float(rng.choice(KS)), c=C_ROTOR)
        ref = control_matrix_H(x, p)
        worst = max(worst, float(np.abs(np.array(h_matrix(x, p.k, p.c, p.R)) - ref).max()))
    return worst


def integrate_rotor_speeds(result: PlanResult) -> tuple[np.ndarray, float]:
    """End state of ``ẋ = H(x) q̇`` driven by the plan's rotor speeds, piece by piece.

    Returns the end state and the worst relative error of the rotor-speed interpolant against
    the plan at random check points.
    """
    plan = result.plan
    params, c = plan.params, plan.params.c
    x = np.asarray(plan.start, dtype=float)
    rng = np.random.default_rng(0)
    worst = 0.0
    for seg in plan.segments:
        if plan.timing != "linear":
            raise ValueError("the check drives pieces in nominal time (linear timing)")
        for piece in seg.pieces:
            T = piece.duration
            coef = C.chebinterpolate(
                lambda s, p=piece, T=T: p.rotor_speeds((s + 1.0) * 0.5 * T, c), INTERP_DEG
            )
            tc = rng.uniform(0.0, T, 3)
            ref = piece.rotor_speeds(tc, c)
            got = C.chebval(2.0 * tc / T - 1.0, coef).T
            worst = max(worst, float(np.abs(got - ref).max() / max(1.0, np.abs(ref).max())))

            def rhs(t: float, y: np.ndarray, coef=coef, T=T) -> list[float]:
                # T_m(x) = cos(m arccos x): one vector operation instead of chebval's loop
                a = math.acos(min(1.0, max(-1.0, 2.0 * t / T - 1.0)))
                q1, q2 = np.cos(DEGREES * a) @ coef
                return [a * q1 + b * q2 for a, b in h_matrix(y, params.k, c, params.R)]

            sol = solve_ivp(rhs, (0.0, T), x, method="DOP853", rtol=IVP_RTOL, atol=IVP_ATOL)
            if not sol.success:
                raise RuntimeError(sol.message)
            x = sol.y[:, -1]
    return x, worst


def run_pair(task: tuple, constant: bool = True) -> dict:
    """Plan one pair with the default law (and the constant law unless ``constant`` is False);
    check the default plan by integrating its rotor speeds when the task says so."""
    L, k, n, s, g, check = task
    params = RobotParams(R=1.0, k=k, c=C_ROTOR)
    auto = plan_motion(s, g, params, PlannerOptions())
    const = plan_motion(s, g, params, PlannerOptions(eta_law="constant")) if constant else auto
    row = {
        "L": L, "k": k, "n": n, "start": s.tolist(), "goal": g.tolist(),
        "auto_status": auto.status.value, "auto_converged": auto.converged,
        "auto_duration": auto.duration, "auto_iterations": auto.iterations,
        "auto_rejected": sum(p.steering.rejected for p in auto.parts if p.steering),
        "auto_seconds": auto.plan_seconds, "auto_message": auto.message,
        "const_status": const.status.value, "const_converged": const.converged,
        "const_duration": const.duration, "const_iterations": const.iterations,
        "const_seconds": const.plan_seconds,
        "checked": False,
    }  # fmt: skip
    if check:
        end, worst = integrate_rotor_speeds(auto)
        d = wrapped_difference(end, auto.final_state)
        e = np.abs(wrapped_difference(end, g))
        alpha = math.acos(math.cos(g[0]) * math.cos(g[1]))
        tol = auto.options.tol
        within = bool(
            e[0] < 1e-7 and e[1] < 1e-7 and e[2] < tol + 1e-7
            and math.hypot(e[3], e[4]) < tol * (1.0 + params.R * alpha) + 1e-7
        )  # fmt: skip
        row.update(checked=True, honest_diff=float(np.abs(d).max()), interp_err=worst,
                   recomputed_errors=e.tolist(), within_tol=within)  # fmt: skip
    return row


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=63, help="pairs per (L, k) cell (16 cells)")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--check-every", type=int, default=1,
                    help="integrate the rotor speeds of every n-th default plan (1: all)")  # fmt: skip
    ap.add_argument("--no-fail", action="store_true")
    args = ap.parse_args(argv)
    tasks = [(L, k, n, s, g, n % args.check_every == 0) for L, k, n, s, g in
             pairs(args.pairs, args.seed)]  # fmt: skip
    wall = time.perf_counter()
    if args.workers > 1:
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            rows = list(pool.map(run_pair, tasks, chunksize=4))
    else:
        rows = [run_pair(t) for t in tasks]
    wall = time.perf_counter() - wall
    h_err = check_h_matrix(np.random.default_rng(args.seed))
    ok = h_err < 1e-13

    print(f"scalar H against model.control_matrix_H: max difference {h_err:.1e}")
    print(f"{len(rows)} pairs ({args.pairs} per cell, seed {args.seed}), R = 1, c = {C_ROTOR}; "
          f"{wall:.0f} s on {args.workers} worker(s)\n")  # fmt: skip
    print(
        "| L | k | auto converged | constant converged | median duration auto/constant "
        "(both converged) | median auto iterations | median auto duration [s] |"
    )
    print("|---|---|---|---|---|---|---|")
    ratios_all: list[float] = []
    for L in LS:
        for k in KS:
            cell = [r for r in rows if r["L"] == L and r["k"] == k]
            na = sum(r["auto_converged"] for r in cell)
            nc = sum(r["const_converged"] for r in cell)
            ratios = [r["auto_duration"] / r["const_duration"] for r in cell
                      if r["const_converged"] and r["auto_converged"] and r["const_duration"] > 0]  # fmt: skip
            ratios_all += ratios
            med = f"{statistics.median(ratios):.2f} (n = {len(ratios)})" if ratios else "–"
            print(
                f"| {L:g} | {k:g} | {na}/{len(cell)} | {nc}/{len(cell)} | {med} | "
                f"{statistics.median(r['auto_iterations'] for r in cell):g} | "
                f"{statistics.median(r['auto_duration'] for r in cell):.1f} |"
            )
    for L in LS:
        cell = [r for r in rows if r["L"] == L]
        print(
            f"L = {L:g}: auto {sum(r['auto_converged'] for r in cell)}/{len(cell)}, "
            f"constant {sum(r['const_converged'] for r in cell)}/{len(cell)}"
        )
    n_auto = sum(r["auto_converged"] for r in rows)
    frac = n_auto / len(rows)
    print(f"\nauto (default) converged: {n_auto}/{len(rows)} = {100 * frac:.2f} % "
          f"(bar ≥ {100 * BAR_CONVERGED:g} %)")  # fmt: skip
    ok &= frac >= BAR_CONVERGED
    if ratios_all:
        med = statistics.median(ratios_all)
        print(f"median motion duration auto/constant where the constant law converges: {med:.3f} "
              f"over {len(ratios_all)} pairs (bar ≤ 1); quartiles "
              f"{np.percentile(ratios_all, 25):.3f}, {np.percentile(ratios_all, 75):.3f}")  # fmt: skip
        ok &= med <= 1.0
    for law in ("auto", "const"):
        secs = [r[f"{law}_seconds"] for r in rows]
        print(
            f"plan time {law}: median {1e3 * statistics.median(secs):.1f} ms, max {max(secs):.2f} s"
        )
    print(f"auto: candidates rejected per plan, median "
          f"{statistics.median(r['auto_rejected'] for r in rows):g}, "
          f"max {max(r['auto_rejected'] for r in rows)}")  # fmt: skip
    checked = [r for r in rows if r["checked"]]
    if checked:
        worst = max(r["honest_diff"] for r in checked)
        lying = [r for r in checked if r["auto_converged"] and not r["within_tol"]]
        print(f"\nhonesty: {len(checked)} default plans integrated with solve_ivp on ẋ = H(x) q̇: "
              f"max |end − final_state| = {worst:.1e} (bar ≤ {HONEST_TOL:g}); max interpolant "
              f"error {max(r['interp_err'] for r in checked):.1e}; converged but not within "
              f"tol when recomputed: {len(lying)}")  # fmt: skip
        ok &= worst <= HONEST_TOL and not lying
    fails = [r for r in rows if not r["auto_converged"]]
    for r in fails[:20]:
        print(f"  not converged: L = {r['L']:g}, k = {r['k']:g}, start {np.round(r['start'], 4)}, "
              f"goal {np.round(r['goal'], 4)}: {r['auto_message']}")  # fmt: skip
    if not ok and not args.no_fail:
        print("\nsome bars FAILED")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
