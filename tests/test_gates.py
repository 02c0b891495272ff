"""The gates of a run can fail: one mutation per gate, and the measured friction demand is the
contact force MuJoCo computes."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from sphere_rotors.planning.params import ParameterError
from sphere_rotors.planning.planner import PlannerOptions, plan_motion
from sphere_rotors.planning.timing import TimingOptions
from sphere_rotors.simulation.checks import check_run, gate_run
from sphere_rotors.simulation.commands import PlanGrid, servo_preload, shape_commands, with_setpoint
from sphere_rotors.simulation.measures import (
    contact_friction_ratio,
    measured_friction_demand,
    realisability_series,
)
from sphere_rotors.simulation.mjcf import compile_model, robot_spec
from sphere_rotors.simulation.playback import initial_physics_state, play_plan, simulate
from sphere_rotors.simulation.robot import SimRobot, build_robot
from sphere_rotors.simulation.settings import GateOptions

#: The default bars of the checks and gates.
BARS = GateOptions()

START = (0.0, 0.0, 0.3, 0.1, 0.1)
GOAL = (0.0, 0.0, 0.0, 0.0, 0.0)
K = 5.0
#: A slippery floor (μ = 0.2) with the rotor torque limit of μ = 1, so the rotors can ask for
#: more than the contact can give.
SLICK_MU = 0.2


@pytest.fixture(scope="module")
def model():
    """The simulated robot."""
    return build_robot(k=K)


@pytest.fixture(scope="module")
def slick(model):
    spec = robot_spec(k=K, mu=SLICK_MU)
    for act in spec.actuators:
        act.forcerange = model.model.actuator_forcerange[0].copy()
    return SimRobot.from_model(compile_model(spec))


@pytest.fixture(scope="module")
def plan(model):
    p = model.params
    res = plan_motion(START, GOAL, p, PlannerOptions(eta=0.9, dT=1.0, tol=1e-2, timing="quintic"))
    assert res.converged
    return res.plan


@pytest.fixture(scope="module")
def honest_slick_run(plan, slick):
    return play_plan(plan, slick)  # time-optimal within 0.5 μ


@pytest.fixture(scope="module")
def greedy_slick_run(plan, slick):
    return play_plan(plan, slick, timing=TimingOptions(friction_margin=3.0))  # 3 μ


@pytest.mark.slow
def test_honest_run_passes_every_gate(honest_slick_run, slick):
    rep = check_run(honest_slick_run, slick)
    assert rep.passed, rep.reasons
    assert rep.gates.passed
    assert rep.gates.friction_demand_max <= BARS.friction_gate * SLICK_MU
    assert rep.gates.slip_max <= BARS.slip_tolerance
    assert max(rep.gates.max_error) <= BARS.run_tolerance


@pytest.mark.slow
def test_run_tolerance_gate_fails_mid_run_where_the_final_error_passes(plan, model):
    """Without the servo feed-forward MuJoCo lags the plan mid-run and catches up at rest: the
    final error passes, the whole-run gate does not."""
    pb = play_plan(plan, model, time_scale=2.5, feedforward=False)
    rep = check_run(pb, model)
    assert max(rep.final_error) <= rep.tolerance
    assert max(rep.gates.max_error) > BARS.run_tolerance
    assert not rep.passed
    assert any("during the run" in r for r in rep.reasons), rep.reasons
    # With a run tolerance above the lag the same run passes.
    loose = check_run(pb, model, GateOptions(run_tolerance=10 * max(rep.gates.max_error)))
    assert loose.passed, loose.reasons


def test_slip_gate_fails_when_the_motion_needs_more_than_the_friction(greedy_slick_run, slick):
    gates = gate_run(greedy_slick_run, slick)
    assert gates.slip_max > 100 * BARS.slip_tolerance
    assert any(r.startswith("slip") for r in gates.reasons), gates.reasons


def test_friction_gate_fails_when_demand_exceeds_mu(greedy_slick_run, slick):
    gates = gate_run(greedy_slick_run, slick)
    assert not gates.friction_demand_max <= BARS.friction_gate * SLICK_MU
    assert any("friction demand" in r for r in gates.reasons), gates.reasons


def test_the_gates_read_the_same_measures_without_the_full_series(greedy_slick_run, slick):
    """gate_run without a series measures only the error to plan and the slip (the momentum and
    the residual are the checks'); on a run that fails its slip and friction gates the report is
    the one from the full series, times and reasons included."""
    light = gate_run(greedy_slick_run, slick)
    full = gate_run(greedy_slick_run, slick, series=realisability_series(greedy_slick_run, slick))
    assert not light.passed and any(r.startswith("slip") for r in light.reasons)
    assert light == full


def test_friction_gate_alone_can_fail(honest_slick_run, slick):
    """A gate below the run's measured demand fails it and nothing else."""
    fd = gate_run(honest_slick_run, slick).friction_demand_max
    gates = gate_run(honest_slick_run, slick, GateOptions(friction_gate=0.5 * fd / SLICK_MU))
    assert len(gates.reasons) == 1 and "friction demand" in gates.reasons[0]


def test_measured_demand_is_the_contact_force_of_mujoco(plan, model):
    """|F_h| / F_n from the velocity change of the shell (contact + gravity) against
    mj_contactForce on the shell-floor contact at the same states (full physics states
    reproduced from the playback's own commands)."""
    pb = play_plan(plan, model)
    tp = pb.time_plan.plan
    dt = pb.dt
    grid = PlanGrid.of(tp, dt, 1.0)
    cmd = grid.commands()
    rates = grid.shell_rates(model)
    ctrl = shape_commands(model, cmd, rates, preload=True)  # as play_plan shapes them
    state0, warm = initial_physics_state(model, tp.start)
    state0 = with_setpoint(model, state0, servo_preload(model, cmd, rates))
    states, _, _ = simulate(model, state0, ctrl, initial_warmstart=warm)
    assert np.array_equal(states[:, 1 : 1 + model.model.nq], pb.qpos)
    _, ratio = measured_friction_demand(pb, model)
    data = mujoco.MjData(model.model)
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    # Moving, and away from the jumps of the path acceleration (where the force at a step's
    # start differs from the step's mean).
    smooth = np.zeros_like(ratio, bool)
    smooth[1:-1] = np.abs(ratio[2:] - ratio[:-2]) < 0.005
    idx = np.flatnonzero((ratio > 0.2) & smooth)
    assert idx.size > 100
    picks = idx[np.linspace(0, idx.size - 1, 25).round().astype(int)]
    for i in picks:
        mujoco.mj_setState(model.model, data, states[i], full)
        data.ctrl[:] = 0.0
        data.ctrl[list(model.actuator_ids)] = ctrl[i]
        mujoco.mj_forward(model.model, data)
        # The step's mean force vs the force at its start: equal to the step's change.
        assert abs(contact_friction_ratio(model, data) - ratio[i]) < 0.02 * ratio[i]


def test_gate_bounds_are_checked():
    with pytest.raises(ParameterError, match="run_tolerance"):
        GateOptions(run_tolerance=0.0)


def test_simulation_keys_have_the_documented_defaults_and_reject_bad_values():
    from sphere_rotors.io.scenario_files import ScenarioError, SimulationSettings, parse_scenario
    from sphere_rotors.planning import timing as time_planning

    s = SimulationSettings()
    assert GateOptions.of(s) == BARS  # the default settings' bars are the gates' defaults
    assert time_planning.TimingOptions.of(s) == time_planning.TimingOptions()
    base = {"start": [0, 0, 0.5, 0.3, 0.2], "goal": [0, 0, 0, 0, 0]}
    uni = parse_scenario(base | {"simulation": {"time_law": "uniform", "friction_margin": 0.3}})
    assert time_planning.TimingOptions.of(uni.simulation).law == "uniform"
    for key, bad in (("time_law", "fast"), ("friction_gate", -1.0), ("slip_tolerance", 0.0),
                     ("force_margin", 0.0)):  # fmt: skip
        with pytest.raises(ScenarioError, match=key):
            parse_scenario(base | {"simulation": {key: bad}})


def test_validate_rows_lead_with_physical_possibility(tmp_path):
    """A k = 2.5 variant cannot be built (its shell's mass would lie outside the sphere): the row
    says so with the model's note, and the Markdown table leads with it."""
    from sphere_rotors.batch.validation import table, validate_scenario

    sc = tmp_path / "thin.toml"
    sc.write_text(
        'name = "thin"\nstart = [0, 0, 0.3, 0.1, 0.1]\ngoal = [0, 0, 0, 0, 0]\n[robot]\nk = 2.5\n'
        '[planner]\neta = 0.9\ntol = 1e-2\ntiming = "quintic"\n'
    )
    row = validate_scenario(str(sc))
    assert row["status"] == "passed", row.get("cause")
    assert row["physically_possible"] is False and "second moment" in row["note"]
    assert row["time_plan"]["law"] == "optimal"
    assert row["friction_demand_max"] <= BARS.friction_gate * row["mu"]
    head, _, line = table([row]).splitlines()
    names = [c.strip() for c in head.split("|")]
    # The scenario, then its planner, then the physical possibility: the verdict's context first.
    assert names[1:4] == ["scenario", "planner", "physically possible"], names
    assert line.split("|")[3].strip().startswith("no: ")
