"""The state estimator's accuracy against MuJoCo's truth at the sensor levels of issue 34.

The truth: the shipped long_translation robot's minimum-time motion of 1.5 m and 0.5 rad of
heading, played in MuJoCo, with 2 s of rest before it (the estimate settles, as a robot's would
before it moves) and 1 s after. For each sensor suite, the measurements are drawn with seeds
0..N-1 and filtered with the default options; the figures are over the samples from the end of
the first rest on (the motion and the rest after it). Prints one Markdown table (the one in
docs/guide/estimation.md).

    .venv/bin/python scripts/estimator_accuracy.py            # 5 seeds per suite
    .venv/bin/python scripts/estimator_accuracy.py --seeds 20
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")

from sphere_rotors import load_scenario
from sphere_rotors.estimation.run import estimator_accuracy
from sphere_rotors.estimation.sensors import (
    BNO085_DYNAMIC,
    BNO085_GAME_DYNAMIC,
    DEG,
    MOCAP_POSITION,
    AttitudeSpec,
    GyroSpec,
    PositionSpec,
    SensorSuite,
    Truth,
    issue_suite,
)
from sphere_rotors.planning.methods import plan_by_method
from sphere_rotors.planning.planner_options import PlannerOptions
from sphere_rotors.simulation.pipeline import robot_for
from sphere_rotors.simulation.playback import play_plan


def campaign_suite(attitude: float, position: float) -> SensorSuite:
    """One attitude estimate (100 Hz) and motion capture's position (50 Hz), both 20 ms late,
    and the MPU-6050-class gyro at 200 Hz (0.05 °/s, bias ≤ 0.5 °/s)."""
    return SensorSuite(GyroSpec(rate=200.0),
                       (AttitudeSpec(rate=100.0, delay=0.02, noise=attitude),),
                       PositionSpec(rate=50.0, delay=0.02, noise=position))  # fmt: skip


SUITES = {
    "attitude 0.5°, position 0.2 mm": campaign_suite(0.5 * DEG, MOCAP_POSITION[0]),
    "attitude 0.5°, position 1 mm": campaign_suite(0.5 * DEG, MOCAP_POSITION[1]),
    "attitude 2.5° (BNO085 game, dynamic), position 0.2 mm": campaign_suite(
        BNO085_GAME_DYNAMIC, MOCAP_POSITION[0]
    ),
    "attitude 2.5° (BNO085 game, dynamic), position 1 mm": campaign_suite(
        BNO085_GAME_DYNAMIC, MOCAP_POSITION[1]
    ),
    "attitude 3.5° (BNO085, dynamic), position 1 mm": campaign_suite(
        BNO085_DYNAMIC, MOCAP_POSITION[1]
    ),
    "BNO085 3.5° + mocap 0.5° and 1 mm, 100 Hz": issue_suite(),
}


def truth() -> tuple[Truth, float]:
    """The played motion with its rests, and the robot's radius."""
    robot = robot_for(load_scenario("long_translation"))
    res = plan_by_method((0, 0, 0, 0, 0), (0, 0, 0.5, 1.5, 0), robot.planner_params,
                         PlannerOptions(), robot.time_limits())  # fmt: skip
    tr = play_plan(res.plan, robot).trace
    return Truth.from_quaternions(tr.t, tr.quat, tr.pos[:, :2]).with_rest(2.0, 1.0), float(
        robot.planner_params.R
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=5, help="seeded runs per suite (default 5)")
    args = p.parse_args()
    if args.seeds < 1:
        p.error("--seeds must be at least 1")
    tr, radius = truth()
    print(f"| sensors ({args.seeds} seeds) | attitude RMS (p99) | raw | position RMS (p99) | raw "
          "| bias error | mean NEES | CPU per update |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for name, suite in SUITES.items():
        r = estimator_accuracy(tr, suite, radius, range(args.seeds), after=2.0)
        raw_p = r.raw_position_rms or float("nan")
        print(f"| {name} | {r.attitude_rms / DEG:.3f}° ({r.attitude_p99 / DEG:.3f}°) | "
              f"{r.raw_attitude_rms / DEG:.2f}° | {r.position_rms * 1e3:.3f} mm "
              f"({r.position_p99 * 1e3:.3f} mm) | {raw_p * 1e3:.2f} mm | "
              f"{r.bias_error / DEG:.3f} °/s | {r.nees_mean:.1f} | {r.step_cpu * 1e3:.2f} ms |")  # fmt: skip


if __name__ == "__main__":
    main()
