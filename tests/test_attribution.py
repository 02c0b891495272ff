"""Which fault broke a failed case (issue 34): the fault groups beside ``[faults]``, the failed
gate named from the result's fields, and the counterfactual runs without one fault at a time
(simulation/attribution.py; ``play --attribute``, ``campaign --attribute``)."""

from __future__ import annotations

import json
import math

import pytest

from sphere_rotors.__main__ import main
from sphere_rotors.batch.campaign import run_case, spec_has_faults
from sphere_rotors.batch.report import report_markdown
from sphere_rotors.batch.rows import COLUMNS
from sphere_rotors.batch.spec import load_spec
from sphere_rotors.io.scenario_files import parse_scenario
from sphere_rotors.planning.schema import options_of
from sphere_rotors.planning.status import Status
from sphere_rotors.simulation.attribution import (
    GATES,
    NOMINAL,
    AttributionError,
    attribute,
    check_attributable,
    failed_gates,
    fault_groups,
)
from sphere_rotors.simulation.faults import FAULT_GROUPS, Faults
from sphere_rotors.simulation.pipeline import run_pipeline

#: A short closed loop (0.5 m, 0.3 rad of heading) on the raw estimate path, cut at 3 plans.
BASE = {"start": [0, 0, 0, 0, 0], "goal": [0.0, 0.0, 0.3, 0.4, 0.1],
        "simulation": {"closed_loop": True}, "feedback": {"max_replans": 3}}  # fmt: skip
#: The cause by construction: a 2.5 mm CoM offset the planner does not know (the physical grid's
#: 2.5 mm cells never converge), beside an orientation noise of 1e-4 rad (0.006°), far below
#: the 1e-3 goal tolerance. Without the offset the same loop passes in 3 plans.
COM_CASE = {**BASE, "name": "attr_com",
            "faults": {"com_offset_x": 0.0025, "angle_noise": 1e-4}}  # fmt: skip
#: A failure no fault causes: a friction gate of 1e-3 μ that any rolling exceeds.
GATE_CASE = {**BASE, "name": "attr_gate", "simulation": {"closed_loop": True,
                                                          "friction_gate": 1e-3},
             "faults": {"angle_noise": 1e-4}}  # fmt: skip
#: Options of [faults] that are no fault: the noise's seed and the rest before the loop.
NOT_FAULTS = {"seed", "sensor_settle"}


def test_every_fault_option_is_in_exactly_one_group():
    """A fault added to [faults] without a group would never be removed by an attribution."""
    fields = [f for g in FAULT_GROUPS if g.section == "faults" for f in g.fields]
    assert len(fields) == len(set(fields))
    assert set(fields) == {o.attr for o in options_of(Faults)} - NOT_FAULTS
    assert len({g.name for g in FAULT_GROUPS}) == len(FAULT_GROUPS)
    for g in FAULT_GROUPS:  # the other sections' fields exist
        sc = parse_scenario({"start": [0] * 5, "goal": [0] * 5})
        opts = getattr(sc, g.section)
        assert all(hasattr(opts, f) for f in g.fields), g.name
        assert not g.active(sc), g.name  # the defaults are no fault


def test_a_group_is_present_only_when_it_acts_and_its_removal_keeps_the_rest():
    sc = parse_scenario({**BASE, "name": "groups", "robot": {"friction": 0.5},
                         "faults": {"actuator_lag": 0.023, "push_time": 3.0,
                                    "com_offset_x": 0.0025, "seed": 7}})  # fmt: skip
    # A push time without an impulse pushes nothing; μ 0.5 is below the model's 1.
    assert [g.name for g in fault_groups(sc)] == ["com_offset", "lag", "friction"]
    lag = next(g for g in FAULT_GROUPS if g.name == "lag")
    clean = lag.removed(sc)
    assert clean.faults.actuator_lag == 0.0 and clean.faults.com_offset_x == 0.0025
    assert clean.name == sc.name and clean.faults.seed == 7 and clean.robot.mu == 0.5
    assert lag.level(sc, 1.0) == "actuator_lag 23 ms"
    com = next(g for g in FAULT_GROUPS if g.name == "com_offset")
    assert com.level(sc, 1.0) == "2.5 mm" and com.level(sc, 2.0) == "5 mm"
    higher = parse_scenario({**BASE, "robot": {"friction": 1.5}})
    assert fault_groups(higher) == ()  # a better floor is no fault


def test_nothing_to_attribute_without_a_fault():
    with pytest.raises(AttributionError, match="no fault to remove"):
        check_attributable(parse_scenario({**BASE, "name": "clean"}))
    assert spec_has_faults(load_spec("robustness_physical_com"))
    assert spec_has_faults(load_spec("example"))  # it draws μ in [0.6, 1.4]


def test_play_attribute_without_a_fault_is_exit_2_before_any_run(tmp_path, capsys):
    f = tmp_path / "clean.toml"
    f.write_text("start = [0, 0, 0, 0, 0]\ngoal = [0, 0, 0, 0.2, 0]\n")
    out = tmp_path / "out"
    code = main(["play", str(f), "--attribute", "--no-video", "--out", str(out)])
    _, err = capsys.readouterr()
    assert code == 2, err
    assert "--attribute" in err and "no fault to remove" in err and "Traceback" not in err
    assert not out.exists()


def test_campaign_attribute_on_a_spec_without_faults_is_exit_2(tmp_path, capsys):
    spec = tmp_path / "clean.toml"
    spec.write_text('name = "clean"\nseed = 1\ncases = 2\n[goal]\nx = { uniform = [0.1, 0.2] }\n')
    assert not spec_has_faults(load_spec(str(spec)))
    code = main(["campaign", str(spec), "--attribute", "--out", str(tmp_path / "c"),
                 "--no-progress"])  # fmt: skip
    _, err = capsys.readouterr()
    assert code == 2, err
    assert "draws no fault" in err and "Traceback" not in err
    assert not (tmp_path / "c").exists()


@pytest.mark.slow
def test_a_campaign_row_names_the_com_offset_and_not_the_noise():
    """The failed case's attribution columns: the loop spent its 3 plans; it passes without the
    offset and still fails without the noise (measured: 15 s of CPU for the case and its two
    trials)."""
    row = run_case({"case_id": 0, "seed": 1, "spec_hash": "t", "scenario": COM_CASE,
                    "attribute": True})  # fmt: skip
    assert row["status"] == "failed", row["cause"]
    assert row["attribution_gate"] == "plan budget"
    assert row["attribution_passes_without"] == "com_offset"
    line = row["attribution"]
    assert "passes without: com_offset (2.5 mm)" in line
    assert "still fails without: estimate" in line
    assert row["attribution_cpu_seconds"] > 0 and row["t_attribution"] > 0
    assert set(row) == {name for name, _ in COLUMNS}
    # The report's failed cases carry it.
    import pyarrow as pa

    from sphere_rotors.batch.rows import arrow_schema

    md = report_markdown(pa.Table.from_pylist([row], schema=arrow_schema()))
    assert "| attribution |" in md and "passes without: com_offset" in md


@pytest.mark.slow
def test_when_no_removal_helps_the_nominal_run_says_it_is_not_the_faults():
    sc = parse_scenario(GATE_CASE)
    run = run_pipeline(sc)
    gates = {g.gate: g.figure for g in failed_gates(run)}
    # The friction gate fails at the first stretch, which ends the run there (fail fast), off
    # its goal: the friction gate first, then the goal.
    assert not run.passed and list(gates) == ["friction", "goal"], gates
    assert gates["friction"].endswith("> 0.001")
    a = attribute(sc, run)
    assert [t.group for t in a.trials] == ["estimate"] and not a.trials[0].passed
    assert a.culprits == () and a.nominal is not None and a.nominal.group == NOMINAL
    assert not a.nominal.passed and "friction" in {g.gate for g in a.nominal.gates}
    assert "no single fault" in a.line() and "not the faults" in a.line()
    assert a.gate in GATES
    assert math.isclose(a.cpu_seconds, a.trials[0].cpu_seconds)


@pytest.mark.slow
def test_play_attribute_writes_it_in_the_record_and_says_when_a_run_passed(tmp_path, capsys):
    f = tmp_path / "com.toml"
    lines = ['name = "attr_com"', "start = [0, 0, 0, 0, 0]", "goal = [0.0, 0.0, 0.3, 0.4, 0.1]",
             "[simulation]", "closed_loop = true", "[feedback]", "max_replans = 3",
             "[faults]", "com_offset_x = 0.0025", "angle_noise = 1e-4"]  # fmt: skip
    f.write_text("\n".join(lines) + "\n")
    out = tmp_path / "out"
    code = main(["play", str(f), "--attribute", "--no-video", "--no-progress", "--out", str(out)])
    text, _ = capsys.readouterr()
    assert code == 1
    rec = json.loads((out / "report.json").read_text())["attribution"]
    assert rec["passes_without"] == ["com_offset"] and rec["gate"] == "plan budget"
    assert "passes without: com_offset" in text
    assert "Fault attribution:" in (out / "report.md").read_text()
    # Without the offset it passes: the flag says there is nothing to attribute.
    out2 = tmp_path / "out2"
    code = main(["play", str(f), "--attribute", "--no-video", "--no-progress", "--out",
                 str(out2), "--com-offset-x", "0"])  # fmt: skip
    text, _ = capsys.readouterr()
    assert code == 0 and "no failure to attribute" in text
    assert "attribution" not in json.loads((out2 / "report.json").read_text())


#: Two tiny open-loop motions on a floor of μ 0.8 (below the model's 1: a fault) whose friction
#: gate of 1e-3 μ any rolling exceeds: each case fails, and fails as well on the model's floor.
TINY_FAILING = """
name = "tiny_attr"
cases = 2
seed = 3
[robot]
k = 3.0
friction = 0.8
[goal]
distance = { uniform = [0.05, 0.1] }
bearing = { uniform = ["-pi", "pi"] }
[planner]
tol = 1e-2
timing = "quintic"
[simulation]
time_scale = 3
tolerance = 1e-2
friction_gate = 1e-3
"""


@pytest.mark.slow
def test_campaign_attribute_fills_the_new_failed_rows_and_resume_stays_exact(tmp_path):
    """A first slice without the flag, a second with it: the done row is not run again (and
    the run says so), the new one has its attribution; a third run computes nothing."""
    import tomllib

    from dask.distributed import Client, LocalCluster

    from sphere_rotors.batch.campaign import parse_spec, read_results, run_campaign

    spec, out = parse_spec(tomllib.loads(TINY_FAILING)), tmp_path / "c"
    said: list[str] = []
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address="127.0.0.1:0") as cluster, Client(cluster) as client:  # fmt: skip
        run_campaign(spec, out, client=client, progress=False, limit=1)
        second = run_campaign(spec, out, client=client, progress=False, attribute=True,
                              say=said.append)  # fmt: skip
        third = run_campaign(spec, out, client=client, progress=False, attribute=True)
    assert second.computed == 1 and second.complete and third.computed == 0
    assert any("1 failed case(s) already done keep no attribution" in m for m in said), said
    rows = read_results(out).to_pylist()
    assert [r["status"] for r in rows] == ["failed", "failed"]
    assert rows[0]["attribution"] is None and rows[0]["attribution_gate"] is None
    line = rows[1]["attribution"]
    assert rows[1]["attribution_gate"] == "friction" and rows[1]["attribution_passes_without"] == ""
    assert "no single fault: still fails without each of friction (mu 0.8)" in line
    assert "not the faults" in line


@pytest.mark.parametrize(
    ("status", "message", "gates_passed", "expected"),
    [
        (Status.MAX_ITERATIONS, "plan budget exhausted (100 plans)", False,
         [("plan budget", "100 plans")]),
        (Status.FAILED, "no progress in 10 plans: the error to the goal stayed in [1, 2]", False,
         [("no progress", "in 10 plans")]),
        (Status.FAILED, "trivial_start 0, heading 0: time plan no timing of the path satisfies "
         "the robot's limits: friction binds", True, [("timing", "friction binds")]),
        (Status.FAILED, "plan 4: no motion (converged)", True, [("no motion", "")]),
        # The fail-fast rule's gate is the whole run's gate too: it is named there, once.
        (Status.FAILED, "stretch 3 (plan 2): slip 2e-3 m/s > 1e-4 m/s (a gate failed: the run "
         "ends at once)", False, []),
        (Status.FAILED, "unstable simulation: mjWARN_BADQACC", True,
         [("playback", "unstable simulation: mjWARN_BADQACC")]),
    ],
)  # fmt: skip
def test_how_a_loop_ended_is_named_from_its_status_and_the_messages_fixed_words(
    status, message, gates_passed, expected
):
    from types import SimpleNamespace

    from sphere_rotors.simulation.attribution import _loop_ending

    cl = SimpleNamespace(converged=False, status=status, message=message,
                         iterations={"plans": 100}, gates=SimpleNamespace(passed=gates_passed))  # fmt: skip
    got = [(g.gate, g.figure) for g in _loop_ending(cl)]
    assert got == expected
    assert all(g in GATES for g, _ in got)
