"""The simulated robot is built once per scenario: one object carries the compiled model and what
is read from it, and a whole ``play`` run compiles the MJCF model at most twice."""

from __future__ import annotations

import dataclasses
import json

import mujoco
import pytest

from sphere_rotors.app.scenario_files import load_scenario, parse_scenario
from sphere_rotors.cli import main
from sphere_rotors.planning.methods import plan_by_method
from sphere_rotors.planning.planner import PlannerOptions
from sphere_rotors.simulation.checks import check_run
from sphere_rotors.simulation.mjcf import params_from_model
from sphere_rotors.simulation.pipeline import planner_params, robot_for
from sphere_rotors.simulation.playback import play_plan
from sphere_rotors.simulation.robot import build_robot

#: Compiles per built robot and per play run: the editing compile (variants are solved from it in
#: closed form) and the final one.
MAX_COMPILES = 2
SHORT = """name = "short_k10"
start = [0, 0, 0.3, 0.1, 0.1]
goal = [0, 0, 0, 0, 0]
[robot]
k = 10.0
[planner]
eta = 0.9
tol = 1e-2
timing = "quintic"
[simulation]
tolerance = 1e-2
fidelity_tolerance = 1e-2
planner_k_scale = 1.1
"""


@pytest.fixture
def compiles(monkeypatch):
    """Count every ``MjSpec.compile`` (the only way an MJCF model becomes an MjModel here)."""
    calls = []
    original = mujoco.MjSpec.compile

    def counting(self, *args, **kwargs):
        calls.append(self.modelname)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(mujoco.MjSpec, "compile", counting)
    return calls


@pytest.mark.parametrize("kwargs", [{}, {"k": 2.5}, {"k": 10.0}, {"c": 0.05, "R": 0.5}])
def test_building_a_robot_compiles_twice(compiles, kwargs):
    robot = build_robot(**kwargs)
    assert len(compiles) == MAX_COMPILES
    # Everything the robot carries agrees with a fresh reading of its model: the geometric
    # parameters, and the reduced model's about the measured contact point.
    again = params_from_model(robot.model)
    assert robot.physical == again
    assert robot.params == again.to_robot_params(robot.contact_lever) == robot.planner_params
    for name, value in kwargs.items():
        assert getattr(robot.physical, name) == pytest.approx(value, rel=1e-9)


@pytest.mark.parametrize("k", [2.5, 10.0])
def test_the_reduced_model_is_taken_about_the_contact_point(k):
    """MuJoCo applies the rolling constraint at the middle of the penetration: the lever is
    R − pen/2, and k, c follow from the inertia about that point (README of the model, step 12)."""
    robot = build_robot(k=k)
    R, Jzz, M = robot.physical.R, robot.physical.Jzz, robot.physical.M
    pen = R - robot.rest_height
    assert 1e-7 < pen < 1e-6
    assert robot.contact_lever == pytest.approx(R - pen / 2, abs=1e-12)
    p = robot.params
    assert p.R == robot.contact_lever and p.Jxx == pytest.approx(Jzz + M * p.R**2, rel=1e-14)
    assert p.k == pytest.approx(k - (k - 1) * pen / R, rel=1e-11)
    assert p.c == pytest.approx(robot.physical.Jr / p.Jxx, rel=1e-14)
    assert p.physically_realisable  # the slack of a soft contact, not a thin-shell violation


@pytest.mark.slow
def test_a_100_m_roll_follows_the_reduced_model_about_the_contact_point():
    """The benchmark's 100 m pair at k = 10 (``bench_motion.py --pairs 3``, L100_k10_1), default
    options: every gate passes (it ends 1.8e-4 from its plan). The same MuJoCo run checked against
    the reduced model with the geometric R and k (3.6e-6 higher) misses the fidelity tolerance:
    the straight roll's neutral instability turns that into centimetres. (Whether a 100 m open
    loop stays within 1e-3 of its plan depends on the plan's launch: L100_k10_0, this test's pair
    until the optimiser changed, now ends 2.5e-3 off; docs/guide/minimum-time.md, "Long rolls".)"""
    robot = build_robot(k=10.0)
    start = (-0.7874876523795419, -0.44470359561371053, -2.6517692937559634, 0.0, 0.0)
    goal = (-0.21705651501033962, -0.7783892548009197, -1.8319817774937441, 73.11328569421532,
            68.22351101340394)  # fmt: skip
    res = plan_by_method(start, goal, robot.planner_params, PlannerOptions(), robot.time_limits())
    assert res.method == "optimal", res.message
    run = play_plan(res.plan, robot)
    report = check_run(run, robot)
    assert report.passed, report.reasons
    assert max(report.fidelity_error) < 2e-4
    geometric = dataclasses.replace(robot, params=robot.physical.to_robot_params())
    assert max(check_run(run, geometric).fidelity_error) > 1e-3


@pytest.mark.slow
def test_a_play_run_compiles_the_model_at_most_twice(compiles, tmp_path):
    path = tmp_path / "short.toml"
    path.write_text(SHORT)
    out = tmp_path / "run"
    code = main(["play", str(path), "--out", str(out), "--no-video", "--no-progress"])
    # The exit code is the run's verdict (1: it failed its checks), not a crash.
    passed = json.loads((out / "report.json").read_text())["passed"]
    assert code == (0 if passed else 1)
    assert len(compiles) <= MAX_COMPILES, compiles
    assert (out / "recording.rrd").is_file()


def test_planner_params_carry_the_deliberate_k_error():
    sc = parse_scenario({"start": [0, 0, 0.3, 0, 0], "goal": [0, 0, 0, 0, 0],
                         "simulation": {"planner_k_scale": 1.2}})  # fmt: skip
    robot = robot_for(sc)
    assert robot.planner_params.k == pytest.approx(1.2 * robot.params.k, rel=1e-15)
    assert planner_params(sc, robot) is robot.planner_params


def test_the_hypothetical_k0_has_parameters_but_no_robot():
    sc = parse_scenario({"start": [0, 0, 0.3, 0, 0], "goal": [0, 0, 0, 0, 0], "robot": {"k": 0}})
    assert planner_params(sc).k == 0.0
    with pytest.raises(ValueError, match="k = 0"):
        robot_for(sc)


def test_shipped_model_is_found_without_a_path():
    robot = robot_for(load_scenario("general"))
    assert robot.model.nu == 2 and robot.physical.physically_possible
