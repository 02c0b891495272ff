"""The reduced model with the gravity torque against MuJoCo, for centre-of-mass offsets of 1-5 mm.

Each motion is planned once for the balanced robot (default minimum-time planner) and played
open loop, with a rest of ``--tail`` seconds after it (rotors held, gravity alone), on the
shipped robot with each offset built in (``build_robot(com_offset=d)``). The gravity model
(:mod:`sphere_rotors.planning.gravity_model`) and the driftless one are driven by the rotor speeds
MuJoCo recorded (:func:`sphere_rotors.simulation.gravity_fidelity.gravity_fidelity`); one row per
motion and offset: the largest pose error of each, any coordinate, in radians and radii.

    .venv/bin/python scripts/measure_gravity_model.py
    .venv/bin/python scripts/measure_gravity_model.py --tail 3
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("SPHERE_ROTORS_PLAN_WORKERS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

from sphere_rotors.planning.methods import plan_by_method
from sphere_rotors.planning.planner_options import PlannerOptions
from sphere_rotors.simulation.gravity_fidelity import gravity_fidelity
from sphere_rotors.simulation.playback import play_plan
from sphere_rotors.simulation.robot import build_robot

#: Motions (start at the origin, upright): goals (ϑ, ϕ, ψ, x, y).
MOTIONS = {"1.2 m, ψ 1.2": (0.4, -0.3, 1.2, 1.0, 0.6), "2.2 m, ψ 2": (0.0, 0.0, 2.0, 2.0, -1.0)}
#: Offsets [m], shell frame (the shipped R is 1 m: 1 mm = 0.001 R).
OFFSETS = ((0.0, 0.0, 0.0), (0.001, 0.0, 0.0), (0.0, -0.003, 0.0), (0.002, -0.002, 0.003),
           (0.0, 0.0, -0.005), (0.005, 0.0, 0.0))  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--tail", type=float, default=1.5, help="rest after the motion [s]")
    args = parser.parse_args()
    nominal = build_robot()
    print(
        "| motion | offset d [mm] | run [s] | gravity model | without v_P × v_G "
        "| without ΔI_P | driftless | max \\|ΔL\\| | max \\|L\\| |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for name, goal in MOTIONS.items():
        result = plan_by_method((0.0,) * 5, goal, nominal.planner_params, PlannerOptions(),
                                nominal.time_limits())  # fmt: skip
        for d in OFFSETS:
            robot = build_robot(com_offset=d)
            wall = time.perf_counter()
            playback = play_plan(result.plan, robot, tail_time=args.tail)
            f = gravity_fidelity(playback, robot)
            mm = ", ".join(f"{1e3 * v:g}" for v in d)
            worst = [f.largest(f.without_moving_contact), f.largest(f.without_offset_inertia)]
            print(
                f"| {name} | ({mm}) | {f.seconds:.2f} | {f.worst:.2e} | {worst[0]:.2e} | "
                f"{worst[1]:.2e} | {f.driftless_worst:.2e} | {f.momentum_error:.1e} | "
                f"{f.momentum_max:.2f} |"
                f" <!-- {playback.status.value}, {time.perf_counter() - wall:.1f} s -->"
            )


if __name__ == "__main__":
    main()
