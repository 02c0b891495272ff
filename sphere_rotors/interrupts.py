"""Interrupts: SIGINT and SIGTERM stop a run, and no compiled solver swallows them.

The command line runs every subcommand under :func:`stopping_on_signals`: the first SIGINT or
SIGTERM raises ``KeyboardInterrupt`` where the program is (exit 130, "interrupted"), and marks
the run stopped (:func:`stop_requested`), so that an output folder refuses to commit
(:func:`raise_if_stopped`) even if a library swallowed the exception; later signals are only
noted, so that the clean-up (staging folders removed, viewers, workers and forked guesses
stopped) runs to its end. Before that, while the program starts (a second of imports: numpy,
SciPy, the package; MuJoCo comes later, under the command's handlers),
:func:`exit_at_once_while_starting` makes either signal end the program at once with the same
code and message: nothing has been started or written yet.

CasADi checks Python's signals during an IPOPT solve (``PyErr_CheckSignals``); a signal handler
that raises (Python's SIGINT handler raises ``KeyboardInterrupt``, the command line's SIGTERM
handler too) stops the solve at once, but CasADi catches the exception, and IPOPT returns the
status ``NonIpopt_Exception_Thrown`` as if the guess had failed: the planner would take the next
guess and finish with a different plan. :func:`solve_interruptibly` runs a solver call with the
handlers of SIGINT and SIGTERM wrapped so that the exception they raise is kept, and raises it
again once the call returns. Every compiled solver the project calls goes through it, and it
makes no assumption on what the solver does with the exception (measured with CasADi 3.8 on a
small NLP, tests/test_interrupts.py): IPOPT stops and returns ``NonIpopt_Exception_Thrown``;
``sqpmethod`` stops and raises a ``RuntimeError`` naming ``KeyboardInterrupt``; FATROP takes it
for a failed evaluation and solves on to its own end (2 s more on the 300-stage test problem,
35 s on a 3000-stage one).
So, in the command line's process (:func:`stopping_on_signals` with ``program``), a watchdog
thread learns of every stop signal from the interpreter's wake-up file descriptor (written by
the C-level handler even while the solver holds the main thread and runs no Python handler) and,
when a solver call in progress has not returned :data:`STOP_GRACE` seconds after the signal,
ends the process as SIGKILL would, but with :data:`EXIT_INTERRUPTED` and "interrupted", the
processes it started killed first and the staging folders in progress removed
(:func:`removed_if_ended`).
"""

from __future__ import annotations

import contextlib
import itertools
import os
import shutil
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

R = TypeVar("R")

#: The signals that stop a run.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: The exit code of an interrupted command (128 + SIGINT, what a shell reports for Ctrl-C).
EXIT_INTERRUPTED = 130

#: How long a solver call may go on after a stop signal before the command line's process ends
#: itself (s): IPOPT and sqpmethod return within a millisecond of it, FATROP solves on.
STOP_GRACE = 0.5

#: The stop signals received under :func:`stopping_on_signals` (empty: none).
_received: list[int] = []


#: How the program is started: the console script, or ``python -m sphere_rotors``.
PROGRAM_NAMES = ("sphere-rotors", "sphere-rotors.exe", "sphere-rotors-script.py")


def _started_as_the_program() -> bool:
    """Whether this interpreter runs the command line (and is importing the package for it)."""
    if sys.argv and os.path.basename(sys.argv[0]) in PROGRAM_NAMES:
        return True
    argv = list(getattr(sys, "orig_argv", ()))  # while ``-m`` locates the module, argv[0] is "-m"
    return any(a == "-m" and b == "sphere_rotors" for a, b in itertools.pairwise(argv))


def _exit_now(signum: int, frame: Any) -> None:
    os.write(2, b"interrupted\n")
    os._exit(EXIT_INTERRUPTED)


def exit_at_once_while_starting() -> None:
    """When this interpreter was started as the command line, SIGINT and SIGTERM end it at once
    with :data:`EXIT_INTERRUPTED` and "interrupted" until the command installs its own handlers
    (:func:`stopping_on_signals`): called first thing by the package's ``__init__``. Anywhere
    else (a library user, a test) it does nothing."""
    if threading.current_thread() is not threading.main_thread() or not _started_as_the_program():
        return
    for s in STOP_SIGNALS:
        signal.signal(s, _exit_now)


def stop_requested() -> bool:
    """Whether a stop signal arrived while :func:`stopping_on_signals` was in force."""
    return bool(_received)


def raise_if_stopped() -> None:
    """Raise ``KeyboardInterrupt`` when a stop signal has arrived: called before a result is
    committed, so that nothing complete-looking is written after a signal."""
    if _received:
        raise KeyboardInterrupt


def stop_handled() -> None:
    """The signal received was the expected end of what ran (Ctrl-C ends ``--serve``), handled
    by catching its ``KeyboardInterrupt``: the command goes on and ends normally, and the next
    signal stops it again."""
    _received.clear()


def _note_only(signum: int, frame: Any) -> None:
    _received.append(signum)


def _stop(signum: int, frame: Any) -> None:
    first = not _received
    _received.append(signum)
    if first:
        raise KeyboardInterrupt


@contextlib.contextmanager
def stopping_on_signals(*, program: bool = False) -> Iterator[None]:
    """SIGINT and SIGTERM stop the block: the first raises ``KeyboardInterrupt``, later ones are
    noted only (see the module notes). On exit the previous handlers come back, except with
    ``program`` (the process ends after the block: its shutdown must not be interrupted either),
    where signals are noted only from then on, and where a solver call that goes on after a
    signal ends the process (the watchdog). Outside the main thread, nothing is installed.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.getsignal(s) for s in STOP_SIGNALS}
    _received.clear()
    for s in STOP_SIGNALS:
        signal.signal(s, _stop)
    if program:  # the process ends after the block: it may end itself (see the module notes)
        _start_watchdog()
    try:
        yield
    finally:
        for s, old in previous.items():
            signal.signal(s, _note_only if program else old)
        if not program:
            _received.clear()


@contextlib.contextmanager
def _kept_signal_exceptions() -> Iterator[list[BaseException]]:
    """While the block runs, the exception a Python handler of :data:`STOP_SIGNALS` raises is
    appended to the yielded list (and raised as before). Outside the main thread (where no
    handler runs) nothing is wrapped."""
    kept: list[BaseException] = []
    if threading.current_thread() is not threading.main_thread():
        yield kept
        return
    previous = {s: signal.getsignal(s) for s in STOP_SIGNALS}

    def wrap(old: Callable[[int, Any], Any]) -> Callable[[int, Any], Any]:
        def noted(signum: int, frame: Any) -> Any:
            try:
                return old(signum, frame)
            except BaseException as e:
                kept.append(e)
                raise

        return noted

    for s, old in previous.items():
        if callable(old):  # SIG_DFL ends the process by itself; SIG_IGN is the user's choice
            signal.signal(s, wrap(old))
    try:
        yield kept
    finally:
        for s, old in previous.items():
            if callable(old):
                signal.signal(s, old)


#: Solver calls in progress in the main thread (how deep, and the last one's number), changed
#: under the condition below.
_calls = {"depth": 0, "number": 0}
_calls_changed = threading.Condition()
#: The watchdog's wake-up pipe once started (the process's own: not started again in a fork).
_watchdog: dict[str, int] = {}
#: The folders the watchdog removes if it ends the process (staging folders of runs in progress).
_remove_if_ended: dict[int, str] = {}
_counter = itertools.count()


def removed_if_ended(path: str | os.PathLike[str]) -> Callable[[], None]:
    """Have ``path`` (a folder of partial results) removed if the watchdog ends the process;
    returns the function that cancels it (call it once the folder is committed or removed)."""
    key = next(_counter)
    _remove_if_ended[key] = os.fspath(path)

    def cancel() -> None:
        _remove_if_ended.pop(key, None)

    return cancel


def _descendants() -> list[int]:
    """The live processes started by this one, children first (Linux: ``/proc``; else none)."""
    parent_of: dict[int, int] = {}
    with contextlib.suppress(OSError):
        for entry in os.scandir("/proc"):
            if entry.name.isdigit():
                with contextlib.suppress(OSError, IndexError, ValueError):
                    with open(f"/proc/{entry.name}/stat", "rb") as f:
                        parent_of[int(entry.name)] = int(f.read().rsplit(b")", 1)[1].split()[1])
    found, frontier = [], [os.getpid()]
    while frontier:
        kids = [p for p, pp in parent_of.items() if pp in frontier and p not in found]
        found += kids
        frontier = kids
    return found


def _end_now() -> None:
    """End the process at once, as SIGKILL would, but with the interrupt's code and message: the
    processes it started are killed first (none may outlive it), and the partial folders
    registered (:func:`removed_if_ended`) removed."""
    for pid in _descendants():
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
    for path in list(_remove_if_ended.values()):
        shutil.rmtree(path, ignore_errors=True)
    with contextlib.suppress(OSError):
        os.write(2, b"interrupted\n")
    os._exit(EXIT_INTERRUPTED)


def _watch(fd: int) -> None:
    """The watchdog's loop: each stop signal read from the wake-up pipe gives the solver call in
    progress :data:`STOP_GRACE` seconds to return (see the module notes)."""
    while True:
        try:
            data = os.read(fd, 64)
        except InterruptedError:
            continue
        except OSError:
            return
        if not data:
            return
        if not any(b in STOP_SIGNALS for b in data):
            continue
        with _calls_changed:
            if not _calls["depth"]:
                continue  # the Python handler stops the run, in Python
            number = _calls["number"]
            if not _calls_changed.wait_for(
                lambda n=number: _calls["depth"] == 0 or _calls["number"] != n, STOP_GRACE
            ):
                _end_now()


def _start_watchdog() -> None:
    """Start the watchdog in this process (the main thread's), once."""
    if _watchdog.get("pid") == os.getpid():
        return
    r, w = os.pipe()
    os.set_blocking(w, False)
    try:
        signal.set_wakeup_fd(w, warn_on_full_buffer=False)
    except ValueError:  # not the main thread
        os.close(r)
        os.close(w)
        return
    _watchdog.update(pid=os.getpid(), read=r, write=w)
    threading.Thread(target=_watch, args=(r,), name="stop-watchdog", daemon=True).start()


@contextlib.contextmanager
def _a_solver_call() -> Iterator[None]:
    """The block is a solver call, watched (in the main thread only: no handler runs elsewhere)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    with _calls_changed:
        _calls["depth"] += 1
        _calls["number"] += 1
    try:
        yield
    finally:
        with _calls_changed:
            _calls["depth"] -= 1
            _calls_changed.notify_all()


def solve_interruptibly(solver: Callable[..., R], /, *args: Any, **kwargs: Any) -> R:
    """``solver(*args, **kwargs)``, raising again what a signal handler raised during the call.

    Use it for every call into a compiled solver (CasADi's ``nlpsol`` with any plugin, any
    CasADi ``Function``, and their construction): a Ctrl-C (``KeyboardInterrupt``) or the
    command line's SIGTERM stops the run instead of passing for a failed solve, whatever the
    solver does with the exception (returns a status, raises its own error, or solves on: then,
    in the command line, the watchdog ends the process :data:`STOP_GRACE` s after the signal).

    Raises
    ------
    KeyboardInterrupt (or whatever the handler raised)
        When SIGINT or SIGTERM arrived during the call; the solver's own result or error is
        dropped.
    """
    with _kept_signal_exceptions() as kept, _a_solver_call():
        try:
            out = solver(*args, **kwargs)
        except Exception:
            if kept:  # the solver's error is the signal's consequence
                raise kept[0] from None
            raise
    if kept:
        raise kept[0]
    return out
