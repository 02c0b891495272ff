"""Faults as data: each default is a no-op, each fault changes the plant as documented, and a run
with noise is reproducible from its seed."""

from __future__ import annotations

import math
from dataclasses import replace

import mujoco
import numpy as np
import pytest

from sphere_rotors.batch.rows import input_columns
from sphere_rotors.batch.spec import parse_spec
from sphere_rotors.io.scenario_files import ScenarioError, parse_scenario
from sphere_rotors.planning.feedback import FeedbackOptions
from sphere_rotors.planning.params import ParameterError
from sphere_rotors.planning.plan import Plan
from sphere_rotors.planning.planner import plan_motion
from sphere_rotors.planning.planner_options import PlannerOptions
from sphere_rotors.planning.schema import options_of
from sphere_rotors.planning.timing.time_plan import time_plan
from sphere_rotors.simulation.faults import PLANT_FIELDS, Faults
from sphere_rotors.simulation.measures import measured_friction_demand
from sphere_rotors.simulation.pipeline import robot_for
from sphere_rotors.simulation.plant import PlantRun, plant_for
from sphere_rotors.simulation.playback import play_plan
from sphere_rotors.simulation.tracking import play_open_loop, track_plan

START = (0.0, 0.0, 0.3, 0.2, 0.1)
GOAL = (0.0, 0.0, 0.0, 0.0, 0.0)


def scenario(**faults):
    return parse_scenario({"name": "f", "start": list(START), "goal": list(GOAL),
                           "robot": {"k": 4.0}, "faults": faults})  # fmt: skip


@pytest.fixture(scope="module")
def nominal():
    return robot_for(scenario())


@pytest.fixture(scope="module")
def plan(nominal):
    res = plan_motion(START, GOAL, nominal.planner_params, PlannerOptions())
    assert res.converged
    return res.plan


def test_the_default_is_no_fault_and_builds_no_variant(nominal):
    f = Faults()
    assert f.nominal and not f.plant_changed and not f.runtime and not f.estimation
    assert plant_for(scenario(), nominal) is nominal
    # A weak-pair setting without a weak pair, or a weak pair at full strength, is no fault.
    assert not Faults(weak_force=0.5).plant_changed
    assert not Faults(weak_pair="x").plant_changed


@pytest.mark.slow
def test_open_loop_with_default_faults_equals_the_rollout(nominal, plan):
    """The stepped playback with no fault is the rollout playback, bit for bit."""
    pb = play_plan(plan, nominal)
    run = PlantRun(nominal, Faults(), 0, START, GOAL)
    stepped = play_open_loop(plan, nominal, run)
    assert len(stepped.trace) == len(pb.trace)
    assert np.array_equal(stepped.trace.state, pb.trace.state)
    assert np.array_equal(stepped.qvel, pb.qvel)
    assert stepped.time_plan is not None and stepped.status is pb.status


@pytest.mark.parametrize(
    ("key", "value", "check"),
    [
        ("plant_k_scale", 1.3, lambda p, n: (p.k / n.k, p.c / n.c, p.R / n.R, p.M / n.M)),
        ("plant_c_scale", 0.8, lambda p, n: (p.c / n.c, p.k / n.k, p.R / n.R, p.M / n.M)),
        ("plant_R_scale", 1.2, lambda p, n: (p.R / n.R, p.k / n.k, p.c / n.c, p.M / n.M)),
        ("plant_mass_scale", 1.5, lambda p, n: (p.M / n.M, p.k / n.k, p.c / n.c, p.R / n.R)),
    ],
)
def test_a_parameter_fault_scales_that_parameter_only(nominal, key, value, check):
    plant = plant_for(scenario(**{key: value}), nominal)
    assert plant is not nominal
    changed, *kept = check(plant.physical, nominal.physical)
    assert changed == pytest.approx(value, rel=1e-6)
    assert kept == pytest.approx([1.0] * 3, rel=1e-6)
    # The actuators stay the nominal ones (same hardware, another mass distribution).
    m, n = plant.model, nominal.model
    for a in nominal.actuator_ids:
        assert np.array_equal(m.actuator_gainprm[a], n.actuator_gainprm[a])
        assert np.array_equal(m.actuator_biasprm[a], n.actuator_biasprm[a])
        assert np.array_equal(m.actuator_forcerange[a], n.actuator_forcerange[a])
        assert np.array_equal(m.actuator_ctrlrange[a], n.actuator_ctrlrange[a])


def test_centre_of_mass_offset(nominal):
    plant = plant_for(scenario(com_offset_x=0.05, com_offset_z=-0.02), nominal)
    assert plant.physical.com_offset == pytest.approx(math.hypot(0.05, 0.02) * nominal.R, rel=1e-3)
    assert not plant.physical.physically_possible or plant.physical.com_offset > 0


def test_weak_pair_and_servo_bandwidth(nominal):
    plant = plant_for(scenario(weak_pair="y", weak_force=0.4, weak_speed=0.5,
                               servo_bandwidth=0.5), nominal)  # fmt: skip
    m, n = plant.model, nominal.model
    ax, ay = nominal.actuator_ids
    assert m.actuator_forcerange[ay] == pytest.approx(0.4 * n.actuator_forcerange[ay])
    assert m.actuator_ctrlrange[ay] == pytest.approx(0.5 * n.actuator_ctrlrange[ay])
    assert np.array_equal(m.actuator_forcerange[ax], n.actuator_forcerange[ax])
    # intvelocity: kp = Jr ω², kv = 2 ζ ω Jr.
    assert m.actuator_gainprm[ax][0] == pytest.approx(0.25 * n.actuator_gainprm[ax][0])
    assert m.actuator_biasprm[ax][2] == pytest.approx(0.5 * n.actuator_biasprm[ax][2])


def test_command_noise_and_lag(nominal):
    f = Faults(command_noise=2.0, actuator_lag=0.05)
    run = PlantRun(nominal, f, 7, START, GOAL)
    # The lag: about 1 − exp(−t/τ) of the step after t (noise aside), over 4 τ.
    tau_steps = 0.05 / nominal.dt
    steps = round(4 * tau_steps)
    out = np.array([run.command(np.array([10.0, 0.0])) for _ in range(steps)])
    assert out[int(tau_steps), 0] == pytest.approx(10 * (1 - math.exp(-1)), abs=1.0)
    assert out[-1, 0] == pytest.approx(10.0, abs=1.0)
    noise_free = PlantRun(nominal, Faults(actuator_lag=0.05), 7, START, GOAL)
    clean = np.array([noise_free.command(np.array([10.0, 0.0])) for _ in range(steps)])
    assert 0 < np.abs(out - clean).max() < 2.0  # filtered noise, smaller than its std
    again = PlantRun(nominal, f, 7, START, GOAL)
    assert np.array_equal(out, [again.command(np.array([10.0, 0.0])) for _ in range(steps)])


def test_a_push_changes_the_shell_velocity_by_the_impulse(nominal):
    """An impulse J at the centre of a resting sphere that rolls without slipping: the centre
    speed becomes J / (M + Jzz/R²) (the floor's friction makes it roll), along the bearing."""
    f = Faults(push_impulse=0.6, push_time=0.05, push_bearing=math.pi / 2, push_duration=0.01)
    run = PlantRun(nominal, f, 0, START, GOAL)
    run.reset(START)
    v = nominal.free_dof
    for _ in range(200):
        run.disturb()
        mujoco.mj_step(run.model, run.data)
    p = nominal.physical
    expected = 0.6 / (p.M + p.Jzz / p.R**2)
    vel = run.data.qvel[v : v + 2]
    assert vel[1] == pytest.approx(expected, rel=0.05)
    assert abs(vel[0]) < 1e-3 * expected


def test_the_friction_demand_leaves_out_a_push(nominal):
    """A push P at the centre of a resting sphere that rolls without slipping: the floor
    supplies f = P (Jzz/R²) / (M + Jzz/R²) against it, not the whole M a."""
    impulse, duration = 0.6, 0.02
    f = Faults(push_impulse=impulse, push_time=0.05, push_bearing=math.pi / 2,
               push_duration=duration)  # fmt: skip
    run = PlantRun(nominal, f, 0, START, GOAL)
    run.reset(START)
    rest = Plan(nominal.planner_params, START, ())
    pb = track_plan(rest, nominal, run, FeedbackOptions(), feedback=False, tail_time=0.2).playback
    assert pb.push_force.shape == (len(pb.trace) - 1, 2)
    t, ratio = measured_friction_demand(pb, nominal)
    on = (t > 0.05 + 0.005) & (t < 0.05 + duration - 0.005)  # away from the push's edges
    p = nominal.physical
    push = impulse / duration
    assert np.allclose(pb.push_force[on], [0.0, push], atol=1e-9 * push)
    rolling = p.Jzz / p.R**2
    floor = push * rolling / (p.M + rolling) / (p.M * nominal.gravity)
    whole = push / (p.M + rolling) / nominal.gravity  # M a / M g: the push counted as friction
    assert np.median(ratio[on]) == pytest.approx(floor, rel=0.05)
    assert floor < 0.8 * whole  # the two differ: the test tells them apart
    assert ratio[t > 0.1].max() < 0.05 * floor  # after the push: rolling freely


def test_the_friction_patch(nominal):
    f = Faults(patch_friction=0.2, patch_radius=0.05, patch_at=0.0)
    run = PlantRun(nominal, f, 0, START, GOAL)
    run.reset(START)
    run.disturb()
    assert run.model.geom_friction[nominal.shell_geom, 0] == pytest.approx(0.2)
    run.data.qpos[nominal.free_qpos] += 0.1  # off the patch
    run.disturb()
    assert run.model.geom_friction[nominal.shell_geom, 0] == pytest.approx(nominal.mu)
    assert nominal.model.geom_friction[nominal.shell_geom, 0] == pytest.approx(nominal.mu)


def test_the_estimate_noise_and_delay(nominal):
    f = Faults(angle_noise=0.01, position_noise=0.02, estimate_delay=0.01)
    run = PlantRun(nominal, f, 3, START, GOAL)
    run.reset(START)
    a = nominal.free_qpos
    x0 = float(run.data.qpos[a])
    for i in range(10):  # move the shell by hand: the estimate lags by 10 steps
        run.data.qpos[a] = x0 + 0.1 * (i + 1)
        run.observe()
    est = [run.estimate() for _ in range(2000)]
    xs = np.array([e[1] for e in est])
    assert xs.mean() == pytest.approx(x0, abs=3 * 0.02 / math.sqrt(2000))
    assert xs.std() == pytest.approx(0.02, rel=0.1)
    q_true = run.data.qpos[a + 3 : a + 7]
    angles = [2 * math.acos(min(1.0, abs(float(np.dot(e[0], q_true))))) for e in est]
    # |rotation vector| of three N(0, σ²) components: mean σ √(8/π).
    assert np.mean(angles) == pytest.approx(0.01 * math.sqrt(8 / math.pi), rel=0.1)


@pytest.mark.slow
def test_noisy_runs_are_reproducible(nominal, plan):
    sc = scenario(command_noise=1.0, seed=11)
    plant = plant_for(sc, nominal)
    runs = [play_open_loop(plan, nominal, PlantRun(plant, sc.faults, s, START, GOAL))
            for s in (11, 11, 12)]  # fmt: skip
    assert np.array_equal(runs[0].trace.state, runs[1].trace.state)
    assert not np.array_equal(runs[0].trace.state, runs[2].trace.state)
    # Without a seed, the scenario's name seeds the generator: reproducible too.
    assert Faults().noise_seed("a") == Faults().noise_seed("a") != Faults().noise_seed("b")


@pytest.mark.slow
def test_a_plant_fault_moves_the_open_loop_off_its_plan(nominal, plan):
    sc = scenario(plant_k_scale=1.3)
    plant = plant_for(sc, nominal)
    pb = play_open_loop(plan, nominal, PlantRun(plant, sc.faults, 0, START, GOAL))
    clean = play_plan(time_plan(plan, nominal.time_limits()).plan, nominal, time_scale=1.0)
    err = np.abs(pb.trace.state[-1] - clean.trace.state[-1]).max()
    assert err > 1e-2


def test_the_faults_table_in_scenarios_and_campaign_specs():
    sc = scenario(command_noise=0.5, weak_pair="x", weak_force=0.5)
    assert sc.faults.command_noise == 0.5 and sc.faults.plant_changed
    with pytest.raises(ScenarioError, match=r"\[faults\].*unknown key"):
        scenario(noise=1.0)
    with pytest.raises(ScenarioError, match=r"plant_k_scale: 9 is outside the supported range"):
        scenario(plant_k_scale=9.0)
    with pytest.raises(ScenarioError, match="weak_pair"):
        scenario(weak_pair="z")
    with pytest.raises(ParameterError, match="push_count must be an integer"):
        Faults(push_count=1.5)  # type: ignore[arg-type]
    spec = parse_spec({"name": "s", "seed": 1, "cases": 4, "goal": {"x": 0.3},
                       "faults": {"command_noise": {"uniform": [0.0, 2.0]}, "seed": 5}})  # fmt: skip
    case = spec.case(2)
    assert 0.0 <= case["faults"]["command_noise"] <= 2.0 and case["faults"]["seed"] == 5
    cols = input_columns({"case_id": 2, "scenario": case})
    assert cols["fault_command_noise"] == case["faults"]["command_noise"]
    assert cols["fault_plant_k_scale"] == 1.0  # the default, when not drawn
    assert parse_scenario(case).faults.command_noise == case["faults"]["command_noise"]


def test_every_fault_is_declared_with_its_help_and_a_finite_range():
    """One declaration per field (planning.schema.option): the docs' table, the flags and the
    campaign columns are read from it; every numeric fault has a closed supported range."""
    opts = {o.attr: o for o in options_of(Faults)}
    assert set(PLANT_FIELDS) <= set(opts)
    for o in opts.values():
        assert o.help, o.name
        if o.kind in ("float", "int"):
            lo, hi = o.bounds
            assert math.isfinite(lo) and math.isfinite(hi) and o.ge is not None, o.name
    assert replace(Faults(), command_noise=1.0).runtime
