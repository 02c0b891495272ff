"""Check (b) of the run checks on plants with a centre-of-mass offset: the gravity model (what
check (b) compares with on such a plant) against the driftless model, and what the check costs.

One motion is planned for the balanced robot and played open loop (default tail) on each plant:
the scenario's ``[faults] com_offset_x`` (``simulation.plant.plant_for``: the shell's mass moved,
its own inertia kept) and ``build_robot(com_offset=...)`` (the inertia about the centre kept).
One row per plant: the largest error of each model over the run, any coordinate [rad, R], and the
CPU time of ``check_run`` and of check (b) alone with each model (best of ``--repeat``).

    .venv/bin/python scripts/measure_fidelity_check.py
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("SPHERE_ROTORS_PLAN_WORKERS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

from sphere_rotors.io.scenario_files import parse_scenario
from sphere_rotors.planning.methods import plan_by_method
from sphere_rotors.planning.planner_options import PlannerOptions
from sphere_rotors.planning.state import in_radii
from sphere_rotors.simulation import checks
from sphere_rotors.simulation.plant import plant_for
from sphere_rotors.simulation.playback import play_plan
from sphere_rotors.simulation.robot import build_robot

GOAL = (0.4, -0.3, 1.2, 1.0, 0.6)
OFFSETS = (1e-3, 2.5e-3, 5e-3)  # along n1 [m] (R = 1 m)


def _cpu(call: Callable[[], object], repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.process_time()
        call()
        best = min(best, time.process_time() - t0)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=3, help="timings: best of this many")
    args = parser.parse_args()
    nominal = build_robot()
    plan = plan_by_method((0.0,) * 5, GOAL, nominal.planner_params, PlannerOptions(),
                          nominal.time_limits()).plan  # fmt: skip
    print(
        "| plant | offset [mm] | run [s] | driftless | gravity model | check_run [s] old / new "
        "| check (b) [s] old / new |"
    )
    print("|---|---|---|---|---|---|---|")
    for d in OFFSETS:
        scenario = parse_scenario({"name": "o", "start": [0] * 5, "goal": list(GOAL),
                                   "faults": {"com_offset_x": d}})  # fmt: skip
        for name, plant in (("`[faults] com_offset_x`", plant_for(scenario, nominal)),
                            ("`build_robot(com_offset=)`", build_robot(com_offset=(d, 0, 0)))):  # fmt: skip
            pb = play_plan(plan, plant)
            tr, p = pb.trace, plant.params
            drift = checks.reduced_model_error(tr, p)
            grav, _ = checks.plant_model_error(pb, plant)
            new = _cpu(lambda pl=plant, b=pb: checks.check_run(b, pl), args.repeat)
            new_b = _cpu(lambda pl=plant, b=pb: checks.plant_model_error(b, pl), args.repeat)
            old_b = _cpu(lambda t=tr, q=p: checks.reduced_model_error(t, q), args.repeat)
            balanced, checks.BALANCED = checks.BALANCED, float("inf")  # the check as it was
            try:
                old = _cpu(lambda pl=plant, b=pb: checks.check_run(b, pl), args.repeat)
            finally:
                checks.BALANCED = balanced
            print(f"| {name} | {1e3 * d:g} | {tr.t[-1] - tr.t[0]:.2f} | "
                  f"{max(in_radii(drift, p.R)):.2e} | {max(in_radii(grav, p.R)):.2e} | "
                  f"{old:.3f} / {new:.3f} ({new / old:.1f}×) | "
                  f"{old_b:.3f} / {new_b:.3f} ({new_b / old_b:.1f}×) |")  # fmt: skip


if __name__ == "__main__":
    main()
