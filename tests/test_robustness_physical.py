"""The physically sourced campaign (issue 34, item 4): the spec draws every fault within the
issue's ranges, and the two supports it needed: a rotor speed scale on both pairs
(``[faults] speed_scale_x/_y``) and a mixture distribution in a campaign spec."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from sphere_rotors.__main__ import main
from sphere_rotors.batch.spec import CampaignError, load_spec, parse_spec
from sphere_rotors.io.scenario_files import ScenarioError, parse_scenario
from sphere_rotors.planning.planner_options import PlannerOptions
from sphere_rotors.simulation.faults import Faults
from sphere_rotors.simulation.pipeline import robot_for
from sphere_rotors.simulation.plant import PlantRun

DEG = math.pi / 180
#: Issue 34's ranges (its "A physically sourced campaign"), in the project's units.
RANGES = {
    "attitude_noise": (0.5 * DEG, 2.5 * DEG),
    "gyro_noise": (0.0, 0.05 * DEG),
    "gyro_bias": (0.0, 0.5 * DEG),
    "xy_noise": (0.2e-3, 1e-3),
    "attitude_delay": (0.0, 0.02),
    "xy_delay": (0.0, 0.02),
    "speed_scale_x": (0.95, 1.05),
    "speed_scale_y": (0.95, 1.05),
    "actuator_lag": (0.01, 0.03),
    "plant_k_scale": (0.85, 1.15),
    "plant_c_scale": (0.9, 1.1),
}


@pytest.fixture(scope="module")
def physical():
    spec = load_spec("robustness_physical")
    return spec, [parse_scenario(spec.case(i)) for i in range(spec.cases)]


@pytest.fixture(scope="module")
def nominal():
    return robot_for(parse_scenario({"start": [0] * 5, "goal": [0] * 5}))


def test_the_physical_campaign_draws_every_fault_within_the_issues_ranges(physical, nominal):
    spec, cases = physical
    assert spec.cases >= 200
    p = nominal.physical
    # One push of up to 0.3 m/s of the centre's speed: J = Δv (M + Jzz/R²) on a rolling sphere
    # (tests/test_faults.py checks that relation in MuJoCo).
    push_max = 0.3 * (p.M + p.Jzz / p.R**2)
    seen: dict[str, list[float]] = {k: [] for k in RANGES}
    distances, pushes = [], []
    for sc in cases:
        f = sc.faults
        assert sc.simulation.closed_loop and sc.planner == PlannerOptions()
        assert f.filtered and f.seed is None  # the filter; each case its own noise
        assert sc.feedback.hold_time >= 2.0
        for name in RANGES:
            seen[name].append(getattr(f, name))
        # CoM offset ≤ 0.5 % of R, unknown to the planner (a plant fault, [robot] balanced).
        assert math.hypot(f.com_offset_x, f.com_offset_y, f.com_offset_z) <= 0.005
        assert not any(sc.robot.com_offset)
        assert 0.4 <= sc.robot.mu <= 1.0
        assert 0.0 <= f.push_impulse <= push_max and f.push_count == 1
        d = math.hypot(sc.goal[3] - sc.start[3], sc.goal[4] - sc.start[4])
        assert 0.5 <= d <= 30.0
        assert -math.pi <= sc.start[2] - sc.goal[2] <= math.pi
        distances.append(d)
        pushes.append(f.push_impulse)
    for name, (lo, hi) in RANGES.items():
        v = np.array(seen[name])
        assert v.min() >= lo - 1e-15 and v.max() <= hi + 1e-15, name
        assert v.max() - v.min() > 0.5 * (hi - lo), name  # drawn over the range, not a point
    # A tenth of the motions 10-30 m: within 4 binomial standard deviations of n/10.
    n, far = len(distances), sum(d > 10 for d in distances)
    assert abs(far - n / 10) <= 4 * math.sqrt(n * 0.1 * 0.9), far
    assert max(pushes) > 0.8 * push_max


@pytest.mark.parametrize(
    ("name", "other"),
    [("robustness_physical_com", "com_offset_x"), ("robustness_physical_lag", "actuator_lag")],
)
def test_the_fall_off_grids_cross_attitude_noise_with_com_offset_and_with_lag(name, other):
    spec = load_spec(name)
    grid = {k: v for _, k, v in spec.grid}
    assert set(grid) == {"attitude_noise", other}
    lo, hi = RANGES["attitude_noise"]
    assert min(grid["attitude_noise"]) == pytest.approx(lo)
    assert max(grid["attitude_noise"]) == pytest.approx(hi)
    assert spec.cases % spec.grid_size == 0 and spec.cases // spec.grid_size >= 3
    cells = set()
    for i in range(spec.cases):
        sc = parse_scenario(spec.case(i))
        assert sc.simulation.closed_loop and sc.faults.filtered
        assert sc.planner == PlannerOptions()
        # Nothing else is faulted: the grid's two faults alone, on the filter's default sensors.
        changed = set(sc.faults.changed()) - {"estimator", "attitude_noise", other}
        assert not changed, changed
        cells.add((sc.faults.attitude_noise, getattr(sc.faults, other)))
    assert len(cells) == spec.grid_size


def test_a_speed_scale_makes_that_pair_spin_faster_or_slower(nominal):
    """The servo receives the command × the scale: a steady command of 10 rad/s gives the x
    rotor 10.5 rad/s and the y rotor 9.5 rad/s once the servo has settled."""
    f = Faults(speed_scale_x=1.05, speed_scale_y=0.95)
    assert f.runtime and not f.plant_changed and not Faults().runtime
    start = (0.0, 0.0, 0.0, 0.0, 0.0)
    run = PlantRun(nominal, f, 0, start, start)
    run.reset(start)
    ids = nominal.actuator_ids
    for _ in range(2000):  # 1 s
        run.data.ctrl[ids[0]], run.data.ctrl[ids[1]] = run.command(np.array([10.0, 10.0]))
        mujoco.mj_step(run.model, run.data)
    rel = run.data.qvel[nominal.rotor_dof].mean(axis=1)  # hinge speeds, relative to the shell
    assert rel == pytest.approx([10.5, 9.5], rel=2e-3)


@pytest.mark.parametrize("value", ["0.2", "-1", "inf", "nan"])
def test_a_bad_speed_scale_is_exit_2_naming_the_field(tmp_path, capsys, value):
    f = tmp_path / "bad.toml"
    f.write_text(f"start = [0, 0, 0, 0, 0]\ngoal = [0, 0, 0, 0.2, 0]\n[faults]\n"
                 f"speed_scale_y = {value}\n")  # fmt: skip
    out = tmp_path / "out"
    code = main(["play", str(f), "--no-video", "--out", str(out)])
    _, err = capsys.readouterr()
    assert code == 2 and "speed_scale_y" in err and "Traceback" not in err, err
    assert not out.exists()
    with pytest.raises(ScenarioError, match="speed_scale_y"):
        parse_scenario({"start": [0] * 5, "goal": [0] * 5,
                        "faults": {"speed_scale_y": float(value)}})  # fmt: skip


def _mixture_spec(mixture, cases: int = 2000) -> dict:
    return {"name": "m", "seed": 3, "cases": cases, "goal": {"distance": {"mixture": mixture}}}


def test_a_mixture_draws_each_part_with_its_weight():
    spec = parse_spec(
        _mixture_spec([[0.9, {"uniform": [0.5, 10.0]}], [0.1, {"uniform": [10.0, 30.0]}]])
    )
    d = np.array([math.hypot(*spec.case(i)["goal"][3:5]) for i in range(spec.cases)])
    assert d.min() >= 0.5 and d.max() <= 30.0
    far = int((d > 10).sum())
    n = spec.cases
    assert abs(far - 0.1 * n) <= 4 * math.sqrt(n * 0.09), far
    # Within each part the draw is that part's uniform: its mean is the interval's centre.
    assert d[d > 10].mean() == pytest.approx(20.0, abs=4 * 20 / math.sqrt(12 * far))
    # A constant and a choice are parts too; the same seed gives the same cases.
    spec = parse_spec(_mixture_spec([[0.5, 1.0], [0.5, {"choice": [2.0, 3.0]}]], 200))
    seen = {round(math.hypot(*spec.case(i)["goal"][3:5]), 9) for i in range(spec.cases)}
    assert seen == {1.0, 2.0, 3.0}
    again = parse_spec(_mixture_spec([[0.5, 1.0], [0.5, {"choice": [2.0, 3.0]}]], 200))
    assert [again.case(i) for i in range(5)] == [spec.case(i) for i in range(5)]


@pytest.mark.parametrize(("mixture", "match"), [
    ([[0.5, {"uniform": [0.5, 10.0]}], [0.4, 20.0]], "sum to 0.9"),
    ([[0.0, 1.0], [1.0, 2.0]], r"mixture\[0\]: the weight"),
    ([[1.5, 1.0]], r"mixture\[0\]: the weight"),
    ([[1.0, {"grid": [1.0, 2.0]}]], "cannot be a grid"),
    ([[1.0, {"mixture": [[1.0, 1.0]]}]], "cannot be a mixture"),
    ([[1.0]], r"mixture\[0\]: expected \[weight, distribution\]"),
    ([[1.0, {"uniform": [1.0, "1e999"]}]], r"\[goal\] distance"),
    ([[1.0, {"uniform": [-1.0, 1.0]}]], "outside the supported range"),
    ([], "non-empty list"),
])  # fmt: skip
def test_a_bad_mixture_is_refused_naming_the_entry(mixture, match):
    with pytest.raises(CampaignError, match=match):
        parse_spec(_mixture_spec(mixture))
    with pytest.raises(CampaignError, match=r"\[goal\] distance"):
        parse_spec(_mixture_spec(mixture))


def test_a_bad_mixture_is_exit_2_from_the_campaign_command(tmp_path, capsys):
    spec = tmp_path / "bad.toml"
    spec.write_text('name = "bad"\nseed = 1\ncases = 2\n[goal]\n'
                    "distance = { mixture = [[0.5, 1.0], [0.2, 2.0]] }\n")  # fmt: skip
    out = tmp_path / "out"
    code = main(["campaign", str(spec), "--out", str(out), "--workers", "1"])
    _, err = capsys.readouterr()
    assert code == 2 and "distance" in err and "sum to 0.7" in err, err
    assert not out.exists()


def _summary_script():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "scripts" / "physical_summary.py"
    spec = importlib.util.spec_from_file_location("physical_summary", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_summary_names_the_gates_of_a_cause_and_the_time_ratio_leaves_out_the_hold():
    s = _summary_script()
    cause = ("closed loop max_iterations: plan budget exhausted (300 plans); error to the goal "
             "in ϑ 0.327 > tolerance 0.001; error to the goal in ϕ 0.695 > tolerance 0.001; "
             "error to plan in ψ 0.399 > run tolerance 0.25 during the run (first at t = 14.7 s)"
             "; friction demand measured in MuJoCo 0.728 > 0.9 μ = 0.696 (at t = 67.9 s)")  # fmt: skip
    assert s.gates(cause) == ["plan budget (max_replans)", "goal", "tracking", "friction"]
    assert s.gates("something new: x") == ["something new"]
    assert s.gates(None) == []
    row = {"closed_loop_duration": 12.0, "closed_loop_hold_time": 2.0, "plan_duration": 4.0,
           "time_scale": 1.0}  # fmt: skip
    assert s.ratio(row) == pytest.approx(2.5)
    rows = [{"passed": p, "fault_attitude_noise": a, "fault_actuator_lag": lag,
             "fault_com_offset_x": 0.0, "name": f"robustness_physical_lag_{i:05d}"}
            for i, (a, lag, p) in enumerate(
            [(0.01, 0.0, True), (0.01, 0.0, False), (0.02, 0.0, False), (0.01, 0.03, True)])]  # fmt: skip
    table = s.grid(rows)
    assert table[0].startswith("| attitude noise \\ lag [ms] | 0 | 30 |")
    assert table[2] == "| 0.57° | 1/2 | 1/1 |" and table[3] == "| 1.15° | 0/1 | – |"
