"""The optional step cap (``max_step``) of the constant-η law: off by default (the paper's law), and
where set it makes far-apart goals converge that the constant-η law loses."""

from __future__ import annotations

import numpy as np
import pytest

from sphere_rotors.planning.params import ParameterError, RobotParams
from sphere_rotors.planning.planner import PlannerOptions, plan_motion
from sphere_rotors.planning.status import Status

PAPER_START = [0.0, 0.0, 3 * np.pi / 4, 2.0, 2.0]
ORIGIN = [0.0] * 5


def _random_pairs(n: int, seed: int = 1):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        s = np.r_[rng.uniform(-1.2, 1.2, 2), rng.uniform(-np.pi, np.pi), rng.uniform(-3, 3, 2)]
        g = np.r_[rng.uniform(-1.2, 1.2, 2), rng.uniform(-np.pi, np.pi), rng.uniform(-3, 3, 2)]
        yield s, g, float(rng.choice([2.5, 5.0, 10.0])), float(rng.uniform(0.2, 0.6))


def test_a_cap_above_every_step_changes_nothing():
    params = RobotParams(k=2.5)
    a = plan_motion(PAPER_START, ORIGIN, params, PlannerOptions(eta=0.6, eta_law="constant"))
    b = plan_motion(
        PAPER_START, ORIGIN, params, PlannerOptions(eta=0.6, max_step=10.0, eta_law="constant")
    )
    assert a.final_state == b.final_state
    assert [p.iterations for p in a.parts] == [p.iterations for p in b.parts]


def test_capped_steps_converge_where_constant_eta_diverges():
    statuses = {None: [], 1.0: []}
    for s, g, k, eta in _random_pairs(25):
        for cap in statuses:
            r = plan_motion(
                s, g, RobotParams(k=k), PlannerOptions(eta=eta, max_step=cap, eta_law="constant")
            )
            statuses[cap].append(r.status)
            if cap is not None:
                assert r.converged, (s, g, k, eta, r.message)
                assert r.errors[2] < r.options.tol
    # Measured with seed 1: 3 of 25 diverge without the cap, none with it.
    assert statuses[None].count(Status.DIVERGED) >= 1


def test_cap_limits_the_subgoal_distance():
    r = plan_motion(
        [0, 0, 0, 6.0, 0],
        ORIGIN,
        RobotParams(k=5.0),
        PlannerOptions(eta=0.6, max_step=0.5, eta_law="constant"),
    )
    logs = r.parts[2].steering.iterations
    for log in logs:
        step = np.hypot(log.subgoal[0] - log.start_state[3], log.subgoal[1] - log.start_state[4])
        assert step <= 0.5 + 1e-12


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan")])
def test_bad_cap_is_rejected(bad):
    with pytest.raises(ParameterError, match="max_step"):
        PlannerOptions(max_step=bad)
