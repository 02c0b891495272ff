"""The stop-and-replan loop fails fast: a gate failed within a stretch ends the run there, and
a loop whose plans stop bringing it nearer the goal ends within its stall window."""

from __future__ import annotations

from sphere_rotors.io.scenario_files import parse_scenario
from sphere_rotors.planning.status import Status
from sphere_rotors.simulation.pipeline import run_pipeline
from sphere_rotors.simulation.stall import RECEDING_WINDOW, STALL_PROGRESS, PlanStart, stalled


def _closed_loop(simulation: dict):
    data = {"name": "ff", "start": [0.0, 0.0, 0.6, 0.4, 0.3], "goal": [0.0] * 5,
            "robot": {"k": 4.0}, "simulation": {"closed_loop": True, **simulation}}  # fmt: skip
    return run_pipeline(parse_scenario(data))


def test_a_gate_failed_within_a_stretch_ends_the_run_there():
    # A slip bar no rolling contact meets (MuJoCo's soft contact creeps at about 1e-7 m/s): the
    # first stretch fails it, and the loop stops there instead of planning on.
    run = _closed_loop({"planner_k_scale": 1.3, "slip_tolerance": 1e-12})
    cl = run.closed_loop
    assert cl.status is Status.FAILED and not run.passed
    assert len(cl.stretches) == 1 and cl.iterations["plans"] == 1
    assert "stretch 1 (plan 1)" in cl.message and "slip" in cl.message
    assert "ends at once" in cl.message
    # The verdict's own gates, over the whole run, fail on the same slip.
    assert not cl.gates.passed and cl.gates.slip_max > 1e-12
    assert any("slip" in b for b in cl.gates.brief)


def _approach(errors):
    return [PlanStart(e, 1.0, False) for e in errors]


def test_the_stall_rule_ends_a_cycle_and_a_divergence_but_not_a_contraction():
    window = 4
    contracting = _approach([1.0, 0.8, 0.85, 0.7, 0.72, 0.71, 0.6, 0.5])
    assert all(stalled(contracting[: i + 1], window) is None for i in range(len(contracting)))
    cycle = _approach([1.0, 0.5, 0.9, 0.6, 0.8, 0.55, 0.95])
    ended = [i for i in range(len(cycle)) if stalled(cycle[: i + 1], window) is not None]
    assert ended and ended[0] == window + 1  # 0.5 at plan 1, nothing below 0.45 in 4 plans after
    why = stalled(cycle[: window + 2], window)
    assert why is not None and "no progress in 4 plans" in why and "cycles or diverges" in why
    assert "error to the goal" in why
    diverging = _approach([0.1 * 1.2**i for i in range(8)])
    assert stalled(diverging[: window + 1], window) is not None
    # Progress by exactly the factor is progress; 0 switches the rule off.
    assert stalled(_approach([1.0] + [STALL_PROGRESS] * window), window) is None
    assert stalled(cycle, 0) is None


def test_the_receding_phase_is_judged_by_its_time_to_go_over_a_longer_window():
    window = 3
    long = RECEDING_WINDOW * window
    # The error to the goal rises along a minimum-time path while the time to go falls.
    falling = [PlanStart(0.5 + 0.1 * i, 3.0 - 0.2 * i, True) for i in range(10)]
    assert all(stalled(falling[: i + 1], window) is None for i in range(len(falling)))
    # One short outlier (another local optimum), then none shorter: ended after the long window.
    times = [3.0, 2.8, 1.0] + [1.8 + 0.1 * (i % 3) for i in range(long + 2)]
    stuck = [PlanStart(1.0, t, True) for t in times]  # the error level
    ended = [i for i in range(len(stuck)) if stalled(stuck[: i + 1], window) is not None]
    assert ended and ended[0] == 2 + long
    why = stalled(stuck[: 3 + long], window)
    assert why is not None and "planned time to the goal" in why and f"in {long} plans" in why
    # Under a wrong model the time to go may stay level while the error falls: progress.
    level = [PlanStart(1.5 * 0.95**i, 2.0 + 0.1 * (i % 2), True) for i in range(12)]
    assert all(stalled(level[: i + 1], window) is None for i in range(len(level)))
    # A phase is judged on its own plans: the final approach starts afresh.
    switched = stuck + _approach([0.02, 0.01])
    assert stalled(switched, window) is None


def test_a_final_approach_at_the_estimates_noise_floor_is_not_stalled():
    """On the filter the estimated error hovers near the goal until one estimate falls within the
    goal test: within ``floor`` (the verdict's bar) that is not a stall; above it, it is."""
    hovering = _approach([0.02, 0.0005] + [0.0008, 0.0025, 0.0012, 0.0019] * 3)
    assert stalled(hovering, 10) is not None  # never below 0.9 × 0.0005 again
    assert stalled(hovering, 10, floor=0.003) is None
    above = _approach([0.02, 0.005] + [0.008, 0.025, 0.012, 0.019] * 3)
    assert stalled(above, 10, floor=0.003) is not None  # every recent plan began above it
