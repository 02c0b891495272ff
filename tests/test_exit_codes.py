"""``plan``, ``play`` and ``validate`` give the same verdict for the same failure, and a bad
``SPHERE_ROTORS_PLAN_WORKERS`` is bad input whatever the method (issue 36; the table is
docs/guide/command-line.md)."""

from __future__ import annotations

import json

import pytest

from sphere_rotors.app.scenario_files import shipped_scenarios
from sphere_rotors.cli import main
from sphere_rotors.planning.optimal.speculation import WORKERS_ENV


def _no_converge(tmp_path):
    """The paper's example with one steering iteration: the plan stops at the cap."""
    text = next(p for p in shipped_scenarios() if p.stem == "paper_k2.5").read_text()
    assert "max_iterations = 100" in text
    path = tmp_path / "no_converge.toml"
    path.write_text(text.replace("max_iterations = 100", "max_iterations = 1"))
    return str(path)


@pytest.mark.slow
def test_a_plan_that_does_not_converge_exits_1_from_plan_play_and_validate(tmp_path, capsys,
                                                                           monkeypatch):  # fmt: skip
    monkeypatch.chdir(tmp_path)
    scenario = _no_converge(tmp_path)
    assert main(["plan", scenario, "--json"]) == 1
    assert json.loads(capsys.readouterr().out)["status"] == "max_iterations"  # printed anyway
    assert main(["plan", scenario]) == 1
    assert "status     max_iterations" in capsys.readouterr().out
    assert main(["play", scenario, "--out", "run", "--no-video", "--no-progress"]) == 1
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    assert report["status"] == "failed" and "plan max_iterations" in report["cause"]
    capsys.readouterr()
    assert main(["validate", scenario, "--jobs", "1", "--out", "val", "--no-progress"]) == 1
    rows = json.loads((tmp_path / "val" / "validation.json").read_text())["scenarios"]
    assert [r["status"] for r in rows] == ["failed"]


def test_a_converged_plan_exits_0(capsys):
    assert main(["plan", "paper_k2.5", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["status"] == "converged"


@pytest.mark.parametrize("value", ["0", "two", "9", "1.5"])
@pytest.mark.parametrize("command", ["plan", "play", "validate"])
def test_a_bad_worker_count_is_refused_with_the_steering_method_too(
    tmp_path, capsys, monkeypatch, command, value
):
    """paper_k2.5 plans with the steering method, which forks no guess: the variable used to
    pass unread."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv(WORKERS_ENV, value)
    extra = ["--no-video"] if command == "play" else []
    assert main([command, "paper_k2.5", "--out", "o", *extra] if command != "plan"
                else ["plan", "paper_k2.5"]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert err.startswith(f"error: {WORKERS_ENV}={value!r}: expected an integer from 1 to 8")
    assert not (tmp_path / "o").exists()
