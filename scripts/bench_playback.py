"""Benchmark MuJoCo playback: cost against a bare ``mj_step`` loop, and batch speed-up on 2 cores.

Prints ratios against baselines measured in the same process and a PASS/FAIL line per bar:
playback plus checks at most 1.5× the bare loop over the same number of steps; batch validation on
2 workers at least 1.7× faster than on 1. Exit code 1 on a FAIL unless ``--no-fail``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from sphere_rotors.batch.validation import run_validation
from sphere_rotors.io.scenario_files import shipped_scenarios
from sphere_rotors.planning.planner import PlannerOptions, plan_motion
from sphere_rotors.simulation.checks import check_run
from sphere_rotors.simulation.commands import PlanGrid
from sphere_rotors.simulation.playback import initial_physics_state, play_plan
from sphere_rotors.simulation.robot import build_robot

PLAYBACK_BAR = 1.5
BATCH_BAR = 1.7
TIME_SCALE = 2.5
SCENARIO = """name = "bench_{i}"
start = [0, 0, {psi}, 0.3, 0.2]
goal = [0, 0, 0, 0, 0]
[robot]
k = 5.0
[planner]
eta = 0.9
timing = "quintic"
[simulation]
time_scale = 2.5
"""


def bench_playback() -> float:
    robot = build_robot(k=5.0)
    model = robot.model
    plan = plan_motion((0, 0, 0.5, 0.3, 0.2), (0, 0, 0, 0, 0), robot.planner_params,
                       PlannerOptions(eta=0.9, timing="quintic")).plan  # fmt: skip
    commands = PlanGrid.of(plan, robot.dt, TIME_SCALE).commands()
    ids = robot.actuator_ids

    # Baseline: the bare Python mj_step loop over the same steps and commands.
    data = mujoco.MjData(model)
    state, _ = initial_physics_state(robot, plan.start)
    mujoco.mj_setState(model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    wall = time.perf_counter()
    for u in commands:
        data.ctrl[ids[0]], data.ctrl[ids[1]] = u
        mujoco.mj_step(model, data)
    bare = time.perf_counter() - wall

    wall = time.perf_counter()
    run = play_plan(plan, robot, time_scale=TIME_SCALE)
    report = check_run(run, robot)
    full = time.perf_counter() - wall
    ratio = full / bare
    print(f"steps                 {len(commands)}")
    print(f"bare mj_step loop     {bare:.3f} s ({bare / len(commands) * 1e6:.1f} µs/step)")
    print(
        f"playback + checks     {full:.3f} s (rollout {run.wall_seconds:.3f} s), passed={report.passed}"
    )
    print(f"ratio                 {ratio:.2f} (bar ≤ {PLAYBACK_BAR})")
    return ratio


def bench_batch(n: int | None) -> float:
    """Batch validation on 1 and 2 workers: the shipped scenarios (n None), or n short
    synthetic ones (quicker, but with few tasks the 2-worker run is load-imbalanced)."""
    with tempfile.TemporaryDirectory() as tmp:
        if n is None:
            paths = [str(p) for p in shipped_scenarios()]
            n = len(paths)
        else:
            paths = []
            for i in range(n):
                p = Path(tmp) / f"bench_{i}.toml"
                p.write_text(SCENARIO.format(i=i, psi=0.4 + 0.05 * i))
                paths.append(str(p))
        wall = time.perf_counter()
        one = run_validation(paths, jobs=1)
        t1 = time.perf_counter() - wall
        wall = time.perf_counter()
        two = run_validation(paths, jobs=2)
        t2 = time.perf_counter() - wall
    same = all(
        np.array_equal(a["final_state"], b["final_state"]) for a, b in zip(one, two, strict=True)
    )
    ratio = t1 / t2
    print(f"batch of {n}: 1 worker {t1:.2f} s, 2 workers {t2:.2f} s, identical results: {same}")
    print(f"speed-up              {ratio:.2f} (bar ≥ {BATCH_BAR})")
    return ratio


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-fail", action="store_true", help="always exit 0")
    parser.add_argument(
        "--scenarios", type=int, default=None,
        help="use N short synthetic scenarios instead of the shipped ones (default: shipped)",
    )  # fmt: skip
    args = parser.parse_args(argv)
    ok = True
    r = bench_playback()
    line = "PASS" if r <= PLAYBACK_BAR else "FAIL"
    ok &= line == "PASS"
    print(f"{line} playback+checks / bare mj_step = {r:.2f} ≤ {PLAYBACK_BAR}")
    r = bench_batch(args.scenarios)
    line = "PASS" if r >= BATCH_BAR else "FAIL"
    ok &= line == "PASS"
    print(f"{line} batch speed-up on 2 workers = {r:.2f} ≥ {BATCH_BAR}")
    return 0 if ok or args.no_fail else 1


if __name__ == "__main__":
    sys.exit(main())
