"""The Rerun viewer as a child process: the web viewer on loopback, or the native viewer.

The Python ``serve_grpc`` / ``serve_web_viewer`` functions listen on 0.0.0.0 and take no bind
address, so the ``rerun`` CLI of the rerun-sdk wheel is run instead, bound to 127.0.0.1. Child
processes are tied to this process: they are stopped when it exits, and on Linux the kernel
stops them even when this process is killed (``PR_SET_PDEATHSIG``).
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
from collections.abc import Sequence
from pathlib import Path

from .untrusted import argument_path

#: Loopback only: the viewer serves the recording, not the network.
LOOPBACK = "127.0.0.1"


class ViewerError(RuntimeError):
    """The viewer could not be started (the message says why)."""


def rerun_executable() -> list[str] | None:
    """Command that runs the Rerun viewer: the native binary that the rerun-sdk wheel ships
    (``rerun_cli/rerun``), run directly so that it is this process's child (the ``rerun``
    console script is a Python wrapper that would start it as a grandchild, out of reach of
    ``PR_SET_PDEATHSIG``); else a ``rerun`` on the PATH."""
    try:
        import rerun_cli
    except ImportError:
        rerun_cli = None
    if rerun_cli is not None:
        native = Path(rerun_cli.__file__).parent / ("rerun.exe" if os.name == "nt" else "rerun")
        if native.is_file() and os.access(native, os.X_OK):
            return [str(native)]
    found = shutil.which("rerun")
    return [found] if found else None


def free_port(host: str = LOOPBACK) -> int:
    """A TCP port that is free on ``host`` right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def port_free(port: int, host: str = LOOPBACK) -> bool:
    """Nothing is bound to ``host:port`` (a bind succeeds)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def check_serve_ports(web_port: int | None, grpc_port: int | None) -> None:
    """Raise :class:`ViewerError` when the ports asked for the web viewer are equal or taken
    (checked before the run, so that a busy port is not found after it)."""
    if web_port is not None and web_port == grpc_port:
        raise ViewerError(f"--web-port and --grpc-port are both {web_port}: give two ports")
    for flag, port in (("--web-port", web_port), ("--grpc-port", grpc_port)):
        if port is not None and not port_free(port):
            raise ViewerError(f"{flag} {port}: the port is in use on {LOOPBACK} (another "
                              "program listens there); choose another or leave it out")  # fmt: skip


def port_open(host: str, port: int) -> bool:
    """Something listens on ``host:port``."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(0.2)
        return s.connect_ex((host, port)) == 0


def _die_with_parent() -> None:
    """In the child, before exec: ask the kernel for SIGTERM when the parent dies (Linux)."""
    os.setsid()
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def _terminate(p: subprocess.Popen) -> None:
    """Stop a viewer started in its own session: SIGTERM to its process group, SIGKILL after 5 s."""
    if p.poll() is not None:
        return
    with contextlib.suppress(ProcessLookupError):
        os.killpg(p.pid, signal.SIGTERM)  # the viewer and any children
    try:
        p.wait(timeout=5)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)
        p.wait(timeout=5)


def viewer_url(web_port: int, grpc_port: int, host: str = LOOPBACK) -> str:
    """The link that opens the web viewer *on the served recording* (``?url=`` of its gRPC
    proxy; without it the viewer opens on its welcome screen)."""
    source = urllib.parse.quote(f"rerun+http://{host}:{grpc_port}/proxy", safe="")
    return f"http://{host}:{web_port}/?url={source}"


class WebViewer:
    """``rerun --serve-web FILE --bind 127.0.0.1`` as a child process, stopped on exit."""

    def __init__(
        self, path: Path, *, web_port: int | None = None, grpc_port: int | None = None
    ) -> None:
        exe = rerun_executable()
        if exe is None:
            raise ViewerError("--serve needs the Rerun viewer (the rerun-sdk wheel's `rerun`)")
        self.bind = LOOPBACK
        check_serve_ports(web_port, grpc_port)
        self.web_port = web_port or free_port(self.bind)
        self.grpc_port = grpc_port or free_port(self.bind)
        # The path absolute and after "--": a file named like an option ("--save=zz") or a
        # URL is never read as one.
        self.cmd = [*exe, "--serve-web", "--bind", self.bind, "--web-viewer-port",
                    str(self.web_port), "--port", str(self.grpc_port), "--", argument_path(path)]  # fmt: skip
        self.proc: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        """The link to open in a browser (it loads the recording)."""
        return viewer_url(self.web_port, self.grpc_port, self.bind)

    def start(self, timeout: float = 30.0) -> WebViewer:
        """Start the server and wait until it listens. It is stopped by :meth:`stop`, at this
        interpreter's exit, and (Linux) by the kernel when the *thread* that started it ends:
        start it from a thread that lives as long as the viewer should."""
        self.proc = subprocess.Popen(
            self.cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE, preexec_fn=_die_with_parent,
        )  # fmt: skip
        atexit.register(self.stop)
        deadline = time.monotonic() + timeout
        up_since = None
        while True:
            # Our process must be alive while the ports answer (for a while: a foreign program
            # on a port answers too, while the viewer exits for want of it).
            code = self.proc.poll()
            if code is not None:
                err = (self.proc.stderr.read() if self.proc.stderr else b"").decode(
                    errors="replace"
                )
                self.stop()
                raise ViewerError(f"the Rerun web viewer exited with code {code}: {err[-400:]}")
            if port_open(self.bind, self.web_port) and port_open(self.bind, self.grpc_port):
                up_since = time.monotonic() if up_since is None else up_since
                if time.monotonic() - up_since >= self.CHECK_SECONDS:
                    return self
            if time.monotonic() > deadline:
                self.stop()
                raise ViewerError(
                    f"the Rerun web viewer did not listen on {self.url} in {timeout} s"
                )
            time.sleep(0.1)

    #: Seconds the viewer must stay up with both ports answering before it counts as started.
    CHECK_SECONDS = 1.0

    def stop(self) -> None:
        p, self.proc = self.proc, None
        if p is None:
            return
        _terminate(p)
        if p.stderr is not None:
            p.stderr.close()

    def __enter__(self) -> WebViewer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def grpc_url(port: int, host: str = LOOPBACK) -> str:
    """The gRPC URL a recording stream connects to (``rr.GrpcSink``) for a viewer on ``port``."""
    return f"rerun+http://{host}:{port}/proxy"


def _error_tail(text: str) -> str:
    """The lines of the viewer's output that say what went wrong (its log lines dropped)."""
    lines = [ln for ln in text.splitlines() if ln.strip()]
    errors = [ln for ln in lines if "error" in ln.lower()] or lines
    return "\n".join(errors)[-400:]


class LiveViewer:
    """The native Rerun viewer as a child process listening for gRPC on 127.0.0.1, started
    *before* a run so that a viewer that cannot start (no display, say) is reported at once, and
    the recording streams into it (``connect_url``) while the file is written.

    Unlike :class:`WebViewer`, it is left running when this process ends (it is the user's
    window); :meth:`stop` ends it. With ``paths`` it opens those recordings (read only) instead
    of waiting for one.
    """

    def __init__(self, *, grpc_port: int | None = None, paths: Sequence[Path] = ()) -> None:
        exe = rerun_executable()
        if exe is None:
            raise ViewerError("--spawn needs the Rerun viewer (the rerun-sdk wheel's `rerun`)")
        self.bind = LOOPBACK
        self.grpc_port = grpc_port or free_port(self.bind)
        wait = [] if paths else ["--expect-data-soon"]
        self.cmd = [*exe, "--port", str(self.grpc_port), "--bind", self.bind, *wait,
                    *(["--", *map(argument_path, paths)] if paths else [])]  # fmt: skip
        self.proc: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        """The gRPC URL to stream the recording to."""
        return grpc_url(self.grpc_port, self.bind)

    def start(self, *, check_seconds: float = 2.0, timeout: float = 30.0) -> LiveViewer:
        """Start the viewer; wait until it listens and has stayed up ``check_seconds``.

        Raises
        ------
        ViewerError
            When it exits (no display, say), with its error output, or does not listen within
            ``timeout`` seconds.
        """
        with tempfile.TemporaryFile() as err:
            self.proc = subprocess.Popen(
                self.cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err,
                start_new_session=True,
            )  # fmt: skip
            t0 = time.monotonic()
            while True:
                code = self.proc.poll()
                if code is not None:
                    err.seek(0)
                    text = _error_tail(err.read().decode(errors="replace"))
                    self.proc = None
                    raise ViewerError(f"the Rerun viewer exited at once (code {code}): {text}")
                up = time.monotonic() - t0
                if up >= check_seconds and port_open(self.bind, self.grpc_port):
                    return self
                if up > timeout:
                    self.stop()
                    raise ViewerError(
                        f"the Rerun viewer did not listen on {self.url} in {timeout} s"
                    )
                time.sleep(0.1)

    def stop(self) -> None:
        p, self.proc = self.proc, None
        if p is not None:
            _terminate(p)
