"""The simulated robot is built once per scenario: one object carries the compiled model and what
is read from it, and a whole ``play`` run compiles the MJCF model at most twice."""

from __future__ import annotations

import json

import mujoco
import pytest

from sphere_rotors.app.scenario_files import load_scenario, parse_scenario
from sphere_rotors.cli import main
from sphere_rotors.simulation.mjcf import params_from_model
from sphere_rotors.simulation.pipeline import planner_params, robot_for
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
    # Everything the robot carries agrees with a fresh reading of its model.
    again = params_from_model(robot.model)
    assert (robot.params.k, robot.params.c, robot.R) == (again.k, again.c, again.R)
    for name, value in kwargs.items():
        assert getattr(robot.params, name) == pytest.approx(value, rel=1e-9)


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
