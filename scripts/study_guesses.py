"""Study the minimum-time optimiser's guesses: each guess of its order solved on its own.

For every pair of ``bench_motion.py`` (the same seed and cells, ``--pairs`` per cell, and the
paper case), the first ``--guesses`` guesses that
:func:`sphere_rotors.planning.optimal.motion.plan_fastest` would try, in its order (the first
guess; with a cruise the splits with a turn fewer and a turn more; the first guess perturbed;
the other guesses; ...), are each solved by IPOPT from scratch under the cap the optimiser would
use, and made into a plan as it would be (the end's polish, the limits between the knots):
:func:`~sphere_rotors.planning.optimal.motion.attempt`. ``--time-cap F`` poses the problems with
``MotionOptions(time_cap=F)`` instead of the default 1.6.

Printed: each pair's guesses (``ok``: a plan; ``F``: IPOPT did not converge; ``np``: it did,
but the plan could not be polished or exceeds the limits; then the iterations); then over all solves the share of
first guesses that give a plan, the iteration percentiles of the converging solves (what a lower
IPOPT iteration cap would cut: ``transcription.MAX_ITERATIONS`` is 250), the pairs that need
more than one guess and what that costs (iterations before the first plan). ``--out`` writes
every solve as JSON; with ``--history``, IPOPT's per-iteration ``inf_pr``, ``inf_du``, ``mu``
and objective too (to look for an early sign of a solve that will fail).

``--plans`` instead plans every pair with ``plan_fastest`` itself (the steering plan given, so
that the time is the optimiser's; the least of ``--repeats``) and reports the time to plan,
the guesses it took and their iterations, and the pairs over the issue's 2 s bar: how the
tail of slow plans was measured on four samples (seeds 16-19).

This is the measurement behind the guess order of ``optimal.posing._rounds``. Usage::

    python scripts/study_guesses.py --pairs 12 --guesses 8 --out out/guesses.json --history
    python scripts/study_guesses.py --pairs 12 --guesses 1 --time-cap 2.5
    python scripts/study_guesses.py --pairs 12 --seed 17 --plans
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from bench_motion import KS, SEED, cases

from sphere_rotors.planning.optimal.motion import MotionOptions, attempt, plan_fastest
from sphere_rotors.planning.optimal.posing import guess_rounds, pose_motion
from sphere_rotors.planning.optimal.speculation import WORKERS_ENV
from sphere_rotors.planning.optimal.transcription import _problem
from sphere_rotors.planning.planner import plan_motion
from sphere_rotors.planning.state import check_state
from sphere_rotors.simulation.robot import build_robot

#: The issue's bar on the time to plan one pair [s].
PLAN_BAR = 2.0


def study_pair(start, goal, robot, options: MotionOptions, guesses: int, history: bool) -> list:
    """The first ``guesses`` guesses of one pair, each solved on its own."""
    limits = robot.time_limits()
    xs, xg = check_state("start", start), check_state("goal", goal)
    posed = pose_motion(xs, xg, robot.planner_params, limits, options)
    order = guess_rounds(posed.problem, options.starts, posed.relaxed_cap,
                   in_place=posed.distance == 0.0)  # fmt: skip
    out = []
    for problem, seed, cap in itertools.islice(order, guesses):
        sol, plan, why = attempt(problem, seed, cap, posed.phase_min, limits)
        row = {"turns": problem.turns, "cap": cap, "solved": sol.success, "plan": plan is not None,
               "why": why, "status": sol.status, "iterations": sol.iterations,
               "seconds": sol.seconds, "duration": plan.duration if plan is not None else None}  # fmt: skip
        if history:
            its = _problem(problem.n)[0].stats().get("iterations", {})
            row["history"] = {k: [float(x) for x in its.get(k, [])]
                              for k in ("inf_pr", "inf_du", "mu", "obj")}  # fmt: skip
        out.append(row)
    return out


def _set_workers(value: str | None) -> None:
    """Set :data:`WORKERS_ENV` (None: unset, the default)."""
    if value is None:
        os.environ.pop(WORKERS_ENV, None)
    else:
        os.environ[WORKERS_ENV] = value


def plan_pair(start, goal, robot, options: MotionOptions, repeats: int) -> dict:
    """``plan_fastest`` on one pair (the steering plan given), alternately solving its guesses in
    one process (``SPHERE_ROTORS_PLAN_WORKERS=1``: the baseline) and as by default (the next
    guess solved ahead in a second process): the least of ``repeats`` times to plan of each, the
    guesses tried, the IPOPT iterations in all, and whether both gave the same plan."""
    params, limits = robot.planner_params, robot.time_limits()
    steering = plan_motion(start, goal, params)
    default = os.environ.get(WORKERS_ENV)
    seconds: dict[str, list[float]] = {"one": [], "default": []}
    plans = {}
    try:
        for _ in range(repeats):
            for mode in seconds:
                _set_workers("1" if mode == "one" else default)
                wall = time.perf_counter()
                res = plan_fastest(start, goal, params, limits, options, steering=steering)
                seconds[mode].append(time.perf_counter() - wall)
                plans.setdefault(mode, res)
    finally:
        _set_workers(default)
    one, res = plans["one"], plans["default"]
    t = np.linspace(0.0, res.plan.duration, 64)
    a, b = one.plan.sample(t), res.plan.sample(t)
    same = (one.to_dict(clock=False) == res.to_dict(clock=False)
            and np.array_equal(a.state, b.state) and np.array_equal(a.rotor_speeds, b.rotor_speeds))  # fmt: skip
    return {"seconds": min(seconds["default"]), "seconds_one": min(seconds["one"]),
            "same": bool(same), "method": res.method, "guesses": res.starts,
            "iterations": res.iterations, "duration": res.duration}  # fmt: skip


def plan_summary(rows: list[dict]) -> list[str]:
    """Time to plan over the pairs (by default and in one process), the tail beyond
    :data:`PLAN_BAR`, and whether every plan was the same either way."""
    t = [r["plan"]["seconds"] for r in rows]
    t1 = [r["plan"]["seconds_one"] for r in rows]
    ratio = [a / b for a, b in zip(t, t1, strict=True)]
    slow = [f"{r['name']} ({r['plan']['seconds']:.2f} s, {r['plan']['guesses']} guesses)"
            for r in rows if r["plan"]["seconds"] > PLAN_BAR]  # fmt: skip
    several = sum(r["plan"]["guesses"] > 1 for r in rows)
    kept = sum(r["plan"]["method"] != "optimal" for r in rows)
    differ = [r["name"] for r in rows if not r["plan"]["same"]]
    return [f"{len(rows)} pairs: time to plan median {statistics.median(t):.3f} s, max "
            f"{max(t):.3f} s; {several} took more than one guess; {kept} kept the steering plan",
            f"in one process (the baseline): median {statistics.median(t1):.3f} s, max "
            f"{max(t1):.3f} s; ratio default / one process: median {statistics.median(ratio):.2f}, "
            f"max-to-max {max(t) / max(t1):.2f}",
            f"over {PLAN_BAR:g} s: {', '.join(slow) or 'none'}",
            f"the same plan either way: {len(rows) - len(differ)} of {len(rows)}"
            + (f" (differ: {', '.join(differ)})" if differ else "")]  # fmt: skip


def summary(rows: list[dict]) -> list[str]:
    """What the solves say about the order and an iteration cap."""
    solves = [g for r in rows for g in r["guesses"]]
    ok = np.array([g["iterations"] for g in solves if g["solved"]])
    firsts = [r["guesses"][0]["plan"] for r in rows if r["guesses"]]
    lines = [f"{len(rows)} pairs, {len(solves)} solves: {sum(g['plan'] for g in solves)} give a "
             f"plan; first guesses {sum(firsts)}/{len(firsts)}"]  # fmt: skip
    if ok.size:
        p50, p90, p99 = np.percentile(ok, [50, 90, 99])
        lines.append(f"iterations of converging solves: median {p50:.0f}, 90th percentile "
                     f"{p90:.0f}, 99th {p99:.0f}, largest {ok.max()}")  # fmt: skip
    for r in rows:
        used = next((i for i, g in enumerate(r["guesses"]) if g["plan"]), None)
        if used == 0:
            continue
        upto = len(r["guesses"]) if used is None else used + 1
        cost = sum(g["iterations"] for g in r["guesses"][:upto])
        where = f"guess {used + 1}" if used is not None else "none of these"
        lines.append(f"  {r['name']}: a plan from {where}, {cost} iterations up to it")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=1, help="pairs per (L, k) cell (default 1)")
    ap.add_argument("--seed", type=int, default=SEED, help=f"pair seed (default {SEED})")
    ap.add_argument("--guesses", type=int, default=8, help="guesses per pair, in order (8)")
    ap.add_argument("--cases", help="only these pairs (comma-separated names, e.g. L100_k10_11)")
    ap.add_argument("--time-cap", type=float, default=MotionOptions().time_cap,
                    help="MotionOptions.time_cap of the posed problems (default 1.6)")  # fmt: skip
    ap.add_argument("--history", action="store_true", help="keep IPOPT's per-iteration log")
    ap.add_argument("--plans", action="store_true",
                    help="plan each pair with plan_fastest instead: time to plan, guesses")  # fmt: skip
    ap.add_argument("--repeats", type=int, default=1, help="with --plans: least of N (1)")
    ap.add_argument("--out", type=Path, help="write every solve as JSON here")
    args = ap.parse_args(argv)
    if min(args.pairs, args.guesses, args.repeats) < 1:
        ap.error("--pairs, --guesses and --repeats must be at least 1")
    options = MotionOptions(time_cap=args.time_cap)
    wanted = set(args.cases.split(",")) if args.cases else None
    robots = {k: build_robot(k=None if k == 4.4 else k) for k in KS}
    rows = []
    if args.plans:  # the solver is built on first use: not in the first pair's time
        paper = robots[2.5]
        plan_fastest(*cases(1, args.seed)[0][3:], paper.planner_params, paper.time_limits(),
                     options)  # fmt: skip
    for name, k, L, start, goal in cases(args.pairs, args.seed):
        if wanted is not None and name not in wanted:
            continue
        if args.plans:
            got = plan_pair(start, goal, robots[k], options, args.repeats)
            rows.append({"name": name, "k": k, "L": L, "plan": got})
            print(f"{name:<14} {got['seconds']:6.3f} s (one process {got['seconds_one']:6.3f} s)  "
                  f"{got['method']:<8} {got['guesses']} guesses, {got['iterations']} iterations"
                  + ("" if got["same"] else "  DIFFERENT PLANS"), flush=True)  # fmt: skip
            continue
        guesses = study_pair(start, goal, robots[k], options, args.guesses, args.history)
        rows.append({"name": name, "k": k, "L": L, "guesses": guesses})
        marks = " ".join(f"{'ok' if g['plan'] else 'np' if g['solved'] else 'F'} "
                         f"{g['iterations']}" for g in guesses)  # fmt: skip
        print(f"{name:<14} turns {guesses[0]['turns']:>2}  {marks}", flush=True)
    print("\n".join(plan_summary(rows) if args.plans else summary(rows)))
    differ = args.plans and not all(r["plan"]["same"] for r in rows)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"time_cap": args.time_cap, "pairs": rows}))
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
