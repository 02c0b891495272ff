"""Time to plan a cold minimum-time motion: the default options against a variant, in one process.

On the pairs of ``bench_motion.py`` (the paper case and ``--pairs`` random pairs per (L, k) cell,
seed 16), each pair is planned by :func:`sphere_rotors.planning.methods.plan_by_method` with the
default options and with ``--variant`` (``field=value`` of ``MotionOptions``, e.g.
``stall_stop=true``), alternately ``--repeats`` times (the least wall and CPU time of each
counts: on this shared machine the host's load only adds). Per pair: times, IPOPT iterations,
guesses tried, the plans' durations and their relative difference; then the medians and maxima
and their ratio variant / default, and whether every variant plan is converged, reproducible
(the same plan on every repeat) and no longer than the default's by more than ``--rel``
(1e-3). Exit 1 when that fails. Whether the plans pass MuJoCo's gates is bench_motion's
business (``bench_motion.py --motion-option stall_stop=true``).

Run with ``SPHERE_ROTORS_PLAN_WORKERS=1`` for one core (the issue's bar)::

    SPHERE_ROTORS_PLAN_WORKERS=1 python scripts/bench_cold_plans.py --variant stall_stop=true
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_motion import KS, SEED, cases, motion_options_arg

from sphere_rotors.io.scenario_files import load_scenario
from sphere_rotors.planning.methods import plan_by_method
from sphere_rotors.planning.motion_options import MotionOptions
from sphere_rotors.planning.planner import PlannerOptions
from sphere_rotors.simulation.pipeline import robot_for
from sphere_rotors.simulation.robot import build_robot


def _cpu() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def _plan(start, goal, robot, motion):
    wall, cpu = time.perf_counter(), _cpu()
    res = plan_by_method(start, goal, robot.planner_params, PlannerOptions(),
                         robot.time_limits(), motion=motion)  # fmt: skip
    return res, time.perf_counter() - wall, _cpu() - cpu


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", required=True, help="field=value,... of MotionOptions")
    ap.add_argument("--pairs", type=int, default=1, help="random pairs per (L, k) cell")
    ap.add_argument("--seed", type=int, default=SEED)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--rel", type=float, default=1e-3, help="allowed relative lengthening")
    args = ap.parse_args(argv)
    variant = motion_options_arg(args.variant, "--variant")
    if variant is None:
        return 2
    base = MotionOptions()
    print(f"load average at the start: {' '.join(f'{x:.2f}' for x in os.getloadavg())}; "
          f"plan workers {os.environ.get('SPHERE_ROTORS_PLAN_WORKERS', 'default')}")  # fmt: skip
    robots = {k: build_robot(k=None if k == 4.4 else k) for k in KS}
    robots["paper"] = robot_for(load_scenario("paper_k2.5"))
    rows, bad = [], []
    print(f"{'case':<14} {'wall':>6} {'new':>6} {'cpu':>6} {'new':>6} {'it':>4} {'new':>4} "
          f"{'T s':>9} {'new':>9} {'ΔT/T':>9}")  # fmt: skip
    for name, k, _L, s, g in cases(args.pairs, args.seed):
        robot = robots["paper"] if name == "paper" else robots[k]
        got: dict[str, list] = {"base": [], "new": []}
        for _ in range(max(1, args.repeats)):
            for label, opts in (("base", base), ("new", variant)):
                got[label].append(_plan(s, g, robot, opts))
        row = {"case": name}
        for label, runs in got.items():
            first = runs[0][0]
            same = all(r.final_state == first.final_state
                       and r.plan.duration == first.plan.duration for r, _, _ in runs)  # fmt: skip
            opt = first.optimal
            row[label] = {"wall": min(w for _, w, _ in runs), "cpu": min(c for _, _, c in runs),
                          "method": first.method, "same": same,
                          "T": first.plan.duration if first.method == "optimal" else math.nan,
                          "it": opt.iterations if opt else 0, "starts": opt.starts if opt else 0}  # fmt: skip
        b, n = row["base"], row["new"]
        rel = (n["T"] - b["T"]) / b["T"]
        ok = n["method"] == "optimal" and n["same"] and not rel > args.rel
        if not ok:
            bad.append(name)
        rows.append(row)
        print(f"{name:<14} {b['wall']:6.3f} {n['wall']:6.3f} {b['cpu']:6.3f} {n['cpu']:6.3f} "
              f"{b['it']:4d} {n['it']:4d} {b['T']:9.5f} {n['T']:9.5f} {rel:9.1e}"
              + ("" if ok else "  FAIL"), flush=True)  # fmt: skip
    print(f"\n{len(rows)} pairs, variant {args.variant}; load average at the end: "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")  # fmt: skip
    for key in ("wall", "cpu", "it"):
        b = [r["base"][key] for r in rows]
        n = [r["new"][key] for r in rows]
        print(f"  {key:<5} median {statistics.median(b):7.3f} -> {statistics.median(n):7.3f} "
              f"({statistics.median(n) / statistics.median(b):.3f}×)   max {max(b):7.3f} -> "
              f"{max(n):7.3f} ({max(n) / max(b):.3f}×)   sum ratio {sum(n) / sum(b):.3f}")  # fmt: skip
    rels = [(r["new"]["T"] - r["base"]["T"]) / r["base"]["T"] for r in rows]
    print(f"  duration change: median {statistics.median(rels):.1e}, "
          f"range {min(rels):.1e} .. {max(rels):.1e}")  # fmt: skip
    print(("PASS" if not bad else "FAIL") + f" every variant plan converged, reproducible and "
          f"no longer than the default's by more than {args.rel:g} (failed: {', '.join(bad) or 'none'})")  # fmt: skip
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
