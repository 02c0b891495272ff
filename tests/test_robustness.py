"""The shipped robustness campaign (issue 17) and the campaign report's faults section: the open
loop beside the closed loop, both against every fault whose level varies."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest

from sphere_rotors.batch.report import report_markdown, summary, wilson_interval, write_report
from sphere_rotors.batch.rows import arrow_schema, finish_row
from sphere_rotors.batch.spec import load_spec
from sphere_rotors.io.scenario_files import parse_scenario
from sphere_rotors.planning.planner_options import PlannerOptions
from sphere_rotors.simulation.faults import Faults

#: The faults the issue asks a robustness study to draw (state-estimate noise and delay, command
#: noise, lag, a weak pair, parameter errors, friction patches, pushes).
DRAWN = ("plant_k_scale", "plant_c_scale", "plant_mass_scale", "com_offset_x", "com_offset_y",
         "weak_pair", "weak_force", "servo_bandwidth", "command_noise", "actuator_lag",
         "push_impulse", "patch_friction", "angle_noise", "position_noise", "estimate_delay",
         "rate_noise")  # fmt: skip


def test_the_shipped_robustness_campaign_draws_every_fault_with_default_planner_options():
    spec = load_spec("robustness")
    assert spec.cases >= 200
    levels: dict[str, set] = {name: set() for name in DRAWN}
    for i in range(spec.cases):
        sc = parse_scenario(spec.case(i))
        assert sc.simulation.closed_loop and sc.planner == PlannerOptions()
        assert not sc.faults.nominal
        for name in DRAWN:
            levels[name].add(getattr(sc.faults, name))
    for name, seen in levels.items():  # every fault varies over the cases
        assert len(seen) > 1, name
    assert levels["weak_pair"] == {"", "x", "y"}
    # The drawn levels stay within the documented nominal ones (the spec's header).
    assert max(levels["command_noise"]) <= 0.1 and max(levels["push_impulse"]) <= 0.5
    assert min(levels["plant_k_scale"]) >= 0.85 and max(levels["plant_k_scale"]) <= 1.15


def test_the_boundary_campaign_crosses_noise_and_push_beyond_the_nominal_levels():
    spec, nominal = load_spec("robustness_boundary"), load_spec("robustness")
    grid = {k: v for _, k, v in spec.grid}
    assert grid == {"command_noise": (0.1, 0.25, 0.5), "push_impulse": (0.5, 1.0, 2.0)}
    assert spec.cases == 4 * spec.grid_size
    # Every other entry is the robustness campaign's.
    others = {(s, k): d for s, k, d in spec.entries if k not in grid}
    assert others == {(s, k): d for s, k, d in nominal.entries if k not in grid}
    for i in range(spec.cases):
        sc = parse_scenario(spec.case(i))
        assert sc.simulation.closed_loop and sc.planner == PlannerOptions()


def _table(noise: np.ndarray, closed_ok: np.ndarray, open_ok: np.ndarray) -> pa.Table:
    rows = []
    for i, (x, c, o) in enumerate(zip(noise, closed_ok, open_ok, strict=True)):
        rows.append(finish_row({
            "case_id": i, "name": f"r{i}", "status": "passed" if c else "failed",
            "passed": bool(c), "closed_loop_status": "converged" if c else "max_iterations",
            "closed_loop_passed": bool(c), "open_loop_reached": bool(o),
            "fault_command_noise": float(x), "fault_push_impulse": 0.25,
            "fault_weak_pair": "x", "plan_converged": True,
        }))  # fmt: skip
    return pa.Table.from_pylist(rows, schema=arrow_schema())


@pytest.mark.slow
def test_the_report_sets_the_open_loop_beside_the_closed_loop_per_fault_level(tmp_path):
    """Made-up rows whose closed loop fails only at large noise and whose open loop fails
    everywhere but at small noise: the binned rates and intervals are those counts."""
    noise = np.repeat([0.1, 0.2, 0.3, 0.4], 10)
    closed = noise < 0.35
    opened = noise < 0.15
    s = summary(_table(noise, closed, opened))
    assert s["success_rate"] == pytest.approx(0.75)
    assert s["open_loop_rate"] == pytest.approx(0.25)
    assert s["open_loop_ci95"] == pytest.approx(list(wilson_interval(10, 40)))
    by = s["success_by_fault"]
    assert set(by) == {"command_noise"}  # a constant level or a text fault is not binned
    assert [b["rate"] for b in by["command_noise"]["closed"]] == [1.0, 1.0, 1.0, 0.0]
    assert [b["rate"] for b in by["command_noise"]["open"]] == [1.0, 0.0, 0.0, 0.0]
    assert by["command_noise"]["closed"][3]["ci_hi"] == pytest.approx(wilson_interval(0, 10)[1])
    md = report_markdown(_table(noise, closed, opened))
    assert "## Closed loop beside open loop" in md and "success_vs_fault_command_noise" in md
    path = write_report(_table(noise, closed, opened), tmp_path / "report", recording=False)
    assert (path.parent / "success_vs_fault_command_noise.png").stat().st_size > 1000


def test_an_open_loop_campaign_has_no_faults_section():
    noise = np.array([0.1, 0.2])
    table = _table(noise, np.array([True, True]), np.array([True, False]))
    table = table.set_column(table.schema.get_field_index("closed_loop_status"),
                             "closed_loop_status", pa.array([None, None], pa.string()))  # fmt: skip
    assert "open_loop_rate" not in summary(table)
    assert Faults().nominal
