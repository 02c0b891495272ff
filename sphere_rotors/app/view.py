"""``sphere-rotors view OUT``: open a run that exists, without running anything again.

``OUT`` is a folder written by ``play`` (its ``recording.rrd`` is opened) or any ``.rrd`` file
(a campaign's ``report/contact_paths.rrd``, say). The web viewer (``--serve``, the default) or
the native one (``--native``, alias ``--spawn`` as in ``play``) reads the recording; no file of
the folder is written, moved or replaced (``play --serve`` instead runs the scenario again and
keeps the run it replaces in ``.previous/``).
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import stat
import time
from collections.abc import Callable
from pathlib import Path

from ..interrupts import stop_handled
from .arguments import UsageError, port_arg, positive_arg
from .untrusted import (
    JSON_MAX_BYTES,
    RECORDING_MAX_BYTES,
    UntrustedFileError,
    check_regular,
    printable,
    read_regular,
)
from .viewer import LiveViewer, WebViewer, rerun_executable

#: The recording of a run folder (what ``play`` writes).
RECORDING = "recording.rrd"


def recording_of(target: Path) -> Path:
    """The recording to open: ``target`` itself when it is an ``.rrd`` file, else the run
    folder's ``recording.rrd``; returned resolved (links followed), after checking that it is a
    regular file of at most :data:`~.untrusted.RECORDING_MAX_BYTES` and, in a run folder, that
    it does not lead out of the folder.

    Raises
    ------
    UsageError, UntrustedFileError
        When there is no such recording, or it is not to be read (the message says which file
        and why).
    """
    try:
        st = os.stat(target)
    except FileNotFoundError:
        raise UsageError(f"{printable(repr(str(target)))} does not exist (give a folder written "
                         "by `play`)") from None  # fmt: skip
    except OSError as e:
        raise UsageError(f"{printable(str(target))}: {e.strerror}") from None
    if not stat.S_ISDIR(st.st_mode):
        if target.suffix != ".rrd":
            raise UsageError(f"{printable(repr(str(target)))} is neither a run folder nor an .rrd "
                             "recording")  # fmt: skip
        return _readable(target, check_regular(target, limit=RECORDING_MAX_BYTES))
    rrd = target / RECORDING
    if not os.path.lexists(rrd):
        raise UsageError(
            f"{printable(repr(str(target)))} holds no {RECORDING}: not a run folder of "
            "`sphere-rotors play` (run it first, or give the path of an .rrd file)"
        )
    return _readable(rrd, check_regular(rrd, limit=RECORDING_MAX_BYTES, inside=target))


def _readable(path: Path, real: Path) -> Path:
    """``real`` when this process may read it (the viewer would fail later, less clearly)."""
    if not os.access(real, os.R_OK):
        raise UsageError(f"{printable(str(path))}: no permission to read it")
    return real


#: The run's report, read for the line :func:`run_line` prints ...
REPORT = "report.json"
#: ... with at most this many characters of each of its fields.
FIELD_CHARS = 300


def run_line(folder: Path) -> str | None:
    """One line on the run in ``folder`` from its ``report.json`` (read only, at most
    :data:`~.untrusted.JSON_MAX_BYTES`, inside the folder), or None when there is none; its
    strings printed with their control characters escaped (:func:`~.untrusted.printable`).

    Raises
    ------
    UntrustedFileError
        When the report is not a regular file (a FIFO, a device), is too large or is a link out
        of the folder.
    """
    path = folder / REPORT
    if not os.path.lexists(path):
        return None
    try:
        rec = json.loads(read_regular(path, limit=JSON_MAX_BYTES, inside=folder))
    except (OSError, ValueError, RecursionError) as e:
        if isinstance(e, UntrustedFileError):
            raise
        why = e.strerror if isinstance(e, OSError) else "not JSON"
        return f"run       {printable(str(path))}: unreadable ({why})"
    if not isinstance(rec, dict):
        return None
    cause = f": {printable(rec['cause'], limit=FIELD_CHARS)}" if rec.get("cause") else ""
    name = printable(rec.get("scenario", folder.name), limit=FIELD_CHARS)
    return f"run       {name}: {printable(rec.get('status', '?'), limit=FIELD_CHARS)}{cause}"


def slow_web_viewer_note(rrd: Path) -> str:
    """What ``view`` and ``play --serve`` print before serving: the web viewer renders with
    WebGL, which a browser without a GPU runs in software (about 45 s to draw the run's views
    in headless Chromium with SwiftShader, see tests/test_browser.py), and the native viewer's
    command for the same recording."""
    target = rrd.parent if rrd.name == RECORDING else rrd
    shown = shlex.quote(printable(target if target.is_absolute() or str(target)[:1] != "-"
                                  else f"./{target}"))  # fmt: skip
    return ("note      the web viewer may take up to a minute to load in a browser that renders "
            "in software (no GPU); the native viewer opens at once: "
            f"sphere-rotors view {shown} --native")  # fmt: skip


def serve_recording(
    rrd: Path,
    *,
    web_port: int | None,
    grpc_port: int | None,
    seconds: float | None,
    log: Callable[[str], None],
) -> None:
    """Serve ``rrd`` in the web viewer on 127.0.0.1 and print its link, until Ctrl-C, the
    viewer's exit or ``seconds``."""
    log(slow_web_viewer_note(rrd))
    with WebViewer(rrd, web_port=web_port, grpc_port=grpc_port) as viewer:
        # The link inside the try: a Ctrl-C (or SIGTERM) as soon as it is read stops the viewer
        # cleanly; printed before it, the signal could land outside the handler (seen on a
        # loaded machine: exit 130 "interrupted").
        try:
            log(f"serving   {viewer.url} (bound to {viewer.bind} only); Ctrl-C to stop")
            deadline = None if seconds is None else time.monotonic() + seconds
            while deadline is None or time.monotonic() < deadline:
                if viewer.proc is None or viewer.proc.poll() is not None:
                    log("the web viewer exited")
                    break
                time.sleep(0.2)
        except KeyboardInterrupt:  # the way to end serving: not an interrupted command
            stop_handled()
            log("stopping the web viewer")
    log("web viewer stopped")


def add_serve_arguments(g: argparse._ArgumentGroup) -> None:
    """The web viewer's options (of ``view`` and ``play --serve``)."""
    g.add_argument("--web-port", type=port_arg, help="--serve: web viewer port (default: free)")
    g.add_argument("--grpc-port", type=port_arg, help="--serve: gRPC port (default: free)")
    g.add_argument("--serve-seconds", type=positive_arg,
                   help="--serve: stop serving after this long (default: until Ctrl-C)")  # fmt: skip


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``view``."""
    p.add_argument("target", metavar="OUT",
                   help="a run folder written by `play` (e.g. out/paper_k2.5) or an .rrd file")  # fmt: skip
    g = p.add_argument_group("viewer (bound to 127.0.0.1)")
    how = g.add_mutually_exclusive_group()
    how.add_argument("--serve", action="store_true",
                     help="serve the web viewer and print its link (the default)")  # fmt: skip
    how.add_argument("--native", "--spawn", dest="spawn", action="store_true",
                     help="open the native Rerun viewer on the recording (needs a display)")  # fmt: skip
    add_serve_arguments(g)


def run(args: argparse.Namespace) -> int:
    """Run ``view``: 0 when the viewer ran, 2 on a missing recording or a viewer that cannot
    start (the CLI prints ``error: ...``)."""
    target = Path(args.target)
    rrd = recording_of(target)
    line = run_line(target if target.is_dir() else target.parent)
    if rerun_executable() is None:
        raise UsageError("view needs the Rerun viewer (the rerun-sdk wheel's `rerun`)")

    def log(msg: str) -> None:
        print(msg, flush=True)

    if line:
        log(line)
    log(f"recording {printable(rrd)}")
    if args.spawn:
        live = LiveViewer(paths=[rrd]).start()  # ViewerError (no display, ...) -> exit 2
        log(f"viewer    native Rerun viewer on {printable(rrd.name)} (pid {live.proc.pid if live.proc else '-'}); "
            "it stays open")  # fmt: skip
        return 0
    serve_recording(rrd, web_port=args.web_port, grpc_port=args.grpc_port,
                    seconds=args.serve_seconds, log=log)  # fmt: skip
    return 0
