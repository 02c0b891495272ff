"""Benchmark the planner's exact Chebyshev integration against the strongest straightforward
baseline.

**Baseline** (what a competent implementer writes first): the same iterative steering loop (same
controls from ``heading_step`` / ``position_step``, same stopping rules, same step law), each
circle of the original model (12) in its triangular form integrated by
``scipy.integrate.solve_ivp(method="DOP853", rtol=1e-11, atol=1e-12)`` with a right-hand side in
scalar ``math`` arithmetic (``ẋ = g1(x) u1 + g2(x) u2`` with the circle's closed-form inputs; no
numpy call per evaluation). **Ours**: ``sphere_rotors.planning.steering`` (exact Chebyshev quadrature of
the triangular system, :mod:`sphere_rotors.planning.quadrature`). Measured:

(a) planning the paper example with the paper's constant law (both parts of the nontrivial
    manoeuvre), ours vs baseline, and the agreement of the iteration end states with the baseline
    and with a tighter rtol = 1e-13 reference; the bar is ≥ 20×;
(b) the same example with the automatic law (default), ours vs the baseline running the same
    automatic law (acceptance test, backtracking, growth);
(c) the Fig. 8 sweep (4 k × 24 η, cap 100, constant law), ours vs baseline; the baseline runs on
    a subset of the points when it would take too long, and the full-sweep time is extrapolated.

Exit code 1 if a bar fails (``--no-fail`` to just print). No assertion on absolute times. Usage::

    .venv/bin/python scripts/bench_planner.py [--no-fail] [--profile] [--repeat 5]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import math
import pstats
import statistics
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from sphere_rotors import reproduction as rp
from sphere_rotors.planning.params import RobotParams
from sphere_rotors.planning.steering import (
    GOOD_FRACTION,
    HALF_PI,
    MAX_BACKTRACKS,
    RHO_GROW,
    RHO_SHRINK,
    Circle,
    PartResult,
    SteeringOptions,
    heading_step,
    iteration_budget,
    part_error,
    position_step,
    steer_heading,
    steer_position,
    step_radius,
)

BAR_EXAMPLE = 20.0
BAR_SWEEP = 15.0
BASE_RTOL, BASE_ATOL = 1e-11, 1e-12
REF_RTOL, REF_ATOL = 1e-13, 1e-14


# --------------------------------------------------------------------------------------------
# Baseline: the same steering loop, circles integrated by solve_ivp


def circle_rhs(c: Circle, params: RobotParams) -> Callable[[float, NDArray], list[float]]:
    """Right-hand side of (12) under the circle ``c``, in scalar arithmetic:
    g1 = (1, 0, (1 − k) sin ϕ, −R cos ϕ cos ψ, R cos ϕ sin ψ), g2 = (0, 1, k tan ϑ / cos ϕ,
    R sin ψ, R cos ψ), u = r (cos(θ + σ ω t), sin(θ + σ ω t))."""
    k, R = params.k, params.R
    r, th0, w = c.r, c.theta, c.sigma * c.omega
    cos, sin, tan = math.cos, math.sin, math.tan

    def rhs(t: float, x: NDArray) -> list[float]:
        a = th0 + w * t
        u1, u2 = r * cos(a), r * sin(a)
        cph, sps, cps = cos(x[1]), sin(x[2]), cos(x[2])
        return [
            u1,
            u2,
            (1.0 - k) * sin(x[1]) * u1 + k * tan(x[0]) / cph * u2,
            R * (-cph * cps * u1 + sps * u2),
            R * (cph * sps * u1 + cps * u2),
        ]

    return rhs


def integrate_circle_ivp(
    c: Circle, start: NDArray[np.float64], params: RobotParams, rtol: float, atol: float
) -> NDArray[np.float64]:
    """End state of the original model (12) under the circle controls ``c`` (DOP853)."""
    sol = solve_ivp(circle_rhs(c, params), (0.0, c.duration), start, method="DOP853",
                    rtol=rtol, atol=atol)  # fmt: skip
    if not sol.success:
        raise RuntimeError(sol.message)
    return sol.y[:, -1]


def _circles(part: str, x: NDArray, goal, params: RobotParams, options: SteeringOptions,
             eta: float | None = None) -> tuple[Circle, ...]:  # fmt: skip
    if part == "heading":
        return (heading_step(x, goal, params, options, eta)[0],)
    return position_step(x, goal, params, options, eta)[:2]


def baseline_auto_part(
    part: str,
    start: Sequence[float],
    goal: float | Sequence[float],
    params: RobotParams,
    options: SteeringOptions,
    rtol: float = BASE_RTOL,
    atol: float = BASE_ATOL,
) -> tuple[str, list[NDArray[np.float64]], int]:
    """The automatic law of ``steering_iteration`` (same step bound, acceptance, backtracking,
    growth and budget) with solve_ivp per circle."""
    state = np.asarray(start, dtype=float)
    g = float(goal) if part == "heading" else np.asarray(goal, dtype=float)  # type: ignore[arg-type]
    err0 = part_error(part, state, g)
    budget, rho, ends, n_circles, i = 50, options.max_radius, [], 0, 0
    while True:
        err = part_error(part, state, g)
        if err < options.tol:
            return "converged", ends, n_circles
        if i == budget:
            return "max_iterations", ends, n_circles
        if part == "heading":
            m1 = abs(g - state[2]) / abs(2.0 * params.k - 1.0)
        else:
            m1 = float(np.hypot(*position_step(state, g, params, options, 1.0)[3]))
        for _ in range(MAX_BACKTRACKS + 1):
            eta_rho = (math.pi * rho**2 if part == "heading" else 2.0 * math.pi * rho**3) / m1
            eta = min(options.eta_max, eta_rho)
            circles = _circles(part, state, g, params, options, eta)
            radius = step_radius(part, eta * m1)
            x = state
            if max(max(c.excursion) for c in circles) < HALF_PI:
                for c in circles:
                    x = integrate_circle_ivp(c, x, params, rtol, atol)
                    n_circles += 1
                gain = err - part_error(part, x, g)
                if gain >= options.contraction * eta * err:
                    good = eta_rho < options.eta_max and gain >= GOOD_FRACTION * eta * err
                    rho = min(options.max_radius, RHO_GROW * rho) if good else rho
                    break
            rho = RHO_SHRINK * min(rho, radius)
        else:
            return "diverged", ends, n_circles
        if i == 0:
            budget = 1 + iteration_budget(part_error(part, x, g), err0 - part_error(part, x, g),
                                          options)  # fmt: skip
        state = np.array(x, dtype=float)
        ends.append(state)
        i += 1


def baseline_part(
    part: str,
    start: Sequence[float],
    goal: float | Sequence[float],
    params: RobotParams,
    options: SteeringOptions,
    rtol: float = BASE_RTOL,
    atol: float = BASE_ATOL,
) -> tuple[str, list[NDArray[np.float64]], int]:
    """The steering loop of :mod:`sphere_rotors.planning.steering` with solve_ivp per circle.

    Same stopping rules as ``_run_part``: tolerance, iteration cap, divergence (error above
    ``divergence_factor`` × the initial error, or no new minimum for ``stall_iterations``), and
    the singular-line check on the circle excursion.

    Returns
    -------
    status : str
    ends : list of ndarray
        State after every iteration.
    circles : int
        Number of circles integrated.
    """
    state = np.asarray(start, dtype=float)
    if part == "heading":
        psi_goal = float(goal)  # type: ignore[arg-type]

        def error(x: NDArray[np.float64]) -> float:
            return abs(psi_goal - x[2])

        def step(x: NDArray[np.float64]) -> tuple[Circle, ...]:
            return (heading_step(x, psi_goal, params, options)[0],)
    else:
        g = np.asarray(goal, dtype=float)

        def error(x: NDArray[np.float64]) -> float:
            return float(math.hypot(x[3] - g[0], x[4] - g[1]))

        def step(x: NDArray[np.float64]) -> tuple[Circle, ...]:
            a, b, _, _ = position_step(x, g, params, options)
            return a, b

    err0 = error(state)
    best, since_best = err0, 0
    ends: list[NDArray[np.float64]] = []
    n_circles = 0
    status = "max_iterations"
    for i in range(options.max_iterations + 1):
        err = error(state)
        if err < options.tol:
            status = "converged"
            break
        if i == options.max_iterations:
            break
        if err > options.divergence_factor * max(err0, options.tol) or (
            since_best >= options.stall_iterations
        ):
            status = "diverged"
            break
        circles = step(state)
        if max(max(c.excursion) for c in circles) >= HALF_PI:
            status = "singular"
            break
        x = state
        for c in circles:
            x = integrate_circle_ivp(c, x, params, rtol, atol)
            n_circles += 1
        x = np.array(x, dtype=float)  # kept as integrated, as ours does
        new_err = error(x)
        ends.append(x)
        state = x
        if not np.all(np.isfinite(state)):
            status = "diverged"
            break
        if new_err < best:
            best, since_best = new_err, 0
        else:
            since_best += 1
    return status, ends, n_circles


def baseline_example(
    k: float, eta: float, part1_eta: float | None = None, cap: int = rp.FIG8_CAP,
    part1_cap: int = rp.FIG8_PART1_CAP, rtol: float = BASE_RTOL, atol: float = BASE_ATOL,
) -> tuple[str, str, list[NDArray[np.float64]], int]:  # fmt: skip
    """Both parts of the example with the baseline integrator (mirrors ``rp.sweep_point``)."""
    params = RobotParams(R=1.0, k=k)
    e1 = eta if part1_eta is None else part1_eta
    o1 = SteeringOptions(
        eta=e1, dT=rp.PAPER_DT, tol=rp.PAPER_TOL, max_iterations=part1_cap, eta_law="constant"
    )
    o2 = SteeringOptions(
        eta=eta, dT=rp.PAPER_DT, tol=rp.PAPER_TOL, max_iterations=cap, eta_law="constant"
    )
    s1, ends1, n1 = baseline_part(
        "heading", rp.PAPER_START, rp.PAPER_GOAL[2], params, o1, rtol, atol
    )
    if s1 != "converged":
        return s1, "not_run", ends1, n1
    start2 = ends1[-1] if ends1 else np.asarray(rp.PAPER_START)
    s2, ends2, n2 = baseline_part("position", start2, rp.PAPER_GOAL[3:5], params, o2, rtol, atol)
    return s1, s2, ends1 + ends2, n1 + n2


# --------------------------------------------------------------------------------------------
# Ours


def ours_example(k: float, eta: float) -> tuple[PartResult, PartResult]:
    """Both parts of the example with the library (exact Chebyshev quadrature)."""
    params = RobotParams(R=1.0, k=k)
    opts = SteeringOptions(
        eta=eta, dT=rp.PAPER_DT, tol=rp.PAPER_TOL, max_iterations=rp.FIG8_CAP, eta_law="constant"
    )
    h = steer_heading(rp.PAPER_START, rp.PAPER_GOAL[2], params, opts)
    p = steer_position(h.end_state, rp.PAPER_GOAL[3:5], params, opts)
    return h, p


AUTO = SteeringOptions(dT=rp.PAPER_DT, tol=rp.PAPER_TOL)  # the default (automatic) law


def ours_auto_example(k: float) -> tuple[PartResult, PartResult]:
    """The paper example with the library's automatic law (default options)."""
    params = RobotParams(R=1.0, k=k)
    h = steer_heading(rp.PAPER_START, rp.PAPER_GOAL[2], params, AUTO)
    p = steer_position(h.end_state, rp.PAPER_GOAL[3:5], params, AUTO)
    return h, p


def baseline_auto_example(k: float, rtol: float = BASE_RTOL, atol: float = BASE_ATOL) -> tuple:
    """The paper example with the baseline running the automatic law."""
    params = RobotParams(R=1.0, k=k)
    s1, e1, n1 = baseline_auto_part("heading", rp.PAPER_START, rp.PAPER_GOAL[2], params, AUTO,
                                    rtol, atol)  # fmt: skip
    start2 = e1[-1] if e1 else np.asarray(rp.PAPER_START)
    s2, e2, n2 = baseline_auto_part("position", start2, rp.PAPER_GOAL[3:5], params, AUTO, rtol,
                                    atol)  # fmt: skip
    return s1, s2, e1 + e2, n1 + n2


def compare_ends(ours: list, base: list, ref: list) -> tuple[bool, str]:
    """Agreement of the iteration end states: ours vs baseline vs the tight reference."""
    if not len(ours) == len(base) == len(ref):
        return False, f"different iteration counts: ours {len(ours)}, baseline {len(base)}"
    d_base = max(float(np.abs(a - b).max()) for a, b in zip(ours, base, strict=True))
    d_ref = max(float(np.abs(a - b).max()) for a, b in zip(ours, ref, strict=True))
    d_bref = max(float(np.abs(a - b).max()) for a, b in zip(base, ref, strict=True))
    text = (
        f"max |ours − baseline(rtol 1e-11)| over iteration end states = {d_base:.2e}; "
        f"|ours − reference(rtol 1e-13)| = {d_ref:.2e}; |baseline − reference| = {d_bref:.2e}"
    )
    return d_ref <= 1e-9, text


def timed(fn: Callable[[], object], repeat: int) -> tuple[float, object]:
    """Median wall time over ``repeat`` calls, and the last result."""
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def timed_pair(
    ours: Callable[[], object], base: Callable[[], object], rounds: int, per_round: int = 4
) -> tuple[dict, object, object]:
    """Interleaved timing on a shared machine: every round runs ``ours`` ``per_round`` times and
    ``base`` once. The minimum over runs is the time with the least interference from other
    processes (the ratio of minima is the stable figure); medians are printed alongside."""
    t_o, t_b, out_o, out_b = [], [], None, None
    for _ in range(rounds):
        for _ in range(per_round):
            t = time.perf_counter()
            out_o = ours()
            t_o.append(time.perf_counter() - t)
        t = time.perf_counter()
        out_b = base()
        t_b.append(time.perf_counter() - t)
    stats = {"ours_min": min(t_o), "ours_median": statistics.median(t_o),
             "base_min": min(t_b), "base_median": statistics.median(t_b)}  # fmt: skip
    return stats, out_o, out_b


def print_times(st: dict) -> float:
    """Print the timing of :func:`timed_pair`; return the ratio of minima."""
    r_min = st["base_min"] / st["ours_min"]
    r_med = st["base_median"] / st["ours_median"]
    print(f"  ours {st['ours_min'] * 1e3:.2f} ms (min; median {st['ours_median'] * 1e3:.2f}); "
          f"baseline {st['base_min'] * 1e3:.1f} ms (min; median {st['base_median'] * 1e3:.1f}); "
          f"ratio of minima {r_min:.1f}×, of medians {r_med:.1f}×")  # fmt: skip
    return r_min


def verdict(name: str, ratio: float, bar: float) -> bool:
    ok = ratio >= bar
    print(f"  {'PASS' if ok else 'FAIL'}: {name} speed-up {ratio:.1f}× (bar ≥ {bar:g}×)")
    return ok


def profile_ours(top: int) -> None:
    """cProfile of ours on the paper example: where the time goes."""
    prof = cProfile.Profile()
    prof.enable()
    ours_example(rp.PAPER_K, rp.PAPER_ETA)
    prof.disable()
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(top)
    lines = [ln for ln in buf.getvalue().splitlines() if ln.strip()]
    start = next(i for i, ln in enumerate(lines) if ln.lstrip().startswith("ncalls"))
    print("\n".join(lines[start - 1 : start + top + 1]))


def split_ours(rounds: int = 20) -> None:
    """What bounds ours: the exact integration of the circles alone (replayed from a recording
    of one run) against the whole planning of the paper example (minimum over rounds)."""
    import sphere_rotors.planning.steering.circles as st

    calls: list[tuple] = []
    real_eight, real_one = st._integrate_eight, st._integrate_circle

    def eight(*a):  # type: ignore[no-untyped-def]
        calls.append((real_eight, a))
        return real_eight(*a)

    def one(*a):  # type: ignore[no-untyped-def]
        calls.append((real_one, a))
        return real_one(*a)

    st._integrate_eight, st._integrate_circle = eight, one
    try:
        ours_example(rp.PAPER_K, rp.PAPER_ETA)
    finally:
        st._integrate_eight, st._integrate_circle = real_eight, real_one
    t_int, t_all = [], []
    for _ in range(rounds):
        t = time.perf_counter()
        for fn, a in calls:
            fn(*a)
        t_int.append(time.perf_counter() - t)
        t = time.perf_counter()
        ours_example(rp.PAPER_K, rp.PAPER_ETA)
        t_all.append(time.perf_counter() - t)
    ti, ta = min(t_int), min(t_all)
    print(f"  exact integration of the circles: {ti * 1e3:.2f} ms of {ta * 1e3:.2f} ms "
          f"({100 * ti / ta:.0f} %, {len(calls)} calls, {1e6 * ti / len(calls):.0f} µs each: "
          f"~20 numpy operations on 33-129 nodes, each 1-3 µs of call overhead); the rest "
          f"({(ta - ti) * 1e3:.2f} ms) is the steering loop in Python (sub-goals, circle "
          "objects, checks, logs)")  # fmt: skip


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Benchmark the planner against a solve_ivp baseline.")
    ap.add_argument("--no-fail", action="store_true", help="exit 0 even if a bar fails")
    ap.add_argument("--profile", action="store_true", help="longer cProfile listing of ours")
    ap.add_argument("--repeat", type=int, default=10,
                    help="interleaved rounds (ours 4×, baseline 1× per round)")  # fmt: skip
    ap.add_argument(
        "--baseline-budget",
        type=float,
        default=60.0,
        help="seconds of baseline sweep before switching to a subset + extrapolation",
    )
    args = ap.parse_args(argv)
    ok = True

    print("baseline = the same steering loop with solve_ivp DOP853 (rtol 1e-11, scalar RHS of the "
          "triangular model (12)) per circle;\nours = sphere_rotors.planning.steering (exact Chebyshev "
          "quadrature). Ratios are baseline time / ours.\n")  # fmt: skip
    # ---------------- (a) paper example, constant law
    print(
        "(a) paper example, constant law, both parts of the nontrivial manoeuvre (k = 2.5, η = 0.6)"
    )
    ours_example(rp.PAPER_K, rp.PAPER_ETA)  # warm-up (imports, caches)
    st, res, bres = timed_pair(lambda: ours_example(rp.PAPER_K, rp.PAPER_ETA),
                               lambda: baseline_example(rp.PAPER_K, rp.PAPER_ETA, cap=100),
                               args.repeat)  # fmt: skip
    h, p = res  # type: ignore[misc]
    ours_ends = [np.asarray(log.end_state) for part in (h, p) for log in part.iterations]
    s1, s2, base_ends, n_circ = bres  # type: ignore[misc]
    _, _, ref_ends, _ = baseline_example(rp.PAPER_K, rp.PAPER_ETA, cap=100, rtol=REF_RTOL,
                                         atol=REF_ATOL)  # fmt: skip
    print(
        f"  iterations ours {len(h.iterations)} + {len(p.iterations)} ({h.status.value}, "
        f"{p.status.value}); baseline {len(base_ends)} ({s1}, {s2}), {n_circ} circles"
    )
    good, text = compare_ends(ours_ends, base_ends, ref_ends)
    good &= (s1, s2) == (h.status.value, p.status.value)
    print(f"  {text}")
    if not good:
        print("  FAIL: ours differs from the baseline or is not accurate to 1e-9")
        ok = False
    print(f"  {n_circ} circles: ours {1e3 * st['ours_min'] / n_circ:.3f} ms per circle incl. "
          f"the steering loop, baseline {1e3 * st['base_min'] / n_circ:.2f} ms")  # fmt: skip
    ok &= verdict("(a) paper example", print_times(st), BAR_EXAMPLE)

    # ---------------- (b) paper example, automatic law
    print("\n(b) paper example, automatic law (default options), k = 2.5 and 10")
    for k in (rp.PAPER_K, 10.0):
        ours_auto_example(k)
        st, res, bres = timed_pair(lambda k=k: ours_auto_example(k),
                                   lambda k=k: baseline_auto_example(k), max(3, args.repeat // 2))  # fmt: skip
        h, p = res  # type: ignore[misc]
        o_ends = [np.asarray(log.end_state) for part in (h, p) for log in part.iterations]
        b1, b2, b_ends, b_circ = bres  # type: ignore[misc]
        _, _, r_ends, _ = baseline_auto_example(k, REF_RTOL, REF_ATOL)
        good, text = compare_ends(o_ends, b_ends, r_ends)
        good &= (b1, b2) == (h.status.value, p.status.value)
        print(f"  k = {k:g}: iterations ours {len(h.iterations)} + {len(p.iterations)} "
              f"(rejected {h.rejected + p.rejected}); baseline {len(b_ends)} ({b1}, {b2}), "
              f"{b_circ} circles integrated")  # fmt: skip
        print(f"  {text}")
        if not good:
            print("  FAIL: ours differs from the baseline or is not accurate to 1e-9")
            ok = False
        print_times(st)

    # ---------------- (c) Fig. 8 sweep
    print(f"\n(c) Fig. 8 sweep: {len(rp.FIG8_KS)} k × {len(rp.FIG8_ETAS)} η, cap {rp.FIG8_CAP} "
          "(both parts per point, shared η, part-1 cap 1000), single process")  # fmt: skip
    tasks = [(k, e) for k in rp.FIG8_KS for e in rp.FIG8_ETAS]
    t = time.perf_counter()
    ours_pts = {task: rp.sweep_point(*task) for task in tasks}
    t_ours_full = time.perf_counter() - t
    print(f"  ours, full sweep: {t_ours_full:.2f} s serial")
    _, wall2 = rp.fig8_sweep(workers=2)
    print(f"  ours, full sweep with 2 worker processes: {wall2:.2f} s")
    # Baseline on the points in an interleaved deterministic order until the budget is spent.
    order = tasks[::5] + [tk for i, tk in enumerate(tasks) if i % 5]
    done: list[tuple[float, float]] = []
    t_base_sub, mismatched = 0.0, 0
    for task in order:
        t = time.perf_counter()
        b1, b2, b_ends, _ = baseline_example(*task)
        t_base_sub += time.perf_counter() - t
        o = ours_pts[task]
        if (b1, b2) != (o.part1_status, o.status) or (
            len(b_ends) != o.part1_iterations + o.iterations
        ):
            mismatched += 1
        done.append(task)
        if t_base_sub > args.baseline_budget:
            break
    subset = len(done) < len(tasks)
    t_ours_sub, _ = timed(lambda: [rp.sweep_point(*task) for task in done],
                          max(1, min(args.repeat, 3)))  # fmt: skip
    ratio = t_base_sub / t_ours_sub
    print(
        f"  baseline on {len(done)}/{len(tasks)} points: {t_base_sub:.1f} s; ours on the same "
        f"points (median) {t_ours_sub:.2f} s; status/iteration mismatches: {mismatched}"
    )
    if subset:
        print(
            f"  baseline timed on a SUBSET ({len(done)} points, budget {args.baseline_budget:g}"
            f" s); extrapolated full-sweep baseline ≈ {t_ours_full * ratio:.0f} s "
            "(ours' full time × the subset ratio)"
        )
    ok &= verdict("(c) Fig. 8 sweep", ratio, BAR_SWEEP)

    # ---------------- where the time goes in ours
    print("\nwhat bounds ours (paper example, constant law):")
    split_ours()
    print("\nwhere ours spends its time (paper example, cProfile, by own time):")
    profile_ours(25 if args.profile else 8)

    if not ok and not args.no_fail:
        print("\nsome bars FAILED")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
