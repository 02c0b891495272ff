"""``sphere-rotors validate``: every shipped scenario in MuJoCo, reports, exit codes, failures."""

from __future__ import annotations

import json

import pytest

from sphere_rotors.app.scenario_files import load_scenario, shipped_scenarios
from sphere_rotors.batch.validation import TIMING_KEYS, validate_scenario, write_reports
from sphere_rotors.cli import main

PAPER = "paper_k2.5"
PAPER_TOL = 1e-3

SHORT = """name = "short"
start = [0, 0, 0.5, 0.3, 0.2]
goal = [0, 0, 0, 0, 0]
[robot]
k = 5.0
[planner]
eta = 0.9
timing = "quintic"
"""
#: c = 5 is a valid planner parameter but no MuJoCo variant has it (the shell inertia would be
#: negative): the scenario crashes in the model builder.
BROKEN = SHORT.replace('name = "short"', 'name = "broken"').replace("k = 5.0", "k = 5.0\nc = 5.0")


@pytest.fixture(scope="module")
def shipped(tmp_path_factory):
    out = tmp_path_factory.mktemp("validation")
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["validate", "--out", str(out), "--json", "--jobs", "2"])
    return code, json.loads(buf.getvalue()), out


@pytest.mark.slow
def test_every_shipped_scenario_passes_in_mujoco(shipped):
    code, data, _ = shipped
    names = {r["name"] for r in data["scenarios"]}
    assert names == {load_scenario(p).name for p in shipped_scenarios()}
    failed = {r["name"]: r.get("cause") for r in data["scenarios"] if not r["passed"]}
    assert not failed
    assert code == 0 and data["passed"] is True
    for r in data["scenarios"]:
        assert set(r) >= {"name", "passed", "final_state", "plan_final_state", "max_error",
                          "final_error", "status", "cause"}  # fmt: skip
        assert len(r["final_error"]) == 5 and len(r["max_error"]) == 5
        if "closed_loop" not in r:
            assert max(r["final_error"]) <= 1e-3


@pytest.mark.slow
def test_paper_example_ends_on_the_plan_and_the_reduced_model(shipped):
    """BAR: the paper's example played open loop ends within 1e-3 of the plan's final state in every
    coordinate, and the reduced model driven by MuJoCo's rotor angles stays within 1e-3."""
    r = next(r for r in shipped[1]["scenarios"] if r["name"] == PAPER)
    assert max(r["final_error"]) <= PAPER_TOL
    assert max(r["fidelity_error"]) <= PAPER_TOL
    for a, b in zip(r["final_state"], r["plan_final_state"], strict=True):
        assert abs(a - b) <= PAPER_TOL


@pytest.mark.slow
def test_closed_loop_scenario_reaches_the_goal_where_open_loop_misses(shipped):
    r = next(r for r in shipped[1]["scenarios"] if r["name"] == "closed_loop_wrong_k")
    assert r["closed_loop"]["passed"] and max(r["closed_loop"]["goal_error"]) <= 1e-3
    assert max(r["goal_error"]) > 1e-2  # the open-loop plan with k × 1.2 misses


@pytest.mark.slow
def test_reports_are_written(shipped):
    _, data, out = shipped
    saved = json.loads((out / "validation.json").read_text())
    assert [s["name"] for s in saved["scenarios"]] == [s["name"] for s in data["scenarios"]]
    assert "| paper_k2.5 |" in (out / "validation.md").read_text()
    assert sorted(p.name for p in out.iterdir()) == [
        ".sphere_rotors.json",
        "validation.json",
        "validation.md",
    ]
    assert not [p for p in out.parent.iterdir() if p.name.endswith((".staging", ".old"))]


@pytest.mark.slow
def test_rows_and_table_carry_the_planner_the_timing_and_the_motion_time(shipped):
    """Each --json row names its planner (the paper scenarios keep the steering planner, the
    others get the minimum-time one); the table has a planner column, calls the time-optimal
    timing so (not "optimal", which is the minimum-time planner's word), and prints the motion
    time (without the zero-command tail) as play does."""
    from sphere_rotors.planning.timing.time_plan import motion_seconds

    _, data, out = shipped
    rows = {r["name"]: r for r in data["scenarios"]}
    for name, r in rows.items():
        expected = "steering" if name.startswith("paper_") else "minimum_time"
        assert r["planner"] == expected, name
        assert r["motion_duration"] < r["executed_duration"]
    md = (out / "validation.md").read_text().splitlines()
    header = [c.strip() for c in next(x for x in md if x.startswith("| scenario")).split("|")]
    assert header[1:3] == ["scenario", "planner"] and "timing" in header
    assert "time law" not in header
    for line in md:
        cells = [c.strip() for c in line.split("|")]
        if len(cells) > 3 and cells[1] in rows:
            r = rows[cells[1]]
            assert cells[2] == r["planner"]
            assert cells[header.index("timing")] == "time-optimal"
            assert cells[header.index("motion [s]")] == motion_seconds(r["motion_duration"])


def test_unknown_scenario_exits_2_with_a_message(tmp_path, capsys):
    code = main(["validate", "no_such_scenario", "--out", str(tmp_path / "v")])
    _, err = capsys.readouterr()
    assert code == 2
    assert "error:" in err and "no_such_scenario" in err and "paper_k2.5" in err
    assert not (tmp_path / "v").exists()


@pytest.mark.slow
def test_batch_continues_after_a_failure_and_numbers_are_reproducible(tmp_path, capsys):
    short, broken = tmp_path / "short.toml", tmp_path / "broken.toml"
    short.write_text(SHORT)
    broken.write_text(BROKEN)
    out = tmp_path / "v"
    code = main(["validate", str(short), str(broken), str(short), "--out", str(out), "--json"])
    data = json.loads(capsys.readouterr().out)
    assert code == 1 and data["passed"] is False
    a, bad, b = data["scenarios"]
    assert bad["status"] == "error" and "ModelError" in bad["cause"]
    assert a["passed"] and b["passed"]
    for key in TIMING_KEYS:
        a.pop(key, None), b.pop(key, None)
    assert a == b  # the same scenario twice gives identical numbers
    saved = json.loads((out / "validation.json").read_text())
    assert [s["name"] for s in saved["scenarios"]] == ["short", "broken", "short"]
    assert sorted(p.name for p in out.iterdir()) == [
        ".sphere_rotors.json",
        "validation.json",
        "validation.md",
    ]


def test_a_report_that_cannot_be_written_keeps_the_previous_one(tmp_path, monkeypatch):
    import os

    import sphere_rotors.app.outputs as outputs

    row = {"name": "x", "passed": True, "status": "passed", "final_error": [0.0] * 5,
           "max_error": [0.0] * 5}  # fmt: skip
    out = tmp_path / "v"
    write_reports([row], out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    real_replace = os.replace

    def failing_replace(src, dst):
        if str(src).endswith(".staging"):  # the move that would put the new reports in place
            raise OSError("disk full")
        return real_replace(src, dst)

    monkeypatch.setattr(outputs.os, "replace", failing_replace)
    with pytest.raises(OSError):
        write_reports([{**row, "name": "y"}], out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["v"]  # no staging or old folder left


def test_validate_scenario_records_a_crash_instead_of_raising(tmp_path):
    broken = tmp_path / "broken.toml"
    broken.write_text(BROKEN)
    r = validate_scenario(str(broken))
    assert r["passed"] is False and r["status"] == "error" and r["cause"]
