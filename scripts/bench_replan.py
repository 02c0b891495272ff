"""Benchmark the solvers of a re-plan from a moving state (planning/optimal/replan.py), cold and warm.

Problems: along the open-loop minimum-time plan (``plan_fastest``) of the paper case (k = 2.5,
from (0, 0, 3π/4, 2, 2) to rest at 0) and of a 1.5 m and a 5 m motion of the default robot, a
re-plan every ``--every`` seconds (0.1 s) from the state and rotor speeds the plan reaches there,
plus a small estimate error (fixed seed: σ = 1e-3 rad and m on the state, 0.5 rad/s on the rotor
speeds), to rest at the goal; re-plans closer than 0.15 s to the plan's end are left out.

Candidates, each on every problem:

- ``cold``: from the interpolation guess (``cold_guess``);
- ``warm``: from the candidate's own previous re-plan shifted by ``--every`` (``shifted_guess``:
  primal values, and the multipliers where the solver takes them), or, where that one failed,
  from the reference's previous solution; the first re-plan of a motion from the reference's
  plan from rest.

Solvers: IPOPT with the exact Hessian (the reference: ``ipopt cold``), IPOPT with L-BFGS (the
default planner's setting), FATROP (structure detection on the stage-wise order), CasADi's
``sqpmethod`` with HPIPM or OSQP, run to convergence (50 iterations at most) and as one real-time
iteration (``rti``: ``max_iter`` 1; its point is judged by its constraint violation and the error
of its T against the reference); each on CasADi's virtual machine (``VM``, ``compiled=False``)
and on its functions compiled with the system C compiler (``C``, the default,
``sphere_rotors/compiled.py``), also with ``tol`` 1e-5 and an iteration cap of 40. CPU seconds
of the solver call (``time.process_time``), in one process, with the solvers built before the
timing starts; the build's wall time and the compiler's CPU (a child process) are printed once
(0 when the library was in the cache).

Printed per candidate: median and p99 CPU time [ms], the ratio of the median to the reference's
median (same process), the ratio to the same candidate on the VM, median iterations, success
(the solver's own word, and for ``rti`` a violation ≤ 1e-3), the median violation, and the median
|T − T_ref| / T_ref.

Usage::

    OPENBLAS_NUM_THREADS=1 SPHERE_ROTORS_PLAN_WORKERS=1 nice python scripts/bench_replan.py
    python scripts/bench_replan.py --cases L1.5 --only fatrop,"ipopt exact" --intervals 16
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import sys
import time
from dataclasses import dataclass, field

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before casadi loads its OpenBLAS
os.environ.setdefault("SPHERE_ROTORS_PLAN_WORKERS", "1")

import numpy as np

from sphere_rotors.compiled import BUILDS
from sphere_rotors.io.scenario_files import load_scenario
from sphere_rotors.planning.optimal.motion import plan_fastest
from sphere_rotors.planning.optimal.replan import (
    ReplanError,
    ReplanOptions,
    ReplanResult,
    replan,
    shifted_guess,
    violation,
)
from sphere_rotors.simulation.pipeline import robot_for
from sphere_rotors.simulation.robot import build_robot

ORIGIN = (0.0, 0.0, 0.0, 0.0, 0.0)
#: (name, robot, start): the paper case, and a 1.5 m and a 5 m motion of the default robot.
CASES = (
    ("paper", "paper_k2.5", (0.0, 0.0, 3 * math.pi / 4, 2.0, 2.0)),
    ("L1.5", "default", (0.2, -0.1, 0.5, 1.2, 0.9)),
    ("L5", "default", (-0.3, 0.2, 2.0, 3.0, -4.0)),
)
SEED = 33
STATE_SIGMA, SPEED_SIGMA = 1e-3, 0.5
#: (label, warm, ReplanOptions fields): the solvers on CasADi's virtual machine ("VM", the
#: setting before the compiled functions), then on the functions compiled with the system C
#: compiler ("C": ReplanOptions.compiled, the default; uncompiled where there is no compiler).
VM = {"compiled": False}
CANDIDATES = (
    ("ipopt exact  cold VM", False, {"solver": "ipopt", **VM}),
    ("ipopt exact  warm VM", True, {"solver": "ipopt", **VM}),
    ("ipopt lbfgs  warm VM", True, {"solver": "ipopt-lbfgs", **VM}),
    ("fatrop       cold VM", False, {"solver": "fatrop", **VM}),
    ("fatrop       warm VM", True, {"solver": "fatrop", **VM}),
    ("ipopt exact  cold C", False, {"solver": "ipopt"}),
    ("ipopt exact  warm C", True, {"solver": "ipopt"}),
    ("ipopt lbfgs  warm C", True, {"solver": "ipopt-lbfgs"}),
    ("fatrop       cold C", False, {"solver": "fatrop"}),
    ("fatrop       warm C", True, {"solver": "fatrop"}),
    ("ipopt exact  warm C 1e-5", True, {"solver": "ipopt", "tol": 1e-5}),
    ("fatrop       warm C 1e-5", True, {"solver": "fatrop", "tol": 1e-5}),
    ("fatrop       warm C it40", True, {"solver": "fatrop", "max_iterations": 40}),
    ("sqp hpipm    warm C", True, {"solver": "sqp-hpipm", "max_iterations": 50}),
    ("sqp hpipm    rti C", True, {"solver": "sqp-hpipm", "max_iterations": 1}),
    ("sqp osqp     rti C", True, {"solver": "sqp-osqp", "max_iterations": 1}),
)
#: The same candidate on the virtual machine, for the "vs VM" column.
BASELINE = {lab: lab.split(" C")[0] + " VM" for lab, *_ in CANDIDATES if " C" in lab}
REFERENCE = CANDIDATES[0][0]


@dataclass
class Stats:
    cpu: list[float] = field(default_factory=list)
    iterations: list[int] = field(default_factory=list)
    ok: list[bool] = field(default_factory=list)
    violation: list[float] = field(default_factory=list)
    t_error: list[float] = field(default_factory=list)


def problems(every: float, rng: np.random.Generator, names: tuple[str, ...] | None = None):
    """(case, robot, [(t, state, speeds)]) along each case's open-loop plan (of ``names``)."""
    for name, scenario, start in CASES:
        if names is not None and name not in names:
            continue
        robot = build_robot() if scenario == "default" else robot_for(load_scenario(scenario))
        p, lim = robot.planner_params, robot.time_limits()
        res = plan_fastest(start, ORIGIN, p, lim)
        plan = res.plan
        out = []
        for t in np.arange(every, plan.duration - 0.15, every):
            x = plan.state(np.array([t]))[0] + STATE_SIGMA * rng.standard_normal(5)
            q = plan.rotor_speeds(np.array([t]), p.c)[0] + SPEED_SIGMA * rng.standard_normal(2)
            q = np.clip(q, -lim.speed.bound, lim.speed.bound)
            out.append((float(t), x, q))
        yield name, robot, start, res, out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--every", type=float, default=0.1, help="re-plan period [s]")
    ap.add_argument("--intervals", type=int, default=24)
    ap.add_argument("--cases", default=",".join(c[0] for c in CASES),
                    help="comma-separated cases (default: all)")  # fmt: skip
    ap.add_argument("--only", default="", help="comma-separated words: the candidates whose "
                    "label has one of them, and the reference (default: all)")  # fmt: skip
    args = ap.parse_args(argv)
    words = [w for w in args.only.split(",") if w]
    candidates = tuple(c for i, c in enumerate(CANDIDATES)
                       if i == 0 or not words or any(w in c[0] for w in words))  # fmt: skip
    names = tuple(args.cases.split(","))
    unknown = set(names) - {c[0] for c in CASES}
    if unknown:
        ap.error(f"unknown case(s) {sorted(unknown)}; known: {', '.join(c[0] for c in CASES)}")
    rng = np.random.default_rng(SEED)
    stats = {label: Stats() for label, *_ in candidates}
    built: dict[str, tuple[float, float]] = {}
    print(f"# scripts/bench_replan.py --every {args.every} --intervals {args.intervals} "
          f"--cases {args.cases}")  # fmt: skip
    print(f"# {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {platform.machine()}, "
          f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}, python {sys.version.split()[0]}, "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}")  # fmt: skip
    n_problems = 0
    for name, robot, start, open_loop, todo in problems(args.every, rng, names):
        p, lim = robot.planner_params, robot.time_limits()

        def solve(x, q, fields, guess=None, p=p, lim=lim) -> ReplanResult:
            opts = ReplanOptions(intervals=args.intervals, **fields)
            return replan(x, q, ORIGIN, p, lim, opts, guess=guess)

        base = solve(np.asarray(start), np.zeros(2), VM)
        # Build (and warm up) every solver before anything is timed; compilations are timed.
        for label, warm, fields in candidates:
            wall, child = time.monotonic(), os.times().children_user
            solve(np.asarray(start), np.zeros(2), fields, shifted_guess(base, 0.0) if warm else None)  # fmt: skip
            built[label] = (time.monotonic() - wall, os.times().children_user - child)
        print(f"# {name}: open loop {open_loop.method} {open_loop.plan.duration:.3f} s; "
              f"re-plan from rest {base.duration:.3f} s ({base.status.value}); {len(todo)} re-plans")  # fmt: skip
        previous = {label: base for label, *_ in candidates}
        ref_prev = base
        for _t, x, q in todo:
            n_problems += 1
            results = {}
            for label, warm, fields in candidates:
                guess = None
                if warm:
                    try:
                        guess = shifted_guess(previous[label], args.every, x, q)
                    except ReplanError:  # that plan ended within the period: the reference's
                        guess = shifted_guess(ref_prev, args.every, x, q)
                results[label] = solve(x, q, fields, guess)
            ref = results[REFERENCE]
            for label, _, fields in candidates:
                it = fields.get("max_iterations", 250)
                r = results[label]
                s = stats[label]
                viol = violation(r, p, lim) if np.all(np.isfinite(r.guess.w)) else math.inf
                ok = r.converged if it > 1 else viol <= 1e-3
                s.cpu.append(r.cpu_seconds)
                s.iterations.append(r.iterations)
                s.ok.append(ok)
                s.violation.append(viol)
                if ref.converged:
                    s.t_error.append(abs(r.duration - ref.duration) / ref.duration)
                # The next warm start: this candidate's own solution (for rti its iterate) when
                # it succeeded, else the reference's.
                previous[label] = r if ok else ref_prev
            ref_prev = ref if ref.converged else ref_prev
    ref_median = statistics.median(stats[REFERENCE].cpu)
    print("# solvers built (the first case): wall s / compiler CPU s (a child process, not in "
          "process_time); 0 compiler CPU: uncompiled or loaded from the cache")  # fmt: skip
    for label, (wall, child) in built.items():
        if wall > 1.0:
            print(f"#   {label}: {wall:.1f} / {child:.1f}")
    builds = ", ".join(f"{k} {'cached' if b.cached else f'compiled {b.seconds:.1f} s'}"
                       for k, b in BUILDS.items()) or "none (no compiler)"  # fmt: skip
    print(f"# compiled libraries: {builds}")
    print(
        f"# {n_problems} re-plans; CPU of the solver call; p99 of {n_problems} is about their "
        f"largest; ratio = median / the reference's median ({REFERENCE}); vs VM = median / the "
        "same candidate's on CasADi's virtual machine"
    )
    print(f"{'candidate':26s} {'median ms':>9s} {'p99 ms':>8s} {'ratio':>6s} {'vs VM':>6s} "
          f"{'iters':>6s} {'success':>8s} {'viol med':>9s} {'|ΔT|/T med':>10s}")  # fmt: skip
    for label, *_ in candidates:
        s = stats[label]
        med = statistics.median(s.cpu)
        p99 = float(np.percentile(s.cpu, 99))
        te = statistics.median(s.t_error) if s.t_error else math.nan
        vm = BASELINE.get(label)
        vs = f"{med / statistics.median(stats[vm].cpu):6.2f}" if vm in stats else f"{'-':>6s}"
        print(f"{label:26s} {1e3 * med:9.1f} {1e3 * p99:8.1f} {med / ref_median:6.2f} {vs} "
              f"{statistics.median(s.iterations):6.0f} {sum(s.ok):3d}/{len(s.ok):<4d} "
              f"{statistics.median(s.violation):9.1e} {te:10.1e}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
