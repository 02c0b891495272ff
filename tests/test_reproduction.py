"""Smoke test of the Section III-C reproduction script (quick mode)."""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from sphere_rotors import reproduction as rp
from sphere_rotors.planning.params import RobotParams
from sphere_rotors.planning.planner import PlannerOptions, plan_motion

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "reproduce_paper.py"


def _load_script():
    spec = importlib.util.spec_from_file_location("reproduce_paper", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def _no_nan(obj) -> None:
    if isinstance(obj, dict):
        for v in obj.values():
            _no_nan(v)
    elif isinstance(obj, list):
        for v in obj:
            _no_nan(v)
    elif isinstance(obj, float):
        assert math.isfinite(obj)


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduction")
    code = _load_script().main(["--quick", "--out", str(out), "--workers", "1"])
    return code, out


@pytest.mark.slow
def test_quick_run_writes_everything(quick_run, capsys):
    code, out = quick_run
    assert code == 0
    for name in ("report.md", "data.json", "sweep.csv", "fig4.png", "fig5.png", "fig6.png",
                 "fig7.png", "fig8.png", "fig_eta_scan.png"):  # fmt: skip
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert not list(out.glob("*.tmp")), "temporary files left behind"
    report = (out / "report.md").read_text(encoding="utf-8")
    assert "| claim | paper | ours | agree |" in report
    for text in ("after five iterations", "1.51", "2.85", "Fig. 8", "(39)-(40), (57)"):
        assert text in report, text
    lines = (out / "sweep.csv").read_text().splitlines()
    assert lines[0].startswith("variant,k,eta")
    assert len(lines) == 1 + 2 * 3 * 5  # two sweep variants, 3 k × 5 η


@pytest.mark.slow
def test_data_json_parses_without_nan(quick_run):
    _, out = quick_run
    text = (out / "data.json").read_text(encoding="utf-8")
    assert "NaN" not in text and "Infinity" not in text
    data = json.loads(text)
    _no_nan(data)
    assert {c["claim"] for c in data["claims"]}
    assert all(set(c) >= {"claim", "paper", "ours", "agree", "explanation"} for c in data["claims"])


@pytest.mark.slow
def test_paper_example_matches_direct_plan(quick_run):
    _, out = quick_run
    data = json.loads((out / "data.json").read_text(encoding="utf-8"))
    ex = data["examples"]["paper_k2.5_eta0.6"]
    res = plan_motion(rp.PAPER_START, rp.PAPER_GOAL, RobotParams(R=1.0, k=2.5),
                      PlannerOptions(eta=0.6, dT=1.0, tol=1e-3, max_iterations=100,
                                     eta_law="constant"))  # fmt: skip
    parts = {p.name: p for p in res.parts}
    assert ex["status"] == res.status.value
    assert ex["heading"]["iterations"] == parts["heading"].iterations
    assert ex["position"]["iterations"] == parts["position"].iterations
    np.testing.assert_allclose(ex["heading"]["end_state"], parts["heading"].end_state, atol=1e-12)
    np.testing.assert_allclose(ex["position"]["end_state"], parts["position"].end_state, atol=1e-12)
    np.testing.assert_allclose(ex["final_state"], res.final_state, atol=1e-12)
    claim = next(
        c for c in data["claims"] if c["claim"].startswith('Part 1: "after five iterations"')
    )
    assert claim["ours"].startswith(str(parts["heading"].iterations))


def test_contraction_helpers():
    err0 = 3 * math.pi / 4
    assert rp.contraction_iterations(0.6, err0, 1e-3) == 9
    lo, hi = rp.eta_interval_for_iterations(5, err0, 1e-3)
    assert rp.contraction_iterations(lo + 1e-9, err0, 1e-3) == 5
    assert rp.contraction_iterations(hi - 1e-9, err0, 1e-3) == 5
    assert rp.contraction_iterations(hi + 1e-9, err0, 1e-3) == 4
