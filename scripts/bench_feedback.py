"""Speed of the controller in the MuJoCo loop against the open-loop rollout, in one process.

The same time-optimal plan (a few steering iterations at k = 4) is played four ways, each
``--repeat`` times (the best run counts): the open-loop ``play_plan`` (``mujoco.rollout``), the
stepped open loop (MuJoCo stepped from Python, no controller), the stepped loop with the
time-varying LQR at the default control period (gains included), and the same with run-time
faults (command noise, a push, a noisy delayed estimate). Prints steps per second and the ratio
of each to the rollout.

    .venv/bin/python scripts/bench_feedback.py [--repeat 3] [--no-fail]

``--no-fail`` always exits 0; otherwise the exit code is 1 when the LQR loop runs at less than
half the rollout's steps per second (the target of issue 17: keep the loop fast).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")

from sphere_rotors.planning.feedback import FeedbackOptions
from sphere_rotors.planning.planner import plan_motion
from sphere_rotors.planning.planner_options import PlannerOptions
from sphere_rotors.planning.timing.time_plan import time_plan
from sphere_rotors.simulation.faults import Faults
from sphere_rotors.simulation.plant import PlantRun
from sphere_rotors.simulation.playback import play_plan
from sphere_rotors.simulation.robot import build_robot
from sphere_rotors.simulation.tracking import track_plan

START, GOAL = (0.0, 0.0, 1.0, 0.8, 0.6), (0.0, 0.0, 0.0, 0.0, 0.0)
#: The LQR loop must keep at least this share of the rollout's speed.
MIN_RATIO = 0.5


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-fail", action="store_true")
    args = ap.parse_args()
    robot = build_robot(k=4.0)
    res = plan_motion(START, GOAL, robot.planner_params, PlannerOptions())
    plan = time_plan(res.plan, robot.time_limits()).plan
    noisy = Faults(command_noise=0.5, push_impulse=0.2, push_time=2.0, angle_noise=1e-4,
                   position_noise=1e-4, estimate_delay=0.005)  # fmt: skip

    def rollout() -> int:
        return len(play_plan(plan, robot, time_scale=1.0).trace) - 1

    def stepped(feedback: bool, faults: Faults) -> int:
        run = PlantRun(robot, faults, 0, START, GOAL)
        run.reset(START)
        tr = track_plan(plan, robot, run, FeedbackOptions(), feedback=feedback)
        return len(tr.playback.trace) - 1

    ways = {
        "open loop, mujoco.rollout": rollout,
        "open loop, stepped": lambda: stepped(False, Faults()),
        "LQR in the loop": lambda: stepped(True, Faults()),
        "LQR in the loop, with faults": lambda: stepped(True, noisy),
    }
    rates: dict[str, float] = {}
    for name, fn in ways.items():
        best = float("inf")
        steps = 0
        for _ in range(args.repeat):
            t = time.perf_counter()
            steps = fn()
            best = min(best, time.perf_counter() - t)
        rates[name] = steps / best
    base = rates["open loop, mujoco.rollout"]
    print(
        f"{plan.duration:.2f} s of motion, {steps} steps of {robot.dt * 1e3:g} ms, best of "
        f"{args.repeat}"
    )
    for name, r in rates.items():
        print(f"{name:32s} {r:9.0f} steps/s   ratio {r / base:5.2f}")
    ok = rates["LQR in the loop"] / base >= MIN_RATIO
    return 0 if ok or args.no_fail else 1


if __name__ == "__main__":
    sys.exit(main())
