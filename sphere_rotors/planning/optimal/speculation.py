"""Guesses solved ahead, in forked processes: the optimiser's result, sooner.

:func:`~sphere_rotors.planning.optimal.motion.plan_fastest` tries its guesses one after another
and keeps the first that gives a plan. Most first guesses converge (median 63 IPOPT iterations,
90 % within 128 on the 1160 solves of ``scripts/study_guesses.py --pairs 12 --guesses 8``), but
one that fails costs IPOPT's whole iteration cap (250 iterations, about 1.2 s), and a pair whose
first two guesses fail took 2.2-2.8 s. :func:`solved_in_order` therefore solves the first guess
here and starts the next one in a second process once the first has run :data:`AHEAD_AFTER`
seconds without an answer; after a failed guess, the next ones run in forked processes, each
started when the one before it has run :data:`AHEAD_AFTER` seconds.

The answer does not depend on it. Solutions are handed over in the guesses' order, each exactly
as this process would compute it (a forked child runs the same IPOPT on a copy of this process,
and sends back the :class:`~sphere_rotors.planning.optimal.transcription.Solution`), and the
caller still takes the first that gives a plan; a guess solved ahead and not needed is stopped.
A child that dies or sends nothing is solved again here. Only the wall time changes. If this
process is killed, a child still waiting to start exits at once (its pipe from here closes) and
one solving exits when its solve ends (at most IPOPT's iteration cap, about 1.3 s).

Interrupts: a child takes SIGINT and SIGTERM with the default action (it dies at once); one
that died of either (a Ctrl-C reaches the whole process group) stops the plan here with
``KeyboardInterrupt``, as the signal in this process does, and every child is then killed and
reaped before it propagates. The signals are held while a child is forked and registered, so
that none can be left untracked.

Used only where forking is safe and useful: with ``fork`` (POSIX), from the main thread (a Dask
worker plans in a thread of its pool, whose other threads run other cases: it plans one guess
after another), with two CPUs or more, and by default on Linux only (macOS's system libraries
are not fork-safe). The child needs no lock another thread may hold (a viewer's, a BLAS
pool's): it runs IPOPT, pickles the solution and writes it to a pipe. The environment variable
:data:`WORKERS_ENV` sets the number of solves at a time: ``1`` is one after another in this
process.
"""

from __future__ import annotations

import contextlib
import gc
import math
import os
import pickle
import select
import signal
import sys
import threading
import time
import warnings
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import TypeVar

from ...interrupts import STOP_SIGNALS
from .transcription import Solution

#: Environment variable: processes solving guesses at a time (1-8; default on Linux one per CPU,
#: at most 2, elsewhere 1).
WORKERS_ENV = "SPHERE_ROTORS_PLAN_WORKERS"
#: Seconds a guess runs alone before the next one is started beside it. A converging first guess
#: takes a median 0.3 s; waiting this long keeps the second process idle on most plans (it is
#: forked at once and waits: a fork costs about 5 ms here, the copied pages as much again).
AHEAD_AFTER = 0.5
_MAX_WORKERS = 8

T = TypeVar("T")


def plan_workers() -> int:
    """Processes that may solve guesses at a time (:data:`WORKERS_ENV`, else on Linux one per
    CPU, at most 2, elsewhere 1; 1 where forking is unavailable or unsafe: no ``os.fork``, not
    the main thread).

    Raises
    ------
    ValueError
        When :data:`WORKERS_ENV` is set to anything but an integer from 1 to 8.
    """
    raw = os.environ.get(WORKERS_ENV, "").strip()
    if raw:
        try:
            n = int(raw)
        except ValueError:
            n = 0
        if not 1 <= n <= _MAX_WORKERS:
            raise ValueError(f"{WORKERS_ENV}={raw!r}: expected an integer from 1 to "
                             f"{_MAX_WORKERS} (processes solving guesses at a time)")  # fmt: skip
    elif sys.platform.startswith("linux"):
        n = min(2, len(os.sched_getaffinity(0)))
    else:  # macOS's system libraries (Accelerate, the Objective-C runtime) do not survive a fork
        n = 1
    if not hasattr(os, "fork") or threading.current_thread() is not threading.main_thread():
        return 1
    return n


@dataclass
class _Child:
    """A guess solved in a forked process: it waits until ``start_at`` (or a byte on its
    ``go`` pipe), solves, writes the pickled solution to ``fd`` and exits."""

    pid: int
    fd: int
    go: int
    start_at: float
    data: list[bytes] = field(default_factory=list)
    done: bool = False
    closed: bool = False

    def start_now(self) -> None:
        """Wake the child if it is still waiting."""
        if self.start_at > time.perf_counter():
            self.start_at = time.perf_counter()
            try:
                os.write(self.go, b"g")
            except OSError:  # it has exited already
                pass

    def read(self) -> None:
        """Read what is there (the child writes its solution, then exits: EOF)."""
        chunk = os.read(self.fd, 1 << 16)
        if chunk:
            self.data.append(chunk)
        else:
            self.done = True

    def solution(self) -> Solution | None:
        """The child's solution once it has exited (None if it sent none).

        Raises
        ------
        KeyboardInterrupt
            When the child died of SIGINT or SIGTERM.
        """
        self._close()
        _, status = os.waitpid(self.pid, 0)
        if os.WIFSIGNALED(status) and os.WTERMSIG(status) in STOP_SIGNALS:
            raise KeyboardInterrupt
        try:
            sol = pickle.loads(b"".join(self.data))
        except Exception:  # a child that died mid-write: solved again by the caller
            return None
        return sol if isinstance(sol, Solution) else None

    def _close(self) -> None:
        if not self.closed:
            os.close(self.fd)
            os.close(self.go)
            self.closed = True

    def stop(self) -> None:
        self._close()
        try:
            os.kill(self.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        os.waitpid(self.pid, 0)


def _readable(fds: list[int], timeout: float | None) -> set[int]:
    """The ``fds`` with data or EOF to read, waiting up to ``timeout`` seconds (None: until one
    has). ``poll``, not ``select``: a process with many files open (a campaign, a notebook) may
    hand out descriptors beyond ``select``'s limit of 1024."""
    poller = select.poll()
    for fd in fds:
        poller.register(fd, select.POLLIN)
    ms = None if timeout is None else max(0, math.ceil(1000.0 * timeout))
    return {fd for fd, _ in poller.poll(ms)}


@contextlib.contextmanager
def _signals_held() -> Iterator[set[int | signal.Signals]]:
    """SIGINT and SIGTERM held (blocked, delivered on exit) in the block; yields the mask to
    restore (a forked child restores it itself)."""
    old = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        yield old
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _fork(
    solve: Callable[[T], Solution],
    item: T,
    delay: float,
    siblings: Iterable[_Child] = (),
    mask: Iterable[int | signal.Signals] | None = None,
) -> _Child:
    """A child solving ``item`` after ``delay`` seconds. Called with the stop signals held
    (:func:`_signals_held`), the child restores ``mask`` once it takes them by default."""
    r, w = os.pipe()
    go_r, go_w = os.pipe()
    with warnings.catch_warnings():
        # Python 3.12 warns of forking a process with threads: see the module notes.
        warnings.simplefilter("ignore", DeprecationWarning)
        pid = os.fork()
    if pid == 0:  # the child: wait, solve, send; exit without the parent's exit handlers
        try:
            gc.disable()  # a collection would write to every object: copies of the whole heap
            os.close(r)
            os.close(go_w)
            # The siblings' pipe ends this process holds: closed, so that a sibling waiting to
            # start sees EOF when the parent dies, not only when this one exits too.
            for c in siblings:
                if not c.closed:
                    os.close(c.fd)
                    os.close(c.go)
            for s in STOP_SIGNALS:
                signal.signal(s, signal.SIG_DFL)
            if mask is not None:  # a signal held meanwhile ends it here
                signal.pthread_sigmask(signal.SIG_SETMASK, mask)
            if delay > 0:
                if _readable([go_r], delay) and not os.read(go_r, 1):  # EOF: the parent is gone
                    return
            data = pickle.dumps(solve(item), protocol=pickle.HIGHEST_PROTOCOL)
            view = memoryview(data)
            while view:
                view = view[os.write(w, view) :]
        finally:
            os._exit(0)
    os.close(w)
    os.close(go_r)
    return _Child(pid, r, go_w, time.perf_counter() + delay)


def solved_in_order(
    items: Iterable[T], solve: Callable[[T], Solution], workers: int
) -> Iterator[tuple[T, Solution]]:
    """``(item, solve(item))`` for each item in order, the later ones solved ahead.

    Parameters
    ----------
    items : iterable
        The guesses, in the order they are tried (read lazily: one is built when it is forked
        off or solved).
    solve : callable
        A deterministic solve of one item.
    workers : int
        Solves at a time (:func:`plan_workers`); 1 solves each here when asked for.

    Yields
    ------
    (item, Solution)
        In the order of ``items``, each the solution ``solve(item)`` gives in this process. The
        caller stops when it has what it needs; closing the generator (``contextlib.closing``)
        stops the guesses solved ahead.
    """
    source = iter(items)
    if workers <= 1:
        for item in source:
            yield item, solve(item)
        return
    running: deque[tuple[T, _Child]] = deque()

    def start(item: T, delay: float) -> None:
        with _signals_held() as mask:  # a signal now is taken once the child is registered
            running.append((item, _fork(solve, item, delay, [c for _, c in running], mask)))

    try:
        first = next(source, None)
        if first is None:
            return
        second = next(source, None)
        if second is not None:  # waits AHEAD_AFTER, then runs beside the first
            start(second, AHEAD_AFTER)
        yield first, solve(first)  # here: most plans need no other guess
        exhausted = False
        while True:
            if not running:
                item = next(source, None)
                if item is None:
                    return
                start(item, 0.0)
            head_item, head = running[0]
            head.start_now()
            while not head.done:
                more = not exhausted and len(running) < workers
                # The next starts AHEAD_AFTER after the last one started.
                wait = max(0.0, running[-1][1].start_at + AHEAD_AFTER - time.perf_counter())
                ready = _readable([c.fd for _, c in running if not c.done], wait if more else None)
                for _, c in running:
                    if c.fd in ready:
                        c.read()
                if not ready and more:
                    item = next(source, None)
                    exhausted = item is None
                    if not exhausted:
                        start(item, 0.0)
            running.popleft()
            sol = head.solution()
            yield head_item, sol if sol is not None else solve(head_item)
    finally:
        for _, c in running:
            c.stop()
