"""Friction the paper's own pace needs, measured in MuJoCo, and executed durations of the time laws.

For each scenario: its plan played at time scale 1 (ΔT = 1 s per circle, the scenario's timing
law, no slow-down) on its model with a friction coefficient far above the need (``--mu``) and
actuator ranges opened wide, so the contact sticks and the actuators do not saturate. The needed
μ is the largest horizontal over normal contact force measured in MuJoCo
(:func:`sphere_rotors.simulation.measures.measured_friction_demand`), next to the plan-based estimate
(``playback.plan_demand``). Then the executed motion time of the time-optimal and the uniform
laws with the default margins.

    PYTHONPATH=$PWD MUJOCO_GL=egl python scripts/measure_paper_pace.py paper_k2.5 paper_k10
"""

from __future__ import annotations

import argparse

import numpy as np

from sphere_rotors.io.scenario_files import load_scenario
from sphere_rotors.planning.planner import plan_motion
from sphere_rotors.planning.timing import TimingOptions, plan_demand, time_plan
from sphere_rotors.simulation.checks import check_run
from sphere_rotors.simulation.measures import measured_friction_demand
from sphere_rotors.simulation.mjcf import compile_model, robot_spec
from sphere_rotors.simulation.pipeline import robot_for
from sphere_rotors.simulation.playback import play_plan
from sphere_rotors.simulation.robot import SimRobot


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scenarios", nargs="*", default=["paper_k2.5", "paper_k10"])
    ap.add_argument("--mu", type=float, default=20.0, help="friction of the measuring model")
    args = ap.parse_args()
    print("| scenario | k | μ needed, measured | μ needed, estimate | slip max [m/s] | "
          "peak pair speed [rad/s] | optimal [s] | uniform [s] (factor) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for name in args.scenarios:
        sc = load_scenario(name)
        r, s = sc.robot, sc.simulation
        model = robot_for(sc)
        res = plan_motion(sc.start, sc.goal, model.planner_params, sc.planner)
        spec = robot_spec(k=r.k, c=r.c, R=r.R, mu=args.mu, actuator=s.actuator)
        for act in spec.actuators:
            act.ctrlrange = [-1e5, 1e5]
            act.forcerange = [-1e6, 1e6]
        wide = SimRobot.from_model(compile_model(spec))
        pb = play_plan(res.plan, wide, time_scale=1.0)
        _, ratio = measured_friction_demand(pb, wide)
        rep = check_run(pb, wide)
        est = plan_demand(res.plan, model.time_limits(), 1.0)
        opt = time_plan(res.plan, model.time_limits(TimingOptions.of(s)), s.law)
        uni = time_plan(res.plan, model.time_limits(), "uniform")
        print(
            f"| {sc.name} | {round(wide.params.k, 3):g} | {np.max(ratio):.2f} | {est['friction']:.2f} | "
            f"{rep.gates.slip_max:.1e} | {np.abs(pb.trace.rotor_speed).max():.0f} | "
            f"{opt.executed_duration:.1f} | {uni.executed_duration:.0f} ({uni.time_scale:g}) |"
        )


if __name__ == "__main__":
    main()
