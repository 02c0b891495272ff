"""The closed loop on the cases of issue 17, with default planner options, in MuJoCo.

Each case is a scenario with ``[simulation] closed_loop = true`` and no ``[planner]`` table (the
default planner), run through the pipeline (:func:`sphere_rotors.pipeline.run_pipeline`): the
open loop and the closed loop on the same plant. Prints one row per case: did the closed loop
reach the goal within tolerance with every gate passed, its error to the goal, the largest
tracking error, slip and friction demand, plans, seconds of motion (the hold included) and wall
time; the open loop's error to the goal beside it; and, with ``[feedback] hold_time``, the
largest error to the goal during the hold and the rotor speed headroom at its end (NaN: no
hold).

    .venv/bin/python scripts/measure_closed_loop.py               # every case
    .venv/bin/python scripts/measure_closed_loop.py k0.5 100m     # some of them
    .venv/bin/python scripts/measure_closed_loop.py --planner 'optimize = "rotor_effort"'
    .venv/bin/python scripts/measure_closed_loop.py --feedback 'loop = "realtime"'
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import tomllib

os.environ.setdefault("MUJOCO_GL", "egl")

from sphere_rotors.io.scenario_files import parse_scenario
from sphere_rotors.simulation.pipeline import run_pipeline

NEAR = ([0, 0, 1.5, 1, 1], [0, 0, 0, 0, 0])
#: name: (start, goal, planner k scale ([simulation] planner_k_scale), μ ([robot] friction))
CASES: dict[str, tuple[list, list, float, float | None]] = {
    "k0.5": (*NEAR, 0.5, None),
    "k0.7": (*NEAR, 0.7, None),
    "k1.3": (*NEAR, 1.3, None),
    "k1.6": (*NEAR, 1.6, None),
    "k1.2_mu0.6": (*NEAR, 1.2, 0.6),
    "k1.3_mu0.6": (*NEAR, 1.3, 0.6),
    "k0.5_mu0.5": (*NEAR, 0.5, 0.5),
    "30m_k1.3": ([0, 0, 0.5, 30, 0], [0, 0, 0, 0, 0], 1.3, None),
    "100m": ([0, 0, 0, 100, 0], [0, 0, 0, 0, 0], 1.0, None),
    # Others like them: off the pole at both ends, a larger heading change.
    "k1.3_off_pole": ([0.4, -0.3, 2.5, 2, -1], [-0.2, 0.3, 0, 0, 0], 1.3, None),
    "k0.7_3m": ([0, 0, -1.0, -2, 2.2], [0, 0, 0.5, 0, 0], 0.7, None),
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="*", help=f"some of: {', '.join(CASES)} (default: all)")
    ap.add_argument(
        "--planner",
        default="",
        help="a [planner] table body (TOML), e.g. 'optimize = \"rotor_effort\"'",
    )
    ap.add_argument(
        "--feedback",
        default="",
        help="a [feedback] table body (TOML), e.g. 'loop = \"realtime\"'",
    )
    ap.add_argument("--json", action="store_true", help="one JSON object per case")
    args = ap.parse_args()
    names = args.cases or list(CASES)
    unknown = [n for n in names if n not in CASES]
    if unknown:
        ap.error(f"unknown case(s) {unknown}; known: {', '.join(CASES)}")
    planner = tomllib.loads(args.planner) if args.planner else {}
    feedback = tomllib.loads(args.feedback) if args.feedback else {}
    print(f"{'case':15s} {'passed':6s} {'goal error':>10s} {'tracking':>9s} {'slip':>8s} "
          f"{'friction':>8s} {'plans':>5s} {'motion s':>8s} {'wall s':>7s} {'open-loop goal':>14s} "
          f"{'hold error':>10s} {'headroom':>8s}")  # fmt: skip
    failed = 0
    for name in names:
        start, goal, k_scale, mu = CASES[name]
        data = {"name": f"cl_{name}", "start": start, "goal": goal,
                "simulation": {"closed_loop": True, "planner_k_scale": k_scale}}  # fmt: skip
        if mu is not None:
            data["robot"] = {"friction": mu}
        if planner:
            data["planner"] = planner
        if feedback:
            data["feedback"] = feedback
        wall = time.perf_counter()
        run = run_pipeline(parse_scenario(data))
        wall = time.perf_counter() - wall
        cl = run.closed_loop
        assert cl is not None
        row = {
            "case": name, "passed": bool(run.passed), "goal_error": max(cl.errors),
            "tracking_error": max(cl.tracking_error), "slip": cl.gates.slip_max,
            "friction": cl.gates.friction_demand_max, "plans": cl.iterations["plans"],
            "motion": float(cl.trace.t[-1]), "wall": wall, "open_goal_error": max(run.goal_error),
            "cause": run.cause, "hold_time": cl.hold_time, "hold_error": cl.hold_max_error,
            "hold_headroom": cl.hold_headroom,
        }  # fmt: skip
        failed += not row["passed"]
        if args.json:
            print(json.dumps(row))
        else:
            print(f"{name:15s} {row['passed']!s:6s} {row['goal_error']:10.2e} "
                  f"{row['tracking_error']:9.3f} {row['slip']:8.1e} {row['friction']:8.3f} "
                  f"{row['plans']:5d} {row['motion']:8.1f} {wall:7.1f} "
                  f"{row['open_goal_error']:14.3g} {row['hold_error']:10.2e} "
                  f"{row['hold_headroom']:8.3f}" + ("" if row["passed"] else f"  {run.cause}"))  # fmt: skip
        sys.stdout.flush()
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
