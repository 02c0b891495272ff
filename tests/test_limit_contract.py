"""The contract of the limit classes (planning.timing.limits): each gives TOPP-RA its rows and the
minimum-time NLP its bound, and the NLP's ``Scaling`` is made of those bounds only, so a limit is
declared once and both planners respect the same one."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sphere_rotors.planning.optimal.posing import scaling_of
from sphere_rotors.planning.params import ParameterError
from sphere_rotors.planning.timing import CONE_FACETS, PathRates
from sphere_rotors.simulation.robot import build_robot

CHART_MARGIN = 0.1


@pytest.fixture(scope="module")
def robot():
    return build_robot()


def _rates(w: np.ndarray, body: np.ndarray | None = None) -> PathRates:
    """One side's rates at len(w) grid points: shell rates ``w``, rotor pair rates ``body``."""
    n = len(w)
    body = np.zeros((n, 2)) if body is None else body
    return PathRates(q=np.zeros((n, 2)), w=w, body=body)


def test_the_nlp_scaling_follows_each_limit_class(robot):
    """Doubling one limit's margin changes only the Scaling fields made of that limit, by the
    factor its physics says (a second formula for the bound would not follow)."""
    limits, params = robot.time_limits(), robot.planner_params
    base = scaling_of(params, limits, CHART_MARGIN)
    expected = {  # field: factor when the limit's margin doubles
        "friction": {"roll_accel": 2.0},
        "speed": {"rate": 2.0, "accel": 0.5},
        "torque": {"accel": 2.0, "inv_torque": 0.5},
    }
    for name, factors in expected.items():
        lim = getattr(limits, name)
        doubled = replace(limits, **{name: replace(lim, margin=2.0 * lim.margin)})
        sc = scaling_of(params, doubled, CHART_MARGIN)
        for field in ("k", "rate", "accel", "roll_accel", "inv_torque", "chart_cos2", "turn"):
            want = factors.get(field, 1.0) * getattr(base, field)
            assert getattr(sc, field) == pytest.approx(want, rel=1e-14), (name, field)


def test_the_nlp_friction_disc_is_inscribed_in_the_toppra_polygon(robot):
    """An angular acceleration |ω̇_h| = roll_accel in any direction satisfies every facet of the
    cone's rows, and touches the facets at their normals: the NLP's plans fit TOPP-RA's cone."""
    cone, R = robot.time_limits().friction, robot.planner_params.R
    assert R == cone.R  # the shipped robot plans with its own radius
    ang = np.linspace(0.0, 2 * math.pi, 16 * CONE_FACETS, endpoint=False)
    wd = cone.roll_accel(R) * np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], -1)
    a, b, g = cone.rows(_rates(wd), _rates(np.zeros_like(wd)))
    slack = (g - a).min(axis=1)  # per direction, the tightest facet (s̈ = 1, ṡ² = 0)
    assert slack.min() >= -1e-12 * g.max()
    assert slack.min() <= 1e-12 * g.max()  # touches: no margin is lost between the two
    assert np.all(b == 0.0)


def test_the_nlp_acceleration_unit_is_the_torque_rows_bound(robot):
    """A0 (the NLP's unit of rotor acceleration) on one pair is exactly the torque rows' bound."""
    torque = robot.time_limits().torque
    for i in range(2):
        body = np.zeros((1, 2))
        body[0, i] = torque.accel
        a, _b, g = torque.rows(_rates(np.zeros((1, 3)), body), _rates(np.zeros((1, 3))))
        assert a.max() == pytest.approx(g.max(), rel=1e-14)


def test_the_nlp_speed_unit_is_the_speed_limit(robot):
    """q̇max of the NLP (Scaling.rate / c) bounds ṡ² of TOPP-RA for a path of unit rotor rate."""
    limits, params = robot.time_limits(), robot.planner_params
    qmax = scaling_of(params, limits, CHART_MARGIN).rate / params.c
    rates = PathRates(q=np.array([[[1.0, 0.0]], [[0.0, -1.0]]]), w=np.zeros((2, 1, 3)),
                      body=np.zeros((2, 1, 2)))  # fmt: skip
    assert math.sqrt(limits.speed.squared_speed_bound(rates)[0]) == pytest.approx(qmax, rel=1e-14)


@pytest.mark.parametrize("Jr", [None, 0.0])
def test_the_nlp_needs_a_rotor_inertia(robot, Jr):
    limits = robot.time_limits()
    limits = replace(limits, torque=replace(limits.torque, Jr=Jr))
    with pytest.raises(ParameterError, match="Jr"):
        scaling_of(robot.planner_params, limits, CHART_MARGIN)
