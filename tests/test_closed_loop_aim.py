"""The stop-and-replan loop aims at the goal itself when its nearer target is within the plan's
coarse tol of the measured state (simulation/closed_loop.py): before, it ended "no motion"."""

from __future__ import annotations

import pytest

from sphere_rotors.io.scenario_files import parse_scenario
from sphere_rotors.simulation.pipeline import run_pipeline


@pytest.mark.slow
def test_a_nearer_target_within_tol_gives_way_to_the_goal():
    # make closed-loop's k × 0.5 on μ 0.5 (scripts/measure_closed_loop.py): plan 98 aimed at a
    # target within its coarse tol and ended "no motion" 1.06e-3 off in ψ (> the tolerance).
    run = run_pipeline(parse_scenario({
        "name": "cl_k0.5_mu0.5", "start": [0, 0, 1.5, 1, 1], "goal": [0, 0, 0, 0, 0],
        "robot": {"friction": 0.5}, "simulation": {"closed_loop": True, "planner_k_scale": 0.5},
    }))  # fmt: skip
    cl = run.closed_loop
    assert cl is not None
    assert "no motion" not in cl.message
    assert cl.converged, cl.message
    assert max(cl.errors) <= cl.tolerance
