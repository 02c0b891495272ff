"""Benchmark the real-time closed loop (``[feedback] loop = "realtime"``, issue 33) in one run.

1. **The solver comparison** (``scripts/bench_replan.py``, same process): IPOPT exact and L-BFGS,
   FATROP, ``sqpmethod`` with HPIPM/OSQP, cold and warm, median and p99 CPU and success, on the
   same re-planning problems, with the real-time loop's ``replan_intervals``.
2. **The closed loop in MuJoCo** on the first ``--cases`` cases of the robustness campaign
   (``sphere_rotors/batch/campaigns/robustness.toml``, default planner options), each with its
   faults and without its ``[faults]`` table, through the pipeline (``run_pipeline``): whether it
   passed, the controller's CPU over the executed motion time (the real-time factor), the
   executed time over the open-loop minimum time for the same start and goal, the re-plans'
   CPU (median, p99) and the overruns of the budget. ``--loop stop`` measures the
   stop-and-replan loop the same way (its executed time against the open loop's).

The bars of issue 33's "What must hold" are printed beside the medians. CPU is
``time.process_time`` of the controller (one process, one core: ``SPHERE_ROTORS_PLAN_WORKERS=1``).

Usage::

    SPHERE_ROTORS_PLAN_WORKERS=1 nice python scripts/bench_realtime.py --cases 10
    python scripts/bench_realtime.py --cases 3 --no-solvers --solver fatrop --budget 0.05
    python scripts/bench_realtime.py --replan-period 0.05 --replan-intervals 12
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before casadi loads its OpenBLAS
os.environ.setdefault("SPHERE_ROTORS_PLAN_WORKERS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

from sphere_rotors.batch.spec import CAMPAIGN_DIR, load_spec
from sphere_rotors.io.scenario_files import parse_scenario
from sphere_rotors.planning.feedback import FeedbackOptions
from sphere_rotors.planning.optimal.replan import SOLVERS
from sphere_rotors.simulation.loop_result import RealtimeResult
from sphere_rotors.simulation.pipeline import motion_duration, run_pipeline

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_replan

#: Issue 33's bars: real-time factor, re-plan median [s], time ratio with / without faults.
RTF_BAR, MEDIAN_BAR, FAULT_BAR, CLEAN_BAR = 0.5, 0.030, 1.3, 1.1


def run_case(case: dict, faults: bool, feedback: dict) -> dict:
    """One case through the pipeline; its closed-loop figures."""
    data = {k: v for k, v in case.items() if faults or k != "faults"}
    data["feedback"] = {**data.get("feedback", {}), **feedback}
    wall = time.perf_counter()
    run = run_pipeline(parse_scenario(data, name=case["name"]))
    wall = time.perf_counter() - wall
    cl = run.closed_loop
    assert cl is not None
    rt = cl if isinstance(cl, RealtimeResult) else None
    if rt is not None:
        open_loop = rt.open_loop_time
    else:  # the stop loop: the open loop's motion (its time plan)
        pb = run.open_loop[0] if run.open_loop is not None else run.playback
        open_loop = motion_duration(run.plan, pb)
    cpu = [r.cpu_seconds for r in rt.replans if not r.correction] if rt is not None else []
    return {
        "passed": bool(run.passed), "cause": "" if run.passed else "; ".join(cl.reasons)[:90],
        "motion": cl.duration, "open_loop": open_loop, "ratio": cl.duration / open_loop,
        "rtf": rt.realtime_factor if rt is not None else math.nan,
        "plans": cl.iterations["plans"], "replan_cpu": cpu,
        "overruns": rt.overruns if rt is not None else 0,
        "corrections": rt.corrections if rt is not None else 0, "wall": wall,
    }  # fmt: skip


def median(values: list[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return statistics.median(finite) if finite else math.nan


def verdict(value: float, bar: float) -> str:
    return "met" if value <= bar else "NOT met"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--cases", type=int, default=10, help="first N robustness cases (10)")
    ap.add_argument("--loop", choices=("realtime", "stop"), default="realtime")
    ap.add_argument("--solver", choices=SOLVERS, default=FeedbackOptions().solver)
    ap.add_argument("--budget", type=float, default=FeedbackOptions().budget, help="CPU s")
    ap.add_argument("--replan-period", type=float, default=FeedbackOptions().replan_period)
    ap.add_argument("--replan-intervals", type=int, default=FeedbackOptions().replan_intervals)
    ap.add_argument("--no-solvers", action="store_true", help="skip the solver comparison")
    ap.add_argument("--solver-cases", default="L1.5",
                    help="bench_replan cases, comma-separated (paper, L1.5, L5)")  # fmt: skip
    args = ap.parse_args(argv)
    if not (args.cases >= 1 and args.budget > 0 and math.isfinite(args.budget)):
        ap.error("--cases must be ≥ 1 and --budget a positive number of CPU seconds")
    print(f"# scripts/bench_realtime.py {' '.join(argv if argv is not None else sys.argv[1:])}")
    print(f"# {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {platform.machine()}, "
          f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}, "
          f"SPHERE_ROTORS_PLAN_WORKERS={os.environ['SPHERE_ROTORS_PLAN_WORKERS']}")  # fmt: skip
    if not args.no_solvers:
        print("\n## Solver comparison (scripts/bench_replan.py)")
        bench_replan.main(["--intervals", str(args.replan_intervals),
                           "--every", str(args.replan_period),
                           "--cases", args.solver_cases])  # fmt: skip
    feedback = {"loop": args.loop}
    if args.loop == "realtime":
        feedback.update(solver=args.solver, budget=args.budget, replan_period=args.replan_period,
                        replan_intervals=args.replan_intervals)  # fmt: skip
    spec = load_spec(CAMPAIGN_DIR / "robustness.toml")
    print(f"\n## Closed loop ({feedback}) on robustness cases 0-{args.cases - 1}")
    print(f"{'case':>4s} {'faults':6s} {'passed':6s} {'motion s':>8s} {'open s':>6s} "
          f"{'ratio':>5s} {'cpu/t':>5s} {'plans':>5s} {'replan ms med':>13s} {'p99':>6s} "
          f"{'over':>4s} {'corr':>4s} {'wall s':>6s}  cause")  # fmt: skip
    rows: dict[bool, list[dict]] = {True: [], False: []}
    for i in range(args.cases):
        case = spec.case(i)
        for faults in (True, False):
            r = run_case(case, faults, feedback)
            rows[faults].append(r)
            cpu = r["replan_cpu"]
            med = 1e3 * statistics.median(cpu) if cpu else math.nan
            p99 = 1e3 * float(np.percentile(cpu, 99)) if cpu else math.nan
            print(f"{i:4d} {'yes' if faults else 'no':6s} {r['passed']!s:6s} "
                  f"{r['motion']:8.2f} {r['open_loop']:6.2f} {r['ratio']:5.2f} {r['rtf']:5.2f} "
                  f"{r['plans']:5d} {med:13.1f} {p99:6.1f} {r['overruns']:4d} "
                  f"{r['corrections']:4d} {r['wall']:6.1f}  {r['cause']}", flush=True)  # fmt: skip
    print("\n## Summary (medians over the cases; re-plan CPU pooled over every re-plan)")
    for faults in (True, False):
        rs = rows[faults]
        cpu = [c for r in rs for c in r["replan_cpu"]]
        n_re = len(cpu)
        over = sum(r["overruns"] for r in rs)
        rtf, ratio = median([r["rtf"] for r in rs]), median([r["ratio"] for r in rs])
        med = statistics.median(cpu) if cpu else math.nan
        p99 = float(np.percentile(cpu, 99)) if cpu else math.nan
        bar = FAULT_BAR if faults else CLEAN_BAR
        print(f"{'with' if faults else 'without'} faults: passed {sum(r['passed'] for r in rs)}"
              f"/{len(rs)}; controller CPU / motion time {rtf:.3f} (≤ {RTF_BAR}: "
              f"{verdict(rtf, RTF_BAR)}); executed / open-loop time {ratio:.3f} (≤ {bar}: "
              f"{verdict(ratio, bar)}); re-plans {n_re}, CPU median {1e3 * med:.1f} ms (≤ "
              f"{1e3 * MEDIAN_BAR:.0f}: {verdict(med, MEDIAN_BAR)}), p99 {1e3 * p99:.1f} ms "
              f"(≤ budget {1e3 * args.budget:.0f}: {verdict(p99, args.budget)}); overruns "
              f"{over}/{n_re}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
