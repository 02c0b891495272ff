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
import time
from collections.abc import Callable
from pathlib import Path

from ..interrupts import stop_handled
from .arguments import UsageError, port_arg, positive_arg
from .viewer import LiveViewer, WebViewer, rerun_executable

#: The recording of a run folder (what ``play`` writes).
RECORDING = "recording.rrd"


def recording_of(target: Path) -> Path:
    """The recording to open: ``target`` itself when it is an ``.rrd`` file, else the run
    folder's ``recording.rrd``.

    Raises
    ------
    UsageError
        When there is no such recording (the message says what was looked for).
    """
    if target.is_file():
        if target.suffix != ".rrd":
            raise UsageError(f"{str(target)!r} is neither a run folder nor an .rrd recording")
        return target
    if not target.is_dir():
        raise UsageError(f"{str(target)!r} does not exist (give a folder written by `play`)")
    rrd = target / RECORDING
    if not rrd.is_file():
        raise UsageError(
            f"{str(target)!r} holds no {RECORDING}: not a run folder of `sphere-rotors play` "
            "(run it first, or give the path of an .rrd file)"
        )
    return rrd


def run_line(folder: Path) -> str | None:
    """One line on the run in ``folder`` from its ``report.json`` (read only), or None."""
    try:
        rec = json.loads((folder / "report.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(rec, dict):
        return None
    cause = f": {rec['cause']}" if rec.get("cause") else ""
    return f"run       {rec.get('scenario', folder.name)}: {rec.get('status', '?')}{cause}"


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
    rrd = recording_of(Path(args.target))
    if rerun_executable() is None:
        raise UsageError("view needs the Rerun viewer (the rerun-sdk wheel's `rerun`)")

    def log(msg: str) -> None:
        print(msg, flush=True)

    line = run_line(rrd.parent)
    if line:
        log(line)
    log(f"recording {rrd}")
    if args.spawn:
        live = LiveViewer(paths=[rrd]).start()  # ViewerError (no display, ...) -> exit 2
        log(f"viewer    native Rerun viewer on {rrd.name} (pid {live.proc.pid if live.proc else '-'}); "
            "it stays open")  # fmt: skip
        return 0
    serve_recording(rrd, web_port=args.web_port, grpc_port=args.grpc_port,
                    seconds=args.serve_seconds, log=log)  # fmt: skip
    return 0
