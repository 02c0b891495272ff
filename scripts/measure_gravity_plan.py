"""Plans for a robot with a centre-of-mass offset, played open loop in MuJoCo (issue 34).

For each offset (along (1, −1, −3)/√11, not a body axis) and motion (between states at rest,
``rest_attitude(d)``, with a heading change), the scenario is run through ``run_pipeline`` (the
minimum-time plan with the momentum as a state or, failing it, the driftless one, polished on the
gravity model, played at its own timing on the robot built with the offset), and the driftless plan
of the same motion is played on the same robot (its own time plan). One row each: which planner
gave the speeds, the gravity plan's duration over the driftless minimum time, its planning time
(``plan_seconds``) and the whole pipeline's wall time, the end of its speeds integrated
by scipy's DOP853 on the gravity model (pose error to the goal, |L(T)|), MuJoCo's goal error and
checks, and the driftless plan's goal error in MuJoCo.

    .venv/bin/python scripts/measure_gravity_plan.py
    .venv/bin/python scripts/measure_gravity_plan.py --direction 0,0,-1 --sizes 2.5 --motions 1
"""

from __future__ import annotations

import argparse
import math
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("SPHERE_ROTORS_PLAN_WORKERS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

from sphere_rotors.io.scenario_files import parse_scenario
from sphere_rotors.planning.gravity import rest_attitude
from sphere_rotors.planning.gravity_model import GravityModel
from sphere_rotors.planning.methods import plan_by_method
from sphere_rotors.planning.optimal.gravity_path import dop853_end
from sphere_rotors.planning.state import wrapped_difference
from sphere_rotors.simulation.pipeline import robot_for, run_pipeline
from sphere_rotors.simulation.playback import play_plan

#: Motions from the origin: distance [m], heading change [rad], direction of travel [rad].
MOTIONS = ((0.8, 1.0, 0.5), (1.5, 1.5, -0.6), (5.0, -1.0, 0.3), (20.0, 0.5, 0.15))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--direction", default="1,-1,-3", help="the offset's direction (shell frame)"
    )
    parser.add_argument("--sizes", default="1,2.5,5", help="|d| [mm]")
    parser.add_argument("--motions", default="0,1,2", help="indices into MOTIONS")
    args = parser.parse_args()
    direction = np.array([float(v) for v in args.direction.split(",")])
    direction /= np.linalg.norm(direction)
    sizes = [1e-3 * float(v) for v in args.sizes.split(",")]
    motions = [MOTIONS[int(i)] for i in args.motions.split(",")]
    print(
        "| \\|d\\| [mm] | motion | planner | × minimum time | duration [s] | DOP853 pose error | "
        "DOP853 |L(T)| "
        "| MuJoCo goal error | checks | driftless in MuJoCo | planning [s] | pipeline [s] |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for size in sizes:
        d = tuple(float(v) for v in size * direction)
        theta, phi = rest_attitude(d)
        for dist, dpsi, ang in motions:
            start = [theta, phi, 0.0, 0.0, 0.0]
            goal = [theta, phi, dpsi, dist * math.cos(ang), dist * math.sin(ang)]
            sc = parse_scenario({"name": "offset", "start": start, "goal": goal,
                                 "robot": {"com_offset": list(d)}})  # fmt: skip
            robot = robot_for(sc)
            wall = time.perf_counter()
            run = run_pipeline(sc, robot=robot)
            seconds = time.perf_counter() - wall
            name = f"{dist:g} m, Δψ {dpsi:g}"
            drift = plan_by_method(start, goal, robot.planner_params, sc.planner,
                                   robot.time_limits())  # fmt: skip
            pb = play_plan(drift.plan, robot)
            miss = float(np.abs(wrapped_difference(pb.final_state, goal)).max())
            if not run.plan.converged:
                print(f"| {1e3 * size:g} | {name} | – | – | – | – | – | – | – | {run.plan.message} | "
                      f"{miss:.2e} | {run.plan.plan_seconds:.1f} | {seconds:.0f} |")  # fmt: skip
                continue
            model = GravityModel(robot.planner_params, d)
            end, L = dop853_end(run.plan.plan, model)
            pose = float(np.abs(wrapped_difference(end, goal)).max())
            ratio = run.plan.duration / drift.plan.duration  # the driftless minimum time
            how = "NLP" if "; gravity NLP: " in run.plan.message else "polish"
            print(f"| {1e3 * size:g} | {name} | {how} | {ratio:.2f} | {run.plan.duration:.2f} | "
                  f"{pose:.1e} | "
                  f"{np.linalg.norm(L):.1e} | {max(run.goal_error):.1e} | "
                  f"{'passed' if run.checks.passed else 'failed'} | {miss:.2e} | "
                  f"{run.plan.plan_seconds:.1f} | {seconds:.0f} |", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
