"""Checks (b), (d) and (e) of the run checks against the model that describes the plant
(simulation/checks.py, issue 34): on a plant with a centre-of-mass offset, the gravity model with
the plant's true offset, which an open-loop run passes where the driftless model fails it, whose
torque's impulse check (d) subtracts from the momentum and whose momentum check (e) takes the n3
part of; without an offset, the driftless model and a conserved momentum, exactly as before."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from sphere_rotors.app.report import report_markdown
from sphere_rotors.io.scenario_files import parse_scenario
from sphere_rotors.planning.feedback import FeedbackOptions
from sphere_rotors.planning.gravity_model import (
    GravityModel,
    measured_speeds,
    rollout,
    rollout_sampled,
)
from sphere_rotors.planning.methods import plan_by_method, planner_for
from sphere_rotors.planning.orientation import orientation_matrix, quaternion_from_matrix
from sphere_rotors.planning.params import RobotParams
from sphere_rotors.planning.planner_options import PlannerOptions
from sphere_rotors.planning.reduced_rollout import integrate_reduced
from sphere_rotors.planning.state import in_radii
from sphere_rotors.simulation import checks
from sphere_rotors.simulation.checks import check_run, reduced_model_error
from sphere_rotors.simulation.closed_loop import steer_receding
from sphere_rotors.simulation.measures import realisability_series
from sphere_rotors.simulation.pipeline import run_pipeline
from sphere_rotors.simulation.plant import PlantRun, plant_for
from sphere_rotors.simulation.playback import play_plan
from sphere_rotors.simulation.robot import build_robot
from sphere_rotors.simulation.settings import GateOptions

GOAL = (0.0, 0.0, 0.4, 0.5, 0.2)
BARS = GateOptions()  # the default fidelity_tolerance, 1e-3
#: The shipped robot's quantities (R = 1 m, M = 7 kg, Jzz = 2.0575 kg m², Jr = 0.245 kg m²).
PARAMS = RobotParams.from_inertia(R=1.0, M=7.0, Jzz=2.0575333333333354, Jr=0.245)


def _samples(dt: float = 5e-4, seconds: float = 2.0):
    """A rotor history sampled as MuJoCo records it (angles and speeds), up to 60 rad/s."""
    t = np.arange(0.0, seconds + dt / 2, dt)
    angle = np.stack([-40 / 1.3 * np.cos(1.3 * t), 30 / 0.7 * np.sin(0.7 * t) - 10 * t], 1)
    speed = np.stack([40 * np.sin(1.3 * t), 30 * np.cos(0.7 * t) - 10], 1)
    return t, angle, speed


def test_the_sampled_rollout_is_the_adaptive_one_and_the_driftless_checks():
    """Check (b)'s integration (Runge-Kutta, one step per sample) against DOP853 at rtol 1e-12 on
    the same Hermite rotor speeds with a (2, −2, 3) mm offset, and, without an offset and
    momentum, against the driftless check's own integration (the same scheme)."""
    t, angle, speed = _samples()
    quat0 = quaternion_from_matrix(orientation_matrix(0.2, -0.3, 0.5))
    model = GravityModel(PARAMS, (0.002, -0.002, 0.003))
    L0 = (0.05, -0.02, 0.01)
    quats, xy, L = rollout_sampled(model, t, angle, speed, quat0, (0.1, -0.2), L0)
    want = rollout(model, measured_speeds(t, angle, speed), t, quat0, (0.1, -0.2), L0, rtol=1e-12)
    sign = np.sign(np.sum(quats * want[0], axis=1, keepdims=True))  # q and −q: one rotation
    # measured 6.6e-12 (quaternion), 8.0e-12 m, 2.4e-12 kg m²/s
    assert np.abs(quats - sign * want[0]).max() < 1e-10
    assert np.abs(xy - want[1]).max() < 1e-10 and np.abs(L - want[2]).max() < 1e-10
    assert np.abs(L - L[0]).max() > 1e-2  # the torque acted
    quats, xy, L = rollout_sampled(GravityModel(PARAMS), t, angle, speed, quat0, (0.1, -0.2))
    q_red, xy_red = integrate_reduced(quat0, np.array([0.1, -0.2]), np.diff(angle, axis=0),
                                      PARAMS, speeds=speed, dt=np.diff(t))  # fmt: skip
    # measured 6.5e-15 and 9.0e-15: the same scheme, to rounding
    assert np.abs(quats - q_red).max() < 1e-13 and np.abs(xy - xy_red).max() < 1e-13
    assert not np.any(L)
    with pytest.raises(ValueError, match="strictly increasing sample times"):
        rollout_sampled(model, t[::-1], angle, speed, quat0, (0.0, 0.0))


@pytest.fixture(scope="module")
def nominal():
    return build_robot()


@pytest.fixture(scope="module")
def plan(nominal):
    """A short motion planned for the balanced robot (the planner is not told the offset)."""
    result = plan_by_method((0.0,) * 5, GOAL, nominal.planner_params, PlannerOptions(),
                            nominal.time_limits())  # fmt: skip
    assert result.converged, result.message
    return result.plan


def _faulted(nominal, offset_x: float):
    """The plant of a scenario with ``[faults] com_offset_x`` (R = 1 m: metres)."""
    scenario = parse_scenario({"name": "offset", "start": [0] * 5, "goal": list(GOAL),
                               "faults": {"com_offset_x": offset_x}})  # fmt: skip
    return plant_for(scenario, nominal)


def _worst(errors, plant) -> float:
    return max(in_radii(errors, plant.params.R))


@pytest.mark.slow
@pytest.mark.parametrize("offset_x", [1e-3, 5e-3])
def test_an_unbalanced_plant_passes_check_b_against_the_gravity_model(nominal, plan, offset_x):
    """Open loop on a plant with a 1 mm or 5 mm offset: the gravity model at the plant's offset
    is within the default fidelity_tolerance, the driftless model on the same run is not."""
    plant = _faulted(nominal, offset_x)
    pb = play_plan(plan, plant)
    assert pb.ok, pb.message
    rep = check_run(pb, plant, BARS)
    assert rep.fidelity_model == f"gravity model, offset ({offset_x:g}, 0, 0) m"
    assert rep.to_dict()["fidelity_model"] == rep.fidelity_model
    assert f"fidelity: against the {rep.fidelity_model}." in report_markdown(rep.to_dict(), "o")
    gravity, driftless = _worst(rep.fidelity_error, plant), _worst(
        reduced_model_error(pb.trace, plant.params), plant)  # fmt: skip
    assert gravity <= BARS.fidelity_tolerance < driftless, (gravity, driftless)
    assert not any("fidelity" in r for r in rep.reasons), rep.reasons
    # The check can still fail: the same run against a model with a 5 % k error.
    wrong = replace(plant.params, k=1.05 * plant.params.k)
    bad = check_run(pb, plant, BARS, params=wrong)
    assert any(r.startswith(f"model fidelity error ({rep.fidelity_model}) in ")
               for r in bad.reasons), bad.reasons  # fmt: skip


@pytest.mark.slow
def test_on_an_offset_built_into_the_robot_check_b_is_at_mujocos_floor(plan):
    """build_robot(com_offset=d) keeps the inertia about the centre, as the gravity model
    assumes: check (b) is at MuJoCo's own floor (3e-9 on the balanced robot)."""
    plant = build_robot(com_offset=(0.002, -0.002, 0.003))
    pb = play_plan(plan, plant)
    rep = check_run(pb, plant, BARS)
    assert rep.fidelity_model == "gravity model, offset (0.002, -0.002, 0.003) m"
    assert _worst(rep.fidelity_error, plant) < 2e-8  # tests/test_gravity_model.py MOTION_BAR
    assert _worst(reduced_model_error(pb.trace, plant.params), plant) > 1e-3


def test_on_an_unbalanced_plant_check_d_subtracts_the_gravity_models_impulse(nominal, plan):
    """Open loop on a 1 mm plant: gravity changes the momentum about the contact point by 6.7e-3
    of the rotors' scale, which is physics, not error; less the impulse of the gravity model's
    torque on MuJoCo's states, the drift is at MuJoCo's floor (measured 1.5e-7, as on the
    balanced robot). The torque is linear in the offset, so a model with the offset 10 % off
    leaves 10 % of the impulse (measured 0.1000002)."""
    plant = _faulted(nominal, 1e-3)
    pb = play_plan(plan, plant)
    assert pb.ok, pb.message
    rep = check_run(pb, plant, BARS)
    assert rep.momentum_drift == rep.series.momentum_drift.max() < 1e-6, rep.momentum_drift
    assert rep.momentum_model == rep.fidelity_model == "gravity model, offset (0.001, 0, 0) m"
    assert rep.to_dict()["momentum_model"] == rep.momentum_model
    assert f"Momentum drift: against the {rep.momentum_model}." in report_markdown(
        rep.to_dict(), "o")  # fmt: skip
    conserved = realisability_series(pb, plant).momentum_drift.max()
    assert conserved > 1e-3, conserved
    model = checks.plant_gravity_model(plant)[0]
    off = replace(model, offset=tuple(1.1 * v for v in model.offset))
    wrong = realisability_series(pb, plant, gravity=off).momentum_drift.max()
    assert wrong == pytest.approx(0.1 * conserved, rel=1e-2), (wrong, conserved)


def test_on_an_unbalanced_plant_check_e_takes_the_gravity_models_momentum(nominal, plan):
    """Open loop on a 1 mm plant: the shell's momentum about the contact point has the n3 part
    gravity gave it, 1.2e-2 of |Jω| read against the driftless L = 0 (measured 1.15e-2); against
    the gravity model's momentum L(0) + ∫ L̇ dt it is 9.7e-7 (the [faults] plant's inertia is
    not the model's isotropic one, d²: 2.5e-5 at 5 mm; 2.0e-8 on build_robot(com_offset=), the
    balanced floor). A model with the offset 10 % off leaves 10 % (measured 0.1001), and with no
    offset it is the driftless residual."""
    plant = _faulted(nominal, 1e-3)
    pb = play_plan(plan, plant)
    assert pb.ok, pb.message
    rep = check_run(pb, plant, BARS)
    assert rep.realisability_residual == rep.series.residual.max() < 1e-5, rep.series.residual.max()
    driftless = realisability_series(pb, plant)
    assert driftless.residual.max() > 1e-3, driftless.residual.max()
    model = checks.plant_gravity_model(plant)[0]
    off = replace(model, offset=tuple(1.1 * v for v in model.offset))
    wrong = realisability_series(pb, plant, gravity=off).residual.max()
    assert wrong == pytest.approx(0.1 * driftless.residual.max(), rel=1e-2)
    none = realisability_series(pb, plant, gravity=replace(model, offset=(0.0, 0.0, 0.0)))
    np.testing.assert_array_equal(none.residual_t, driftless.residual_t)
    np.testing.assert_allclose(none.residual, driftless.residual, rtol=1e-9, atol=1e-12)


def test_a_balanced_plant_keeps_the_driftless_check(nominal, plan, monkeypatch):
    """Without an offset, check (b) is the driftless model's, bit for bit, and the report has no
    fidelity_model: the gravity model is not integrated at all."""

    def refuse(*args, **kwargs):
        raise AssertionError("the gravity model was integrated for a balanced plant")

    monkeypatch.setattr(checks, "gravity_model_error", refuse)
    monkeypatch.setattr(GravityModel, "momentum_rate", refuse)
    monkeypatch.setattr(GravityModel, "momentum", refuse)
    pb = play_plan(plan, nominal)
    rep = check_run(pb, nominal, BARS)
    assert rep.fidelity_error == reduced_model_error(pb.trace, nominal.params)
    assert rep.fidelity_model is None and "fidelity_model" not in rep.to_dict()
    # Check (d) too: the momentum's change, conserved, as before (the same code path).
    assert rep.momentum_model is None and "momentum_model" not in rep.to_dict()
    assert "Momentum drift: against" not in report_markdown(rep.to_dict(), "o")
    np.testing.assert_array_equal(rep.series.momentum_drift,
                                  realisability_series(pb, nominal).momentum_drift)  # fmt: skip
    # And check (e): n3 · Jω / |Jω|, the driftless model's (the same code path).
    np.testing.assert_array_equal(rep.series.residual,
                                  realisability_series(pb, nominal).residual)  # fmt: skip
    assert "against the" not in report_markdown(rep.to_dict(), "o")
    assert rep.passed, rep.reasons
    np.testing.assert_array_less(rep.fidelity_error, 1e-6)


@pytest.mark.slow
def test_the_closed_loop_reports_check_b_against_the_gravity_model():
    """The stop loop on a plant with an unknown 1.5e-4 R offset (converges, 12.6 s): its record
    names the gravity model, which follows MuJoCo where the driftless model is far off
    (measured 3.7e-8 against 8.1e-2)."""
    start, goal = [0.0, 0.0, 0.6, 0.4, 0.3], [0.0] * 5
    robot = build_robot(k=4.0)
    sc = parse_scenario({"name": "h", "start": start, "goal": goal, "robot": {"k": 4.0},
                         "simulation": {"closed_loop": True},
                         "faults": {"com_offset_x": 1.5e-4}})  # fmt: skip
    plant = plant_for(sc, robot)
    run = PlantRun(plant, sc.faults, 0, start, goal)
    res = steer_receding(start, goal, planner_for(PlannerOptions(), robot.planner_params), robot,
                         run, FeedbackOptions(initial_step=1.0))  # fmt: skip
    assert res.converged, res.reasons
    assert res.summary()["fidelity_model"] == "gravity model, offset (0.00015, 0, 0) m"
    gravity = _worst(res.checks.fidelity_error, plant)
    driftless = _worst(reduced_model_error(res.playback.trace, plant.params), plant)
    assert gravity < 1e-6 and driftless > 1e-2, (gravity, driftless)


@pytest.mark.slow
def test_an_open_loop_on_an_unbalanced_plant_fails_for_its_plan_not_for_check_b():
    """With check (b) passed, an open loop on a 1 mm plant fails by its error to plan alone, so
    the pipeline plays the plan again tracked (as for a planner's k error): the tracked run's
    correction says the plan was made for another robot (measured 0.40 rad/s > 0.01)."""
    sc = parse_scenario({"name": "o", "start": [0] * 5, "goal": list(GOAL),
                         "faults": {"com_offset_x": 1e-3}})  # fmt: skip
    result = run_pipeline(sc)
    assert result.tracked and not result.passed
    opened = result.open_loop[1]
    assert opened.fidelity_model == "gravity model, offset (0.001, 0, 0) m" and opened.drift_only
    assert result.checks.gates.correction_max > result.checks.gates.correction_gate
    assert not any("fidelity" in r for r in result.checks.reasons), result.checks.reasons
