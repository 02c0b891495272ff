"""Guesses solved ahead in forked processes (``planning.optimal.speculation``): the optimiser's
answer is the one it gives solving its guesses one after another."""

from __future__ import annotations

import contextlib
import os
import select
import signal
import sys
import threading
import time

import numpy as np
import pytest

from sphere_rotors.cli import main
from sphere_rotors.planning.optimal import motion, speculation
from sphere_rotors.planning.optimal.motion import plan_fastest
from sphere_rotors.planning.optimal.speculation import WORKERS_ENV, plan_workers, solved_in_order
from sphere_rotors.planning.optimal.transcription import Solution
from sphere_rotors.simulation.robot import build_robot

from .support import CRUISE_PAIR_K10, L100_K10_11

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="forks")


def _solution(x: int) -> Solution:
    return Solution(x % 3 == 0, f"s{x}", x, 0.0, np.full((2, 8), float(x)), np.zeros((1, 2)),
                    (1.0, 1.0), 0.0, float(x))  # fmt: skip


def _fields(sol: Solution) -> tuple:
    return sol.success, sol.status, sol.iterations, sol.nodes.tolist(), sol.objective


@pytest.fixture
def forks(monkeypatch):
    """The pids of the forked solves; every guess solved ahead at once (no wait)."""
    monkeypatch.setattr(speculation, "AHEAD_AFTER", 0.0)
    pids: list[int] = []
    real = speculation._fork

    def recording(*args):
        child = real(*args)
        pids.append(child.pid)
        return child

    monkeypatch.setattr(speculation, "_fork", recording)
    return pids


def _reaped(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_solutions_come_in_order_whichever_finishes_first(forks):
    def solve(x):  # the later guesses finish first
        time.sleep(0.02 * (6 - x))
        return _solution(x)

    got = list(solved_in_order(range(1, 6), solve, workers=3))
    assert [item for item, _ in got] == [1, 2, 3, 4, 5]
    assert [_fields(s) for _, s in got] == [_fields(_solution(x)) for x in range(1, 6)]
    assert len(forks) == 4 and all(map(_reaped, forks))  # the first is solved here


def test_a_child_that_dies_is_solved_again_here(forks):
    parent = os.getpid()

    def solve(x):
        if os.getpid() != parent and x == 2:
            os._exit(3)
        return _solution(x)

    got = list(solved_in_order(range(1, 4), solve, workers=2))
    assert [s.status for _, s in got] == ["s1", "s2", "s3"]
    assert all(map(_reaped, forks))


def test_closing_stops_the_guesses_solved_ahead(forks):
    parent = os.getpid()

    def solve(x):
        if os.getpid() != parent:
            time.sleep(60)  # a guess solved ahead that is not needed
        return _solution(x)

    gen = solved_in_order(range(1, 10), solve, workers=2)
    item, _ = next(gen)
    assert item == 1 and len(forks) == 1 and not _reaped(forks[0])
    gen.close()
    assert _reaped(forks[0])


def test_the_worker_count_comes_from_the_environment(monkeypatch):
    monkeypatch.setenv(WORKERS_ENV, "1")
    assert plan_workers() == 1
    monkeypatch.setenv(WORKERS_ENV, "3")
    assert plan_workers() == 3
    for bad in ("0", "9", "two", "1.5"):
        monkeypatch.setenv(WORKERS_ENV, bad)
        with pytest.raises(ValueError, match=WORKERS_ENV):
            plan_workers()
    monkeypatch.delenv(WORKERS_ENV)
    linux = sys.platform.startswith("linux")
    assert plan_workers() == (min(2, len(os.sched_getaffinity(0))) if linux else 1)
    seen = []  # a thread (a Dask worker's pool) solves in its own process
    monkeypatch.setenv(WORKERS_ENV, "2")
    t = threading.Thread(target=lambda: seen.append(plan_workers()))
    t.start()
    t.join()
    assert seen == [1]


def test_a_bad_worker_count_is_refused_on_the_command_line(monkeypatch, capsys):
    monkeypatch.setenv(WORKERS_ENV, "many")
    code = main(["plan", "--start", "0.2,0,0,0,0", "--goal", "0,0,0,0,0.5"])
    err = capsys.readouterr().err
    assert code == 2 and WORKERS_ENV in err and "Traceback" not in err


@pytest.mark.slow
def test_a_plan_solved_ahead_is_the_plan_solved_one_after_another(monkeypatch, forks):
    """bench_motion's L100_k10_11 (seed 16): the first guess fails (250 iterations) and the
    second converges. Solved ahead (the second in a forked process, every guess started at
    once) and one after another, the plans are the same to the bit."""
    robot = build_robot(k=10.0)
    args = (*L100_K10_11, robot.planner_params, robot.time_limits())
    monkeypatch.setenv(WORKERS_ENV, "2")
    ahead = plan_fastest(*args)
    assert ahead.starts == 2 and len(forks) >= 1  # the second guess (at least) was forked
    monkeypatch.setenv(WORKERS_ENV, "1")
    here = plan_fastest(*args)
    assert ahead.to_dict(clock=False) == here.to_dict(clock=False)
    t = np.linspace(0.0, here.plan.duration, 200)
    a, b = ahead.plan.sample(t), here.plan.sample(t)
    assert np.array_equal(a.state, b.state) and np.array_equal(a.rotor_speeds, b.rotor_speeds)
    assert all(map(_reaped, forks))


def test_the_guesses_reach_the_caller_in_order_when_solved_ahead(monkeypatch, forks):
    """Every guess fails at once (a spy for IPOPT): with the guesses forked off, the caller
    still sees all of them, in the order of ``posing.guess_rounds``."""
    order = []
    real_finish = motion.finish

    def failing(n, boundary, scaling, seed, **kw):
        return Solution(False, "spied", 0, 0.0, seed[0], seed[2], (1.0, 1.0), 0.0, np.nan)

    def finish(problem, sol, limits):
        order.append((problem.turns, sol.nodes[problem.n, :4].tolist()))
        return real_finish(problem, sol, limits)

    monkeypatch.setattr(motion, "solve", failing)
    monkeypatch.setattr(motion, "finish", finish)
    robot = build_robot(k=10.0)
    args = (*CRUISE_PAIR_K10, robot.planner_params, robot.time_limits())
    monkeypatch.setenv(WORKERS_ENV, "2")
    plan_fastest(*args)
    ahead = list(order)
    order.clear()
    monkeypatch.setenv(WORKERS_ENV, "1")
    res = plan_fastest(*args)
    assert res.method == "steering" and "spied" in res.message
    assert len(ahead) == 2 + 4 * 4 and ahead == order and len(forks) == len(ahead) - 1


def test_a_waiting_child_exits_when_the_parent_s_pipe_closes_despite_a_sibling():
    """A guess waiting to start exits when its pipe from the parent closes (as when the parent
    dies), even with a sibling forked after it: the sibling does not hold that pipe open."""
    waiting = speculation._fork(_solution, 1, 60.0)
    sibling = speculation._fork(lambda x: time.sleep(60) or _solution(x), 2, 0.0, [waiting])
    try:
        os.close(waiting.go)  # what the parent's death does to it
        ready, _, _ = select.select([waiting.fd], [], [], 10.0)
        assert ready and os.read(waiting.fd, 1) == b""  # it exited without a solution
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.kill(waiting.pid, signal.SIGKILL)
        os.close(waiting.fd)
        os.waitpid(waiting.pid, 0)
        sibling.stop()


def test_descriptors_beyond_1024_are_waited_on(forks):
    """A process with many files open (a campaign, a notebook) hands out pipe descriptors above
    ``select``'s limit of 1024: the guesses are still solved ahead (``poll``)."""
    import resource

    soft, _ = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft < 1200:
        pytest.skip(f"needs 1200 open files (limit {soft})")
    held = [os.dup(0) for _ in range(1100)]
    try:
        got = list(solved_in_order(range(1, 4), _solution, workers=2))
        assert [s.status for _, s in got] == ["s1", "s2", "s3"] and len(forks) == 2
    finally:
        for fd in held:
            os.close(fd)
