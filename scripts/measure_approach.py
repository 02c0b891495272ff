"""Where the real-time loop's time goes: one robustness case with its faults, the hand-over.

Runs case ``--case`` of ``robustness.toml`` through the pipeline with ``[feedback] loop =
"realtime"`` (plus ``--feedback`` TOML lines) in this process and prints one JSON line: passed,
the executed / open-loop time, when the real-time part handed over to the stop-and-replan loop's
final approach (seconds, and its share of the executed time), the estimated error there, the
approach's plans, the controller's CPU. One process per case (the machine's load moves the
CPU figures, never the motion: ``replan_iterations`` caps the re-plans). The figures of
docs/guide/closed-loop.md's "Where the time goes with faults" come from this.

    .venv/bin/python scripts/measure_approach.py --case 2
    .venv/bin/python scripts/measure_approach.py --case 2 --feedback 'approach_iterations = 40'
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import tomllib

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before casadi loads its OpenBLAS
os.environ.setdefault("SPHERE_ROTORS_PLAN_WORKERS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

import sphere_rotors.simulation.realtime as realtime
from sphere_rotors.batch.spec import CAMPAIGN_DIR, load_spec
from sphere_rotors.io.scenario_files import parse_scenario
from sphere_rotors.planning.state import wrapped_difference
from sphere_rotors.simulation.loop_result import RealtimeResult
from sphere_rotors.simulation.pipeline import run_pipeline


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", type=int, required=True, help="robustness case id")
    ap.add_argument("--feedback", default="", help="[feedback] TOML lines added to the case's")
    ap.add_argument("--no-faults", action="store_true", help="without the case's [faults]")
    args = ap.parse_args(argv)
    try:
        extra = tomllib.loads(args.feedback)
    except tomllib.TOMLDecodeError as e:
        ap.error(f"--feedback is not TOML: {e}")
    case = load_spec(CAMPAIGN_DIR / "robustness.toml").case(args.case)
    data = {k: v for k, v in case.items() if not (args.no_faults and k == "faults")}
    data["feedback"] = {**data.get("feedback", {}), "loop": "realtime", **extra}
    seen: dict = {}
    inner = realtime.steer_receding

    def recorded(est, goal, *a, **kw):
        resume = kw.get("resume")
        seen["handover"] = float(resume.trace.t[-1] - resume.trace.t[0]) if resume else 0.0
        seen["handover_error"] = float(np.abs(wrapped_difference(est, goal)).max())
        return inner(est, goal, *a, **kw)

    realtime.steer_receding = recorded
    wall = time.perf_counter()
    run = run_pipeline(parse_scenario(data, name=case["name"]))
    wall = time.perf_counter() - wall
    cl = run.closed_loop
    assert isinstance(cl, RealtimeResult), "not the real-time loop"
    motion = cl.motion_duration
    hand = seen.get("handover", motion)
    row = {
        "case": args.case, "passed": bool(run.passed), "ratio": cl.time_ratio,
        "motion": motion, "open_loop": cl.open_loop_time, "handover": hand,
        "handover_ratio": hand / cl.open_loop_time,
        "handover_error": seen.get("handover_error", float("nan")),
        "approach_share": (motion - hand) / motion if motion > 0 else float("nan"),
        "approach_plans": cl.corrections if "handover" in seen else 0,
        "corrections": cl.corrections, "replans": len(cl.replans),
        "cpu_motion": cl.realtime_factor, "fallback": bool(cl.fallback), "wall": wall,
        "cause": "" if run.passed else "; ".join(cl.reasons)[:160],
    }  # fmt: skip
    print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
