"""The unknown centre-of-mass offset estimated from the hold (simulation/com_estimate.py)
against the plant's true offset, read from MuJoCo's bodies."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sphere_rotors.app.report import report_markdown
from sphere_rotors.io.scenario_files import parse_scenario
from sphere_rotors.simulation.com_estimate import estimate_offset
from sphere_rotors.simulation.mass_offset import com_offset_of
from sphere_rotors.simulation.pipeline import run_pipeline
from sphere_rotors.simulation.plant import plant_for
from sphere_rotors.simulation.robot import build_robot
from sphere_rotors.simulation.trace import Trace

GOAL = [0.0, 0.0, 0.4, 0.5, 0.2]


def _scenario(offset, hold=2.0):
    return parse_scenario({
        "name": "offset", "start": [0, 0, 0, 0, 0], "goal": GOAL, "robot": {"k": 4.0},
        "simulation": {"closed_loop": True},
        "feedback": {"initial_step": 1.0, "hold_time": hold},
        "faults": {"com_offset_x": offset[0], "com_offset_y": offset[1]}})  # fmt: skip


def test_the_truth_is_the_plants_centre_of_mass_from_mujocos_bodies():
    robot = build_robot(k=4.0)
    np.testing.assert_allclose(com_offset_of(robot.model), 0.0, atol=1e-12)
    plant = plant_for(_scenario((-8e-5, 1e-4)), robot)
    np.testing.assert_allclose(com_offset_of(plant.model), [-8e-5, 1e-4, 0.0], atol=1e-12)


@pytest.fixture(scope="module")
def offset_run():
    return run_pipeline(_scenario((-8e-5, 1e-4)))


@pytest.mark.slow
def test_an_unknown_offset_is_estimated_from_the_hold_within_ten_percent(offset_run):
    """The planner is not told the offset; the hold's momentum rate finds it (measured: 0.029 %
    of |d| = 1.28e-4 m; 4.3 % while the shell's inertia counted M R² twice)."""
    cl = offset_run.closed_loop
    assert cl.converged and cl.hold_time > 0, cl.reasons
    o = cl.com_offset
    assert o is not None and o.samples > 1000
    truth = np.array(o.truth[:2])
    assert o.error < 2e-3 * np.linalg.norm(truth)
    assert o.error == pytest.approx(math.dist(o.estimate, truth))
    # The record and the report carry it.
    rec = offset_run.to_dict()["closed_loop"]["com_offset"]
    assert rec["estimate"] == list(o.estimate) and rec["truth"] == list(o.truth)
    assert "centre-of-mass offset estimated from the hold" in report_markdown(
        offset_run.to_dict(), "offset"
    )


@pytest.mark.slow
def test_a_balanced_robot_is_estimated_balanced_and_no_hold_no_estimate(offset_run):
    balanced = run_pipeline(_scenario((0.0, 0.0))).closed_loop
    assert balanced.com_offset is not None
    # The noise floor of the fit is far below the offset estimated above.
    assert np.linalg.norm(balanced.com_offset.estimate) < 0.1 * np.linalg.norm(
        offset_run.closed_loop.com_offset.truth
    )
    assert run_pipeline(_scenario((-8e-5, 1e-4), hold=0.0)).closed_loop.com_offset is None


def test_the_fit_inverts_a_known_gravity_torque_in_any_heading():
    """Rotors ramping at the rate a known offset's torque demands, the shell still at heading
    ψ: the fit returns that offset in the shell frame (the frames and signs of the formula)."""
    robot = build_robot(k=4.0)
    p, g = robot.physical, -robot.model.opt.gravity[2]
    n = 400
    t = np.arange(n) * 0.005
    zeros = {k: np.zeros((n, m)) for k, m in (("state", 5), ("planned", 5), ("pos", 3),
                                              ("rotor_angle", 2), ("command", 2))}  # fmt: skip
    for psi in (0.0, 0.7, -2.0):
        d = np.array([3e-4, -1e-4])  # shell frame
        c, s = math.cos(psi), math.sin(psi)
        rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        r = rz @ np.array([*d, 0.0])
        tau = p.M * g * np.array([-r[1], r[0], 0.0])
        rate = (rz.T @ tau)[:2] / p.Jr  # the rotor axes are the shell's x and y
        quat = np.tile([math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2)], (n, 1))
        synth = Trace(t=t, quat=quat, rotor_speed=np.outer(t, rate), **zeros,
                      segment=np.zeros(n, dtype=np.intp), piece=np.zeros(n, dtype=np.intp),
                      segment_part=np.array(["hold"]), segment_iteration=np.zeros(1, np.intp))  # fmt: skip
        est = estimate_offset(synth, np.ones(n, bool), p, g, np.array([*d, 0.0]))
        assert est is not None and est.error < 1e-12
    assert estimate_offset(synth, np.zeros(n, bool), p, g, np.zeros(3)) is None


def test_the_shells_momentum_is_taken_about_the_contact_point():
    """Rotors at rest, the shell rolling about the world x axis at the rate α t: the momentum
    about the contact point grows at Jxx α (Jxx = Jzz + M R², the inertia about a horizontal
    axis through the contact point), so the fit finds the offset whose torque that is. With
    Jxx + M R² (the centre's height counted twice) it would be 1.77× too large."""
    robot = build_robot(k=4.0)
    p, g = robot.physical, -robot.model.opt.gravity[2]
    n, alpha = 400, 2e-3
    t = np.arange(n) * 0.005
    angle = 0.5 * alpha * t**2
    quat = np.stack([np.cos(angle / 2), np.sin(angle / 2), 0 * t, 0 * t], axis=1)
    zeros = {k: np.zeros((n, m)) for k, m in (("state", 5), ("planned", 5), ("pos", 3),
                                              ("rotor_angle", 2), ("command", 2),
                                              ("rotor_speed", 2))}  # fmt: skip
    synth = Trace(t=t, quat=quat, **zeros, segment=np.zeros(n, dtype=np.intp),
                  piece=np.zeros(n, dtype=np.intp), segment_part=np.array(["hold"]),
                  segment_iteration=np.zeros(1, np.intp))  # fmt: skip
    world = np.array([0.0, -p.Jxx * alpha / (p.M * g), 0.0])  # τ = M g (−r_y, r_x, 0) = Jxx α e_x
    c, s = math.cos(angle[-1]), math.sin(angle[-1])
    truth = np.array([[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]]) @ world  # shell frame at the end
    est = estimate_offset(synth, np.ones(n, bool), p, g, truth)
    assert est is not None and est.error < 1e-9 * np.linalg.norm(truth)
