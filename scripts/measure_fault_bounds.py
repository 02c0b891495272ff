"""The closed loop with every fault of the robustness campaign at its bound, at 0.8-10 m.

Issue 33's "holds where it failed": the robustness campaign's fault ranges
(``sphere_rotors/batch/campaigns/robustness.toml``) each taken at the end farthest from no fault
(a scale or a friction at the end farthest from 1, the others at their largest magnitude; a
symmetric range at its upper end), the floor's μ at its lowest, the start's tilt and heading at
the edge of their ranges, and one push at 1 s across the motion. Each motion runs through the
pipeline (:func:`sphere_rotors.simulation.pipeline.run_pipeline`) with default planner options
and the chosen loops; one row per motion and loop: whether it reached the goal with every gate
passed, the executed time over the open-loop minimum time, plans, and the cause of a failure.

    .venv/bin/python scripts/measure_fault_bounds.py                 # both loops, 4 motions
    .venv/bin/python scripts/measure_fault_bounds.py --loops realtime --distances 0.8 1.5
    .venv/bin/python scripts/measure_fault_bounds.py --show          # the faults, then stop
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
import tomllib

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("SPHERE_ROTORS_PLAN_WORKERS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

from sphere_rotors.batch.spec import CAMPAIGN_DIR
from sphere_rotors.io.scenario_files import eval_expression, parse_scenario
from sphere_rotors.simulation.pipeline import run_pipeline

#: Faults whose no-fault value is 1 (the others' is 0).
UNIT = ("plant_k_scale", "plant_c_scale", "plant_mass_scale", "plant_R_scale", "weak_force",
        "weak_speed", "servo_bandwidth", "patch_friction")  # fmt: skip
#: Of these the fault is the low end (a slower servo), where the range is symmetric about 1.
LOW = ("servo_bandwidth",)
#: Not levels: when and where the push comes (one push at 1 s, across a motion along the
#: diagonal), and which pair is weak.
FIXED = {"push_time": 1.0, "push_bearing": 3 * math.pi / 4, "weak_pair": "y"}


def _value(v: object) -> float:
    """A number of the spec (``"pi/2"``-style strings too)."""
    return eval_expression(v, "robustness.toml") if isinstance(v, str) else float(v)  # type: ignore[arg-type]


def at_bounds(spec: dict) -> dict:
    """The spec's ``[faults]`` with every drawn level at its bound (the module text)."""
    faults: dict = {}
    for name, rule in spec["faults"].items():
        if name in FIXED:
            faults[name] = FIXED[name]
        elif isinstance(rule, dict) and "uniform" in rule:
            lo, hi = (_value(v) for v in rule["uniform"])
            none = 1.0 if name in UNIT else 0.0
            tie = abs(abs(lo - none) - abs(hi - none)) <= 1e-12
            faults[name] = lo if (name in LOW if tie else abs(lo - none) > abs(hi - none)) else hi
        elif not isinstance(rule, dict):
            faults[name] = rule
    return faults


def open_loop_time(run) -> float:
    """The open-loop minimum time of the run's plan, as executed (its time plan)."""
    ol = getattr(run.closed_loop, "open_loop_time", math.nan)
    tp = run.playback.time_plan
    if math.isnan(ol) and tp is not None:
        ol = tp.plan.duration * tp.time_scale
    return ol


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--distances", nargs="+", type=float, default=[0.8, 1.5, 5.0, 10.0])
    ap.add_argument("--loops", nargs="+", choices=("stop", "realtime"),
                    default=["stop", "realtime"])  # fmt: skip
    ap.add_argument("--feedback", default="", help="more [feedback] (TOML), for every run")
    ap.add_argument("--show", action="store_true", help="print the faults and stop")
    args = ap.parse_args()
    with open(CAMPAIGN_DIR / "robustness.toml", "rb") as f:
        spec = tomllib.load(f)
    faults = at_bounds(spec)
    mu = min(_value(v) for v in spec["robot"]["friction"]["uniform"])
    tilt = max(abs(_value(v)) for v in spec["start"]["theta"]["uniform"])
    heading = max(abs(_value(v)) for v in spec["start"]["psi"]["uniform"])
    print("faults:", ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v!r}"
                               for k, v in faults.items()), f"; floor μ = {mu:g}")  # fmt: skip
    if args.show:
        return 0
    try:
        extra = tomllib.loads(args.feedback)
    except tomllib.TOMLDecodeError as e:
        print(f"error: --feedback: {e}", file=sys.stderr)
        return 2
    base = {k: v for k, v in spec.get("feedback", {}).items() if k != "max_replans"}
    head = f"{'motion':>7} {'loop':>9} {'passed':>6} {'ratio':>6} {'plans':>5} {'wall s':>7}  cause"
    print(head)
    passed = total = 0
    for d in args.distances:
        for loop in args.loops:
            c = d / math.sqrt(2)
            data = {
                "start": [tilt, -tilt, heading, 0.0, 0.0], "goal": [0.0, 0.0, 0.0, c, c],
                "robot": {"friction": mu}, "simulation": {"closed_loop": True},
                "faults": dict(faults), "feedback": {**base, **extra, "loop": loop},
            }  # fmt: skip
            began = time.perf_counter()
            run = run_pipeline(parse_scenario(data, name=f"bounds_{d:g}m_{loop}"))
            wall = time.perf_counter() - began
            cl = run.closed_loop
            ok = cl.passed
            ratio = cl.duration / open_loop_time(run)
            why = run.cause
            print(f"{d:>6g}m {loop:>9} {'yes' if ok else 'no':>6} {ratio:>6.2f} "
                  f"{cl.iterations['plans']:>5} {wall:>7.1f}  {why[:100]}", flush=True)  # fmt: skip
            passed, total = passed + ok, total + 1
    print(f"passed {passed}/{total}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
