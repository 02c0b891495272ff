"""The stop loop at a real robot's sensor levels: the raw estimate path against the filter.

Each case is a clean motion (no plant fault) run through the pipeline with ``[simulation]
closed_loop = true`` (the default stop loop), once per estimate path:

- ``raw``: today's ``[faults]`` estimate, the true pose 20 ms old plus white noise at the sensors'
  levels (``angle_noise`` 2.5° per axis, ``rate_noise`` 0.05 °/s, ``position_noise`` 1 mm);
- ``eskf``: ``estimator = "eskf"`` with the ``[faults]`` sensor defaults (a BNO085's 2.5°
  attitude at 100 Hz, an MPU-6050 gyro at 200 Hz, 0.05 °/s with a bias ≤ 0.5 °/s, motion
  capture's 1 mm at 100 Hz, 20 ms delays), fused by the error-state filter.

Prints one row per case and path: passed, the cause, plans, the closed loop's executed time over
the open loop's, the error to the goal, and the filter's accuracy (RMS and p99 error angle and
distance) against the sensors' own.

    .venv/bin/python scripts/measure_estimator_loop.py                 # every case, both paths
    .venv/bin/python scripts/measure_estimator_loop.py 0.8m --paths eskf --seeds 1 2 3
    .venv/bin/python scripts/measure_estimator_loop.py --loop realtime
    .venv/bin/python scripts/measure_estimator_loop.py --paths eskf --tolerance 0.012
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")

from sphere_rotors.io.scenario_files import parse_scenario
from sphere_rotors.simulation.pipeline import run_pipeline

DEG = 3.141592653589793 / 180.0
#: name: (start, goal)
CASES = {
    "0.8m": ([0, 0, 0, 0, 0], [0, 0, 0, 0.8, 0]),
    "1.5m": ([0, 0, 0, 0, 0], [0, 0, 0.5, 1.2, 0.9]),
}
#: The estimate paths' [faults] tables.
PATHS = {
    "raw": {"angle_noise": 2.5 * DEG, "rate_noise": 0.05 * DEG, "position_noise": 1e-3,
            "estimate_delay": 0.02},
    "eskf": {"estimator": "eskf"},
}  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="*", help=f"some of: {', '.join(CASES)} (default: all)")
    ap.add_argument("--paths", nargs="+", default=list(PATHS), choices=list(PATHS))
    ap.add_argument("--seeds", nargs="+", type=int, default=[1])
    ap.add_argument("--loop", default="stop", choices=("stop", "realtime"),
                    help="[feedback] loop (default: the stop loop)")  # fmt: skip
    ap.add_argument("--tolerance", type=float,
                    help="[simulation] tolerance, the goal tolerance (default: the default)")  # fmt: skip
    ap.add_argument("--json", action="store_true", help="one JSON object per run")
    args = ap.parse_args()
    names = args.cases or list(CASES)
    unknown = [n for n in names if n not in CASES]
    if unknown:
        ap.error(f"unknown case(s) {unknown}; known: {', '.join(CASES)}")
    print(f"{'case':5s} {'path':4s} {'seed':>4s} {'passed':6s} {'plans':>5s} {'time s':>6s} "
          f"{'open s':>6s} {'ratio':>5s} {'goal err':>8s} {'margin':>8s} {'att rms':>8s} {'att p99':>8s} "
          f"{'raw att':>8s} {'pos rms':>8s} {'pos p99':>8s} {'raw pos':>8s} {'wall':>5s}  cause")  # fmt: skip
    for name in names:
        start, goal = CASES[name]
        for path in args.paths:
            for seed in args.seeds:
                data = {"name": f"estimator_{name}_{path}", "start": start, "goal": goal,
                        "simulation": {"closed_loop": True}, "feedback": {"loop": args.loop},
                        "faults": PATHS[path] | {"seed": seed}}  # fmt: skip
                if args.tolerance is not None:
                    data["simulation"]["tolerance"] = args.tolerance
                wall = time.perf_counter()
                run = run_pipeline(parse_scenario(data))
                wall = time.perf_counter() - wall
                cl = run.closed_loop
                assert cl is not None
                e = cl.estimator
                nan = float("nan")
                row = {
                    "case": name, "path": path, "seed": seed, "passed": bool(run.passed),
                    "cause": run.cause, "plans": cl.iterations["plans"],
                    "executed": cl.duration, "open_loop": run.motion_duration,
                    "goal_error": max(cl.errors), "margin": cl.estimate_margin,
                    "attitude_rms": e.attitude_rms if e else nan,
                    "attitude_p99": e.attitude_p99 if e else nan,
                    "raw_attitude_rms": e.raw_attitude_rms if e else nan,
                    "position_rms": e.position_rms if e else nan,
                    "position_p99": e.position_p99 if e else nan,
                    "raw_position_rms": (e.raw_position_rms or nan) if e else nan,
                    "wall": wall,
                }  # fmt: skip
                if args.json:
                    print(json.dumps(row))
                else:
                    r = row
                    print(f"{name:5s} {path:4s} {seed:4d} {r['passed']!s:6s} {r['plans']:5d} "
                          f"{r['executed']:6.1f} {r['open_loop']:6.2f} "
                          f"{r['executed'] / r['open_loop']:5.1f} {r['goal_error']:8.1e} {r['margin']:8.1e} "
                          f"{r['attitude_rms']:8.1e} {r['attitude_p99']:8.1e} "
                          f"{r['raw_attitude_rms']:8.1e} {r['position_rms']:8.1e} "
                          f"{r['position_p99']:8.1e} {r['raw_position_rms']:8.1e} "
                          f"{wall:5.0f}  {r['cause']}")  # fmt: skip
                sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
