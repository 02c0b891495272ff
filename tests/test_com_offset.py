"""``[robot] com_offset`` (issue 34): the option in the one schema (a 3-vector, validated in the
scenario file, on the command line and in campaign specs, its columns), the MuJoCo plant built
with it (the centre of mass moved, k and c kept, zero the model bit for bit), and the physics
of an offset (planning/gravity.py): the rest attitude, checked against MuJoCo (the shell rests
there, a balanced start does not, and a damped shell settles there), and the hold time."""

from __future__ import annotations

import copy
import math
import re

import mujoco
import numpy as np
import pytest

from sphere_rotors.batch.rows import COLUMN_UNITS, COLUMNS, input_columns
from sphere_rotors.batch.spec import CampaignError, parse_distribution
from sphere_rotors.cli import main
from sphere_rotors.io.scenario_files import ScenarioError, parse_scenario
from sphere_rotors.planning.gravity import gravity_torque, hold_time, rest_attitude
from sphere_rotors.planning.orientation import (
    contact_angles_from_quaternion,
    contact_point_on_sphere,
    orientation_matrix,
)
from sphere_rotors.simulation.mjcf import SHELL_BODY, SHELL_GEOM, ModelError
from sphere_rotors.simulation.plant import plant_for
from sphere_rotors.simulation.playback import initial_physics_state
from sphere_rotors.simulation.robot import build_robot
from sphere_rotors.simulation.settings import MODEL_R, RobotSettings

BASE = {"start": [0, 0, 0, 0, 0], "goal": [0, 0, 0, 1, 0]}


def test_the_default_is_no_offset_and_a_list_reads_as_a_tuple():
    assert RobotSettings().com_offset == (0.0, 0.0, 0.0)
    sc = parse_scenario({**BASE, "robot": {"com_offset": [0.001, "-1e-3", 0]}})
    assert sc.robot.com_offset == (0.001, -0.001, 0.0)
    assert RobotSettings(com_offset=np.array([0.0, 0.002, 0.0])).com_offset == (0.0, 0.002, 0.0)


@pytest.mark.parametrize(("value", "needle"), [
    ([0.0, float("nan"), 0.0], r"com_offset\[1\]: must be finite"),
    (["inf", 0, 0], r"com_offset\[0\]"),
    ([0.0, 0.0], "com_offset: expected a list of 3 numbers"),
    ([0.0, 0.0, 0.0, 0.0], "com_offset: expected a list of 3 numbers"),
    (0.001, "com_offset: expected a list of 3 numbers"),
    ([0.0, 0.0, 1.0], "com_offset: .* outside the shell"),  # |d| = R of the shipped model
    ([0.6, 0.6, 0.6], "com_offset: .* outside the shell"),
    ([True, 0, 0], r"com_offset\[0\]"),
])  # fmt: skip
def test_bad_offsets_name_the_field(value, needle):
    with pytest.raises(ScenarioError, match=needle):
        parse_scenario({**BASE, "robot": {"com_offset": value}})


def test_the_bound_is_the_scenarios_radius():
    """|d| < R with the scenario's R when it sets one, else the shipped model's (MODEL_R, the
    compiled model's shell radius)."""
    assert parse_scenario({**BASE, "robot": {"R": 2.0, "com_offset": [0, 0, 1.5]}})
    with pytest.raises(ScenarioError, match=r"radius R = 0\.5 m"):
        parse_scenario({**BASE, "robot": {"R": 0.5, "com_offset": [0, 0, 0.5]}})
    model = build_robot().model
    assert float(model.geom_size[model.geom(SHELL_GEOM).id][0]) == MODEL_R


@pytest.mark.parametrize("value", ["[0, 0, 1.5]", "[0, 0]", "[0, nan, 0]", "[0, 'x', 0]"])
def test_bad_offsets_in_a_played_scenario_are_exit_2_with_nothing_written(tmp_path, capsys,
                                                                         value):  # fmt: skip
    f = tmp_path / "bad.toml"
    f.write_text(
        f"start = [0, 0, 0, 0, 0]\ngoal = [0, 0, 0, 0.2, 0]\n[robot]\ncom_offset = {value}\n"
    )
    out = tmp_path / "out"
    code = main(["play", str(f), "--no-video", "--out", str(out)])
    _, err = capsys.readouterr()
    assert code == 2, err
    assert "com_offset" in err and "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize(("flag", "needle"), [
    ("-0.9,-0.9,0", "com_offset: .* outside the shell"),  # a leading minus reaches the check
    ("0,0", "expected 3 comma-separated values x,y,z"),
    ("0,nan,0", "--com-offset: value 2: .nan. is not a number"),
])  # fmt: skip
def test_bad_offsets_on_the_command_line_are_exit_2(capsys, flag, needle):
    try:  # argparse's own refusals exit (2) from the parser
        code = main(["plan", "--start", "0,0,0,0,0", "--goal", "0,0,0,0.2,0", "--method",
                     "steering", "--com-offset", flag, "--json"])  # fmt: skip
    except SystemExit as e:
        code = e.code
    out, err = capsys.readouterr()
    assert code == 2 and not out, err
    assert re.search(needle, err), err


def test_campaign_specs_and_columns():
    """A spec may give a constant offset or a choice of offsets (not a uniform: a vector is not
    a real-valued key); a row has one float column per component, in metres."""
    d = parse_distribution([0.0, 0.001, 0.0], "vector", "[robot] com_offset")
    assert d.kind == "constant" and d.values == ([0.0, 0.001, 0.0],)
    c = parse_distribution({"choice": [[0, 0, 0], [0, 0, -0.002]]}, "vector", "[robot] com_offset")
    assert c.values == ([0.0, 0.0, 0.0], [0.0, 0.0, -0.002])
    with pytest.raises(CampaignError, match="com_offset: uniform needs a real-valued key"):
        parse_distribution({"uniform": [0, 1]}, "vector", "[robot] com_offset")
    with pytest.raises(CampaignError, match=r"com_offset: expected a list of 3"):
        parse_distribution([0, 1], "vector", "[robot] com_offset")
    cols = dict(COLUMNS)
    for a in "xyz":
        assert cols[f"robot_com_offset_{a}"] == "float"
        assert COLUMN_UNITS[f"robot_com_offset_{a}"] == "m"
    assert "robot_com_offset" not in cols
    row = input_columns({"case_id": 0, "scenario": {**BASE, "robot": {"com_offset": [1, 2, 3]}}})
    assert [row[f"robot_com_offset_{a}"] for a in "xyz"] == [1, 2, 3]
    assert input_columns({"case_id": 0, "scenario": BASE})["robot_com_offset_z"] == 0.0


def _com(robot) -> np.ndarray:
    """The robot's centre of mass from the sphere's centre, shell frame, read from MuJoCo."""
    m = robot.model
    data = mujoco.MjData(m)
    mujoco.mj_forward(m, data)
    shell = m.body(SHELL_BODY).id
    bodies = [b for b in range(m.nbody) if b == shell or m.body_rootid[b] == m.body_rootid[shell]]
    bodies = [b for b in bodies if b != 0]
    com = sum(m.body_mass[b] * data.xipos[b] for b in bodies) / sum(m.body_mass[b] for b in bodies)
    rot = data.xmat[shell].reshape(3, 3)
    return rot.T @ (com - data.geom_xpos[m.geom(SHELL_GEOM).id])


def test_the_plant_carries_the_offset_and_keeps_k_and_c():
    d = np.array([0.003, -0.002, 0.004])
    nominal, offset = build_robot(), build_robot(com_offset=d)
    np.testing.assert_allclose(_com(offset), d, atol=1e-12)
    assert np.abs(_com(nominal)).max() < 1e-15
    assert offset.physical.com_offset == pytest.approx(np.linalg.norm(d), abs=1e-12)
    # The shell's inertia about the centre is kept: the reduced model's k and c are the same.
    assert offset.physical.k == pytest.approx(nominal.physical.k, rel=1e-12)
    assert offset.physical.c == pytest.approx(nominal.physical.c, rel=1e-12)
    assert offset.physical.physically_possible
    # Zero is the model, bit for bit (the same arrays compiled).
    zero = build_robot(com_offset=(0.0, 0.0, 0.0))
    for name in ("body_ipos", "body_iquat", "body_inertia", "body_mass", "geom_size",
                 "actuator_gainprm", "actuator_biasprm"):  # fmt: skip
        np.testing.assert_array_equal(getattr(zero.model, name), getattr(nominal.model, name))
    with pytest.raises(ModelError, match=r"com_offset: .* outside the shell"):
        build_robot(com_offset=(0.0, 0.0, 1.0))


@pytest.mark.parametrize("command", ["plan", "play"])
def test_an_offset_with_a_goal_off_its_rest_set_is_refused(tmp_path, capsys, command):
    """The planner models a [robot] com_offset between states at rest only (test_gravity_plan.py):
    a goal off the rest set is exit 2, naming the option and the plant fault to use."""
    f = tmp_path / "offset.toml"
    f.write_text("start = [0, 0, 0, 0, 0]\ngoal = [0, 0, 0, 0.2, 0]\n[robot]\n"
                 "com_offset = [0.001, 0, 0]\n")  # fmt: skip
    out = tmp_path / "out"
    args = [command, str(f)] + (["--no-video", "--out", str(out)] if command == "play" else [])
    code = main(args)
    _, err = capsys.readouterr()
    assert code == 2, err
    assert "com_offset" in err and "[faults] com_offset_x" in err and "Traceback" not in err
    assert not out.exists()
    # At rest the CoM is straight below the centre, d/|d| = c(ϑ, ϕ)/R: here d along +n1, so
    # ϑ = −π/2, ϕ = 0, on the singular line, where no plan starts: said so, no goal named
    # (a tilted offset's nearest rest goal: test_gravity_plan.py).
    theta, phi = rest_attitude([0.001, 0, 0])
    assert (theta, phi) == pytest.approx((-math.pi / 2, 0.0))
    assert "lies in the rotors' plane" in err and "singular line" in err
    assert "nearest goal" not in err


def test_a_robot_built_without_the_scenarios_offset_is_refused():
    """plant_for: the scenario asks for an offset the nominal robot was not built with (a
    balanced robot would be simulated for it, silently)."""
    sc = parse_scenario({**BASE, "robot": {"com_offset": [0.0, 0.0, 0.004]}})
    with pytest.raises(ModelError, match=r"\[robot\] com_offset"):
        plant_for(sc, build_robot())
    robot = build_robot(com_offset=sc.robot.com_offset)
    assert plant_for(sc, robot) is robot  # no fault: the nominal robot is the plant


def test_the_rest_attitude_puts_the_centre_of_mass_below_the_centre():
    rng = np.random.default_rng(4)
    for d in [*rng.normal(size=(20, 3)) * 0.01, np.array([0, 0, -0.01]), np.array([0, 0, 0.01])]:
        theta, phi = rest_attitude(d, reference=1.0)
        down = contact_point_on_sphere(theta, phi)  # the shell's point straight below the centre
        np.testing.assert_allclose(down, d / np.linalg.norm(d), atol=1e-12)
        assert abs(theta - 1.0) <= math.pi + 1e-12
        for psi in (0.0, 2.0):  # ψ is free: the centre of mass stays straight below
            rd = orientation_matrix(theta, phi, psi) @ d
            np.testing.assert_allclose(rd[:2], 0.0, atol=1e-14)
            assert rd[2] < 0
            assert np.abs(gravity_torque((theta, phi, psi), d, 7.0)).max() < 1e-12
    with pytest.raises(ValueError, match="com_offset is zero"):
        rest_attitude((0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="com_offset"):
        rest_attitude((0.0, np.nan, 0.0))


def _run(model, robot, start, seconds):
    data = mujoco.MjData(model)
    state, _ = initial_physics_state(robot, start)
    mujoco.mj_setState(model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    for _ in range(round(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)
    a = robot.free_qpos
    return contact_angles_from_quaternion(data.qpos[a + 3 : a + 7], reference=start[:3])


@pytest.mark.slow
def test_mujoco_rests_at_the_rest_attitude():
    """A shell with a 4.9 mm offset (rotors held) placed at rest_attitude stays there for 3 s
    (1e-6 rad); placed balanced-upright it rolls away; with the shell's rotation damped it
    settles at the rest attitude from 0.36 rad away (an 8.4 cm offset, so that the pendulum's
    period, about 8 s, fits the test)."""
    d = np.array([0.004, -0.002, 0.002])
    robot = build_robot(com_offset=d)
    theta, phi = rest_attitude(d)
    rest = np.array([theta, phi, 0.7, 0.0, 0.0])
    np.testing.assert_allclose(_run(robot.model, robot, rest, 3.0)[:2], rest[:2], atol=1e-6)
    upright = _run(robot.model, robot, np.array([0.0, 0.0, 0.7, 0.0, 0.0]), 3.0)
    assert np.abs(upright[:2]).max() > 0.05
    d = np.array([0.06, -0.03, 0.05])
    robot = build_robot(com_offset=d)
    theta, phi = rest_attitude(d)
    damped = copy.deepcopy(robot.model)
    damped.dof_damping[robot.free_dof + 3 : robot.free_dof + 6] = 15.0
    end = _run(damped, robot, np.array([theta + 0.3, phi - 0.2, 0.7, 0.0, 0.0]), 16.0)
    np.testing.assert_allclose(end[:2], (theta, phi), atol=1e-3)


def test_the_hold_time():
    """Jr q̇max / (m g |d|), the shortest over all poses; at a pose, |d_h| replaces |d| (the
    same for a horizontal offset, longer otherwise, infinite at rest)."""
    m, jr, qmax = 7.0, 0.25, 200.0
    d = np.array([0.0, 0.005, 0.0])
    bound = hold_time(d, m, jr, qmax)
    assert bound == pytest.approx(jr * qmax / (m * 9.81 * 0.005), rel=1e-14)
    assert hold_time(d, m, jr, qmax, state=(0.0, 0.0, 0.0)) == pytest.approx(bound, rel=1e-12)
    tilted = hold_time(d, m, jr, qmax, state=(0.0, 0.6, 0.0))
    assert tilted == pytest.approx(bound / math.cos(0.6), rel=1e-12)
    theta, phi = rest_attitude(d)
    assert hold_time(d, m, jr, qmax, state=(theta, phi, 1.0)) > 1e12 * bound
    assert hold_time((0.0, 0.0, 0.0), m, jr, qmax) == math.inf
    with pytest.raises(ValueError, match="Jr"):
        hold_time(d, m, -1.0, qmax)
