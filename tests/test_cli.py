"""Command line and scenario files: JSON output, validation messages, exit codes."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from sphere_rotors.app.scenario_files import (
    ScenarioError,
    load_scenario,
    parse_scenario,
    shipped_scenarios,
)
from sphere_rotors.cli import main

from .forked_cli import forkable, run_module
from .support import subprocess_env

PAPER = ["--start", "0,0,3*pi/4,2,2", "--goal", "0,0,0,0,0", "--k", "2.5", "--c", "0.1"]
REQUIRED_KEYS = {"status", "converged", "start", "goal", "final_state", "final_error", "duration",
                 "plan_seconds", "parts"}  # fmt: skip


def run_cli(args, capsys):
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


def test_plan_json_has_the_documented_fields(capsys):
    # The steering plan's parts (the minimum-time default has launch, cruise and landing).
    code, out, _ = run_cli(["plan", *PAPER, "--method", "steering", "--eta", "0.6", "--json"],
                           capsys)  # fmt: skip
    assert code == 0
    data = json.loads(out)
    assert REQUIRED_KEYS <= set(data)
    assert data["converged"] is True and data["status"] == "converged"
    assert data["start"][2] == pytest.approx(3 * math.pi / 4)
    assert [p["name"] for p in data["parts"]] == [
        "trivial_start",
        "heading",
        "position",
        "trivial_end",
    ]
    for part in data["parts"]:
        assert {"name", "iterations", "end_state"} <= set(part) and len(part["end_state"]) == 5
    assert data["final_error"] < 1e-3
    assert data["parts"][1]["iterations"] > 0 and data["parts"][2]["iterations"] > 0


@pytest.mark.slow
def test_plan_is_reproducible(capsys):
    a = json.loads(run_cli(["plan", *PAPER, "--json"], capsys)[1])
    b = json.loads(run_cli(["plan", *PAPER, "--json"], capsys)[1])
    for d in (a, b):  # the wall clock, also the optimiser's own
        d.pop("plan_seconds"), d["optimal"].pop("plan_seconds"), d["optimal"].pop("solver_seconds")
    assert a["method"] == "optimal"
    assert a == b


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--start", "0,0,0,2,2", "--goal", "0,0,0,0,0", "--k", "0.5", "--c", "0.1"], "k must be"),
        (["--start", "0,0,0,2,2", "--goal", "0,0,0,0,0", "--k", "1", "--c", "0.1"], "k must be"),
        (
            ["--start", "0,0,0,2,2", "--goal", "0,0,0,0,0", "--k", "2.5", "--c", "0.1", "--R", "0"],
            "[robot] R: 0 is outside the supported range",
        ),
        ([*PAPER, "--eta", "1.5"], "eta must be in (0, 1]"),
        ([*PAPER, "--eta", "0"], "eta must be in (0, 1]"),
        ([*PAPER, "--dT", "-1"], "[planner] dT: -1 is outside the supported range"),
        (
            ["--start", "pi/2,0,0,2,2", "--goal", "0,0,0,0,0", "--k", "2.5", "--c", "0.1"],
            "singular line",
        ),
        (
            ["--start", "0,0,0,2,2", "--goal", "0,pi/2,0,0,0", "--k", "2.5", "--c", "0.1"],
            "singular line",
        ),
        (["no_such_scenario"], "no scenario file"),
    ],
)
def test_bad_input_exits_2_with_a_message(args, needle, capsys):
    code, _, err = run_cli(["plan", *args], capsys)
    assert code == 2
    assert needle in err
    assert "Traceback" not in err


@pytest.mark.slow
def test_a_forked_command_is_a_fresh_interpreters(tmp_path):
    """The tests' forked commands (tests/forked_cli.py) against ``python -m sphere_rotors``: the
    same exit codes, output and messages; the working folder and the environment are the
    request's."""
    scenario = tmp_path / "mine.toml"
    scenario.write_text('name = "mine"\nstart = [0, 0, 0.2, 0.1, 0.1]\ngoal = [0, 0, 0, 0, 0]\n'
                        '[planner]\nmethod = "steering"\n', encoding="utf-8")  # fmt: skip
    env = subprocess_env()
    cases = [["plan", "mine.toml", "--json"], ["plan", "--start", "0,0,nan,2,2", "--goal", "0"]]
    for args in cases:
        fresh = subprocess.run([sys.executable, "-m", "sphere_rotors", *args], env=env, cwd=tmp_path,
                               capture_output=True, text=True, timeout=120)  # fmt: skip
        forked = run_module(args, env=env, cwd=tmp_path, timeout=120)
        assert (forked.returncode, forked.stderr) == (fresh.returncode, fresh.stderr), args
        if fresh.returncode == 0:
            a, b = json.loads(fresh.stdout), json.loads(forked.stdout)
            a.pop("plan_seconds"), b.pop("plan_seconds")  # wall time
            assert a == b
        else:
            assert forked.stdout == fresh.stdout
    assert [p.returncode for p in (forked, fresh)] == [2, 2]
    # What a fork cannot give runs in a fresh interpreter: another import-time environment,
    # Rerun's servers and viewers.
    assert forkable(["plan"], env, env)
    assert not forkable(["plan"], {**env, "MUJOCO_GL": "osmesa"}, env)
    assert not forkable(["play", "x.toml", "--serve"], env, env)
    assert not forkable(["view", "run"], env, env)


@pytest.mark.slow
def test_nan_on_the_command_line_is_rejected_without_traceback():
    proc = subprocess.run(
        [sys.executable, "-m", "sphere_rotors", "plan", "--start", "0,0,nan,2,2",
         "--goal", "0,0,0,0,0", "--k", "2.5", "--c", "0.1"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 2
    assert "nan" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.slow
def test_analyze_reports_rank_drop_on_the_singular_line(capsys):
    code, out, _ = run_cli(["analyze", "--state", "pi/2,0.1,0,0,0", "--json"], capsys)
    assert code == 0
    data = json.loads(out)
    assert data["on_singular_line"] and data["rank_g1_to_g5"] == 4 and data["rank_with_h6"] == 5
    assert data["growth_vector"] == [2, 3, 4, 5]
    code, out, _ = run_cli(["analyze", "--state", "0.3,0.2,1,0,0", "--json"], capsys)
    data = json.loads(out)
    assert not data["on_singular_line"] and data["growth_vector"] == [2, 3, 5]


def test_shipped_scenarios_parse():
    names = {p.stem for p in shipped_scenarios()}
    assert {"paper_k2.5", "paper_k10", "general"} <= names
    for p in shipped_scenarios():
        sc = load_scenario(p)
        assert len(sc.start) == 5 and len(sc.goal) == 5
    general = load_scenario("general")
    assert all(abs(v) > 0 for v in general.start[:2] + general.goal[:2])


BASE = {"start": [0, 0, "3*pi/4", 2, 2], "goal": [0, 0, 0, 0, 0]}


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"colour": 1}, "unknown key(s) colour"),
        ({"planner": {"etta": 0.5}}, "unknown key(s) etta"),
        ({"robot": {"k": 0.7}}, "k must be"),
        ({"planner": {"eta": "fast"}}, "not a number"),
        ({"planner": {"max_iterations": 2.5}}, "expected an integer"),
        ({"start": [0, 0, 0, 1]}, "list of 5"),
        ({"goal": [0, "pi/2", 0, 0, 0]}, "singular line"),
        ({"robot": {"friction": -1}}, "friction"),
        ({"planner": {"timing": "cubic"}}, "timing"),
        ({"start": [0, 0, "__import__('os')", 0, 0]}, "not a number"),
    ],
)
def test_bad_scenarios_name_the_problem(change, needle):
    data = {**BASE, **change}
    with pytest.raises(ScenarioError, match=None) as info:
        parse_scenario(data)
    assert needle in str(info.value)


def test_friction_is_read_in_robot_and_the_old_simulation_spelling_still_loads(tmp_path, capsys):
    new = parse_scenario({**BASE, "robot": {"friction": 0.7}})
    assert new.robot.mu == 0.7 and not hasattr(new.simulation, "friction")
    with pytest.warns(FutureWarning, match=r"\[simulation\] friction is deprecated: write it as "
                      r"\[robot\] friction"):  # fmt: skip
        old = parse_scenario({**BASE, "simulation": {"friction": 0.7, "tolerance": 0.01}})
    assert old.robot == new.robot and old.simulation.tolerance == 0.01
    with pytest.raises(ScenarioError, match=r"both given: keep \[robot\] friction only"):
        parse_scenario({**BASE, "robot": {"friction": 0.7}, "simulation": {"friction": 0.7}})
    # On the command line: the file's name and the new key on stderr, and the run goes on.
    f = tmp_path / "old.toml"
    f.write_text('start = [0, 0, 0.2, 0.1, 0.1]\ngoal = [0, 0, 0, 0, 0]\n'
                 '[simulation]\nfriction = 0.7\n[planner]\nmethod = "steering"\n')  # fmt: skip
    code, out, err = run_cli(["plan", str(f), "--json"], capsys)
    assert code == 0 and json.loads(out)["status"] == "converged"
    assert err.startswith("warning: old.toml: [simulation] friction is deprecated: write it as "
                          "[robot] friction")  # fmt: skip


def test_malformed_toml_file(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("start = [0, 0,\n")
    code, _, err = run_cli(["plan", str(bad)], capsys)
    assert code == 2 and "malformed TOML" in err


_IMPORTED = """
import json, sys
from sphere_rotors.cli import main
try:
    code = main(sys.argv[1:])
except SystemExit as e:  # argparse's --help and --version
    code = e.code
heavy = ("rerun", "pyarrow", "dask", "distributed", "mujoco", "matplotlib")
print(json.dumps({"code": code, "loaded": [m for m in heavy if m in sys.modules]}), file=sys.stderr)
"""


@pytest.mark.slow
@pytest.mark.parametrize(("args", "loaded"), [
    (["--version"], set()),
    (["plan", "--help"], set()),
    (["plan", "paper_k2.5", "--json"], {"mujoco"}),  # the robot's limits, for the default motion
    (["analyze", "--state", "0,0,0,0,0", "--json"], set()),
])  # fmt: skip
def test_a_command_imports_only_what_it_needs(args, loaded):
    """Only the invoked subcommand's arguments are built: ``plan`` starts without Rerun, the
    campaign engine or matplotlib (0.6-0.8 s of a fresh interpreter's start-up), ``--help``
    and ``--version`` without MuJoCo. A fresh interpreter (the fork server has them all)."""
    proc = subprocess.run([sys.executable, "-c", _IMPORTED, *args], capture_output=True,
                          text=True, env=subprocess_env(), timeout=120)  # fmt: skip
    report = json.loads(proc.stderr.strip().splitlines()[-1])
    assert report["code"] == 0, proc.stderr
    assert set(report["loaded"]) == loaded, report
