"""``python -m sphere_rotors ARGS`` as a real child process, without paying its start-up.

A fresh interpreter spends 1.2-1.6 s importing numpy, SciPy, MuJoCo, Rerun and the package
before a command does anything, and the reliability tests run dozens of commands. Here one
server process per test worker imports them once (it starts nothing; the only other threads are
the libraries' own: OpenBLAS's pool, pyarrow's jemalloc, Rerun's runtime) and forks a copy of
itself per command: the command runs in its own process (own pid, exit code, standard streams,
working folder, environment and signal dispositions of a fresh ``python``), as before, but from
a warm interpreter.

What a fork cannot give is an environment read at import time; a request whose environment
differs from the server's in such a variable (:data:`IMPORT_TIME_VARIABLES`) runs in a fresh
interpreter instead (:func:`run_module`), and so does everything when ``SPHERE_ROTORS_TEST_FORK=0``.
"""

from __future__ import annotations

import atexit
import os
import pickle
import runpy
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import traceback
from collections.abc import Mapping, Sequence

#: Read when a module is imported (the GL backend, BLAS thread pools, Python's own start-up,
#: Rerun's batcher): a forked command would run with the server's values.
IMPORT_TIME_VARIABLES = ("MUJOCO_GL", "PYOPENGL_PLATFORM", "OPENBLAS_NUM_THREADS",
                         "OMP_NUM_THREADS", "MKL_NUM_THREADS", "PYTHONPATH", "PYTHONHASHSEED",
                         "PYTHONWARNINGS", "PYTHONDONTWRITEBYTECODE", "RERUN_FLUSH_TICK_SECS",
                         "RERUN_FLUSH_NUM_BYTES", "MPLBACKEND")  # fmt: skip
#: Commands that start Rerun's servers or viewer run in a fresh interpreter: Rerun starts its
#: async runtime's threads when imported, and a fork keeps only the forking thread (files are
#: written without that runtime; its servers need it).
FRESH_ARGUMENTS = frozenset({"--serve", "--spawn", "view"})
#: What the server imports before it forks (what ``python -m sphere_rotors`` imports for its
#: commands; anything else a command needs is imported in its own process, as usual).
PRELOAD = ("sphere_rotors.cli", "sphere_rotors.app.play", "sphere_rotors.batch.engine",
           "sphere_rotors.batch.store", "mujoco", "rerun", "pyarrow.parquet", "scipy.optimize",
           "scipy.integrate", "scipy.stats", "toppra", "matplotlib.pyplot")  # fmt: skip

_HEADER = struct.Struct("!I")


def _send(sock: socket.socket, obj: object, fds: Sequence[int] = ()) -> None:
    data = pickle.dumps(obj)
    socket.send_fds(sock, [_HEADER.pack(len(data)) + data], list(fds))


def _recv(sock: socket.socket, nfds: int = 0) -> tuple[object, list[int]]:
    msg, fds, _, _ = socket.recv_fds(sock, 1 << 20, nfds)
    if not msg:
        raise EOFError("the fork server went away")
    (size,) = _HEADER.unpack_from(msg)
    data = msg[_HEADER.size :]
    while len(data) < size:
        more = sock.recv(size - len(data))
        if not more:
            raise EOFError("the fork server went away")
        data += more
    return pickle.loads(data), fds


# ----------------------------------------------------------------------------------------------
# The server (``python -m tests.forked_cli FD``)


def _child(args: list[str], cwd: str, env: dict[str, str], fds: list[int]) -> None:
    """In the forked process: become ``python -m sphere_rotors ARGS`` and never return."""
    code, interrupted = 1, False
    try:
        for target, fd in enumerate(fds):
            os.dup2(fd, target)
            os.close(fd)
        # New text streams on the new descriptors (the server's were never used).
        sys.stdin = open(0, closefd=False)
        sys.stdout = open(1, "w", closefd=False)
        sys.stderr = open(2, "w", closefd=False)
        os.chdir(cwd)
        os.environ.clear()
        os.environ.update(env)
        sys.argv = [os.path.join(os.path.dirname(sys.modules["sphere_rotors"].__file__),
                                 "__main__.py"), *args]  # fmt: skip
        try:
            runpy.run_module("sphere_rotors", run_name="__main__", alter_sys=True)
            code = 0
        except SystemExit as e:
            if e.code is None:
                code = 0
            elif isinstance(e.code, int):
                code = e.code
            else:
                print(e.code, file=sys.stderr)
                code = 1
        except BaseException as e:
            traceback.print_exc()
            # A fresh interpreter dies of the SIGINT it did not handle (after its shutdown).
            interrupted = isinstance(e, KeyboardInterrupt)
            code = 1
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        # What interpreter shutdown runs: wait for non-daemon threads, then the atexit
        # functions (Rerun's flush, for one).
        threading._shutdown()  # type: ignore[attr-defined]
        atexit._run_exitfuncs()  # type: ignore[attr-defined]
        if interrupted:
            signal.signal(signal.SIGINT, signal.SIG_DFL)
            os.kill(os.getpid(), signal.SIGINT)
    finally:
        os._exit(code)


def serve(fd: int) -> None:
    """Answer requests on the socket ``fd`` until it closes: fork, report the pid, reap, report
    the wait status."""
    sock = socket.socket(fileno=fd)
    for name in PRELOAD:
        __import__(name)
    _send(sock, ("ready", os.getpid()))
    while True:
        try:
            request, fds = _recv(sock, 3)
        except (EOFError, ConnectionError):
            return
        args, cwd, env = request  # type: ignore[misc]
        pid = os.fork()
        if pid == 0:
            sock.close()
            _child(args, cwd, env, fds)
        for fd in fds:
            os.close(fd)
        _send(sock, ("pid", pid))
        _, status = os.waitpid(pid, 0)
        _send(sock, ("status", status))


# ----------------------------------------------------------------------------------------------
# The client


class ForkServer:
    """A started server; :meth:`run` is ``subprocess.run([python, -m, sphere_rotors, ...])``."""

    def __init__(self, env: Mapping[str, str]) -> None:
        self.env = dict(env)
        mine, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "tests.forked_cli", str(theirs.fileno())],
            pass_fds=[theirs.fileno()], cwd=root, env=self.env, stdin=subprocess.DEVNULL,
        )  # fmt: skip
        theirs.close()
        self.sock = mine
        reply, _ = _recv(self.sock)
        assert reply[0] == "ready", reply  # type: ignore[index]

    def close(self) -> None:
        self.sock.close()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()

    def run(
        self,
        args: Sequence[str],
        *,
        cwd: str | os.PathLike | None = None,
        env: Mapping[str, str],
        timeout: float | None = None,
    ) -> subprocess.CompletedProcess:
        with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err, \
                open(os.devnull, "rb") as inp:  # fmt: skip
            _send(self.sock, (list(args), os.fspath(cwd or os.getcwd()), dict(env)),
                  [inp.fileno(), out.fileno(), err.fileno()])  # fmt: skip
            (_, pid), _ = _recv(self.sock)  # type: ignore[misc]
            self.sock.settimeout(timeout)
            try:
                (_, status), _ = _recv(self.sock)  # type: ignore[misc]
            except TimeoutError:
                os.kill(pid, signal.SIGKILL)
                self.sock.settimeout(None)
                _recv(self.sock)
                raise subprocess.TimeoutExpired(["sphere_rotors", *args], timeout) from None
            finally:
                self.sock.settimeout(None)
            out.seek(0)
            err.seek(0)
            stdout, stderr = out.read().decode(), err.read().decode()
        code = os.waitstatus_to_exitcode(status)
        return subprocess.CompletedProcess(["sphere_rotors", *args], code, stdout, stderr)


_SERVER: ForkServer | None = None


def forkable(args: Sequence[str], env: Mapping[str, str], server_env: Mapping[str, str]) -> bool:
    """Whether a command can run forked from a server started with ``server_env``."""
    same_imports = all(env.get(k) == server_env.get(k) for k in IMPORT_TIME_VARIABLES)
    return same_imports and not FRESH_ARGUMENTS.intersection(args)


def run_module(args: Sequence[str], *, cwd: str | os.PathLike | None = None,
               env: Mapping[str, str], timeout: float | None = None) -> subprocess.CompletedProcess:  # fmt: skip
    """``python -m sphere_rotors ARGS`` with ``env`` (standard input empty): forked from this
    worker's server, or a fresh interpreter when an import-time variable differs, for a command that serves or spawns
    a viewer, or when forking is switched off."""
    global _SERVER
    if os.environ.get("SPHERE_ROTORS_TEST_FORK", "1") != "0" and hasattr(os, "fork"):
        if _SERVER is None:
            _SERVER = ForkServer(env)
            atexit.register(_SERVER.close)
        if forkable(args, env, _SERVER.env):
            return _SERVER.run(args, cwd=cwd, env=env, timeout=timeout)
    return subprocess.run(
        [sys.executable, "-m", "sphere_rotors", *args], capture_output=True, text=True,
        timeout=timeout, cwd=cwd, env=dict(env), stdin=subprocess.DEVNULL,
    )  # fmt: skip


if __name__ == "__main__":
    serve(int(sys.argv[1]))
