"""report.md: the verdict and any physical caveat lead, numbers carry units and at most four
significant digits (no float noise), unknown keys still appear."""

from __future__ import annotations

import re

from sphere_rotors.app.report import report_markdown
from sphere_rotors.io.markdown import clip
from sphere_rotors.io.markdown import fmt as _fmt

REPORT = {
    "scenario": "s", "passed": False, "cause": "final error above tolerance",
    "physically_possible": False, "physical_note": "Jzz above what the shell's mass allows",
    "plan_status": "converged", "checks_passed": False, "reasons": ["x: 0.0021 > 0.001"],
    "final_error": [1.2583e-06, 0.0, 0.02100000000000003, 0.0021, 1e-9],
    "max_error": [0.1 + 0.2, 1.0, 2.0, 3.0, 4.0],
    "fidelity_error": [1e-6] * 5, "slip_max": 1.1337e-07, "slip_rms": 3e-8,
    "momentum_drift": 1.4e-7, "momentum_scale": 6.68712345, "realisability_residual": 2e-7,
    "tolerance": 0.001, "fidelity_tolerance": 0.001,
    "playback": {"status": "ok", "message": "played to the end", "time_scale": 4.0,
                 "steps": 1000, "dt": 0.001, "actuator": "intvelocity", "rest_height": 1.0},
    "model": {"R": 1.0, "M": 7.0, "c": 0.02100000000000003, "k": 2.5},
    "something_new": 0.30000000000000004,
}  # fmt: skip


def test_verdict_and_caveat_lead():
    text = report_markdown(REPORT, "s")
    body = [line for line in text.splitlines() if line.strip()]
    assert body[0] == "# Realisability report: s"
    assert body[1].startswith("**Verdict: FAILED**") and "final error above tolerance" in body[1]
    caveat = text.index("Physical caveat")
    assert caveat < text.index("## Errors per coordinate")
    assert REPORT["physical_note"] in text
    ok = report_markdown({**REPORT, "passed": True, "physically_possible": True}, "s")
    assert "**Verdict: PASSED.**" in ok and "Physical caveat" not in ok


def test_units_and_no_float_noise():
    text = report_markdown(REPORT, "s")
    assert "| ϑ [rad] | ϕ [rad] | ψ [rad] | x [m] | y [m] |" in text
    assert "| m/s |" in text and "kg m²/s" in text and "M [kg]" in text
    assert "0.02100000000000003" not in text and "0.30000000000000004" not in text
    for number in re.findall(r"(?<![\w.])\d+\.\d+(?:e[-+]\d+)?", text):
        mantissa = number.split("e")[0].replace(".", "").lstrip("0")
        assert len(mantissa) <= 4, number
    assert "something_new: 0.3" in text  # keys it does not know are still reported
    # Markdown tables keep their columns (no stray | inside a cell).
    for line in text.splitlines():
        if line.startswith("| slip") or line.startswith("| realisability"):
            assert line.count("|") == 4, line


def test_number_format():
    assert _fmt(0.02100000000000003) == "0.021"
    assert _fmt(1.2583e-06) == "1.26e-06"
    assert _fmt(144100) == "144100" and _fmt(0.0) == "0" and _fmt(float("nan")) == "-"
    assert _fmt(True) == "True" and _fmt(None) == "none"


CAUSE = (
    "rotor pair x torque 44.1 N m > forcerange 38 N m from t = 10.1 s for 2.35 s; "
    "symptoms: error to plan 0.00213 > tolerance 0.001234 at t = 10.1 s, slip 4.6e-07 m/s"
)
NUMBER = re.compile(r"\d[\d.e+-]*")


def test_a_clipped_cause_ends_at_a_clause_and_never_inside_a_number():
    numbers = set(NUMBER.findall(CAUSE))
    assert clip(CAUSE, len(CAUSE)) == CAUSE
    for limit in range(20, len(CAUSE)):
        short = clip(CAUSE, limit)
        assert len(short) <= limit and short.endswith("…"), (limit, short)
        assert CAUSE.startswith(short[:-1].rstrip()), (limit, short)
        assert set(NUMBER.findall(short)) <= numbers, (limit, short)  # whole numbers only
    # With room for the first clause, the cut falls at its end (the cause, not a stub).
    assert (
        clip(CAUSE, 100)
        == "rotor pair x torque 44.1 N m > forcerange 38 N m from t = 10.1 s for 2.35 s …"
    )
