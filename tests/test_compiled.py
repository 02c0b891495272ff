"""CasADi solvers on compiled functions (sphere_rotors.compiled): the same solution as on CasADi's
virtual machine, a library cached on disk and loaded by the next build, and a silent fallback
to the uncompiled solver without a compiler, with a failing one and with a damaged library."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from sphere_rotors import compiled
from sphere_rotors.io.scenario_files import load_scenario
from sphere_rotors.planning.optimal import replan as rp
from sphere_rotors.simulation.pipeline import robot_for

needs_compiler = pytest.mark.skipif(compiled.compiler() is None, reason="no C compiler")
OPTS = {"print_time": 0, "expand": True, "ipopt": {"print_level": 0, "sb": "yes", "tol": 1e-12}}


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A cache folder of the test's own, and a fresh record of builds."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.delenv(compiled.SWITCH, raising=False)
    monkeypatch.setattr(compiled, "BUILDS", {})
    return tmp_path / "sphere_rotors" / "casadi"


def small_nlp():
    """Rosenbrock's function on a disc, with a parameter: its optimum is not at a bound."""
    x, p = ca.MX.sym("x", 2), ca.MX.sym("p")
    f = (1 - x[0]) ** 2 + p * (x[1] - x[0] ** 2) ** 2
    return {"x": x, "p": p, "f": f, "g": ca.sumsqr(x)}


def solve(solver):
    out = solver(x0=[-0.5, 0.5], p=100.0, lbg=-np.inf, ubg=0.8)
    return np.asarray(out["x"]).ravel(), solver.stats()


def is_compiled(solver) -> bool:
    return solver.get_function("nlp_hess_l").class_name() == "External"


@needs_compiler
def test_the_compiled_solver_finds_the_uncompiled_solution_and_its_library_is_cached(cache):
    plain = ca.nlpsol("plain", "ipopt", small_nlp(), OPTS)
    fast = compiled.compiled_nlpsol("small", "ipopt", small_nlp(), OPTS)
    assert is_compiled(fast) and not is_compiled(plain)
    (x_plain, s_plain), (x_fast, s_fast) = solve(plain), solve(fast)
    assert s_fast["success"] and s_fast["iter_count"] == s_plain["iter_count"]
    np.testing.assert_allclose(x_fast, x_plain, rtol=0, atol=1e-12)
    # the disc is active (to IPOPT's bound relaxation, 1e-8 relative)
    assert abs(float(ca.sumsqr(ca.DM(x_fast))) - 0.8) < 2e-8
    first = compiled.BUILDS["small"]
    assert not first.cached and first.seconds > 0 and first.library.startswith(str(cache))
    compiled.BUILDS.clear()
    again = compiled.compiled_nlpsol("small", "ipopt", small_nlp(), OPTS)
    assert is_compiled(again) and compiled.BUILDS["small"] == compiled.Build(first.library, 0, True)


@pytest.mark.parametrize("how", ["no compiler", "switched off", "compiler fails"])
def test_without_a_working_compiler_the_solver_is_the_uncompiled_one(
    how, monkeypatch, capfd, cache
):
    if how == "no compiler":
        monkeypatch.setattr(compiled.shutil, "which", lambda _cmd: None)
        assert compiled.compiler() is None
    elif how == "switched off":
        monkeypatch.setenv(compiled.SWITCH, "0")
    else:
        monkeypatch.setenv("CC", "false")  # exits 1 whatever it is given
    solver = compiled.compiled_nlpsol("small", "ipopt", small_nlp(), OPTS)
    x, stats = solve(solver)
    assert not is_compiled(solver) and stats["success"]
    np.testing.assert_allclose(x, solve(ca.nlpsol("plain", "ipopt", small_nlp(), OPTS))[0],
                               rtol=0, atol=0)  # fmt: skip
    assert compiled.BUILDS == {} and not list(cache.glob("*.so"))
    assert capfd.readouterr() == ("", "")  # silent


@needs_compiler
def test_a_damaged_library_is_not_used_and_is_removed(cache):
    compiled.compiled_nlpsol("small", "ipopt", small_nlp(), OPTS)
    (lib,) = cache.glob("*.so")
    lib.write_bytes(b"not a shared library")
    solver = compiled.compiled_nlpsol("small2", "ipopt", small_nlp(), OPTS)
    assert not is_compiled(solver) and solve(solver)[1]["success"]
    assert not lib.exists()


@needs_compiler
@pytest.mark.parametrize("solver", ["ipopt", "fatrop"])
def test_a_compiled_replan_is_the_uncompiled_one(solver):
    """One warm re-plan from a moving state, compiled and not (4 stages: a small library,
    compiled once per machine into the user's cache, 10-30 s)."""
    robot = robot_for(load_scenario("paper_k2.5"))
    p, lim = robot.planner_params, robot.time_limits()
    start, goal = (0.0, 0.0, 0.3, 0.2, 0.1), (0.0,) * 5
    out = {}
    for on in (False, True):
        opts = rp.ReplanOptions(solver=solver, intervals=4, compiled=on)
        first = rp.replan(start, (0.0, 0.0), goal, p, lim, opts)
        assert first.converged, first.message
        t = 0.3 * first.duration
        plan = rp.plan_of(first, p, lim)[0]
        x = plan.state(np.array([t]))[0] + 1e-3
        q = plan.rotor_speeds(np.array([t]), p.c)[0] + np.array([0.5, -0.4])
        guess = rp.shifted_guess(first, t, x, q)
        out[on] = rp.replan(x, q, goal, p, lim, opts, guess=guess)
        assert out[on].converged, out[on].message
    assert is_compiled(rp._solver(4, solver, True, rp.MAX_ITERATIONS, math.inf, 1e-6, True))
    assert out[True].iterations == out[False].iterations
    np.testing.assert_allclose(out[True].guess.w, out[False].guess.w, rtol=0, atol=1e-9)
    assert abs(out[True].duration - out[False].duration) <= 1e-10


@needs_compiler
@pytest.mark.parametrize("solver", rp.SOLVERS)
def test_every_replan_solver_is_built_on_compiled_functions(solver):
    """Each plugin needs its own set of functions (IPOPT's L-BFGS no Hessian, sqpmethod ``nlp_fg``
    and ``nlp_jac_fg``): all of them compiled."""
    built = rp._solver(4, solver, True, rp.MAX_ITERATIONS, math.inf, 1e-6, True)
    kinds = {f: built.get_function(f).class_name() for f in built.get_function()}
    assert "nlp_hess_l" in kinds or solver == "ipopt-lbfgs"
    assert set(kinds.values()) == {"External"}, kinds
