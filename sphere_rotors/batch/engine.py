"""The Dask engine of the batch jobs (campaigns and ``validate``): a client of a local cluster
or of an existing scheduler, tasks submitted and collected as they finish, and a progress bar."""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import sys
from collections.abc import Callable, Generator, Iterator, Sequence
from typing import Any

from ..extras import require
from ..io.arguments import UsageError, bounded_arg
from ..io.progress import progress_bar
from ..planning.status import Verdict

#: Default port of a local cluster's dashboard (bound to 127.0.0.1; another is taken if busy).
DASHBOARD_PORT = 8787
#: Default task retries (a task that raised; a worker's death reschedules it by itself, up to
#: the scheduler's ``distributed.scheduler.allowed-failures``).
DEFAULT_RETRIES = 2


#: Seconds a scheduler has to answer the handshake (connect, identity) unless
#: ``--scheduler-timeout`` says otherwise, and the range that option accepts.
SCHEDULER_TIMEOUT = 10.0
SCHEDULER_TIMEOUT_RANGE = (0.1, 600.0)


#: Loggers a worker quiets once its work is done: while a local cluster closes, a heartbeat in
#: flight may meet the scheduler's closed stream, and distributed logs that with a traceback.
_SHUTDOWN_LOGGERS = ("distributed", "distributed.worker", "distributed.nanny", "distributed.core",
                     "distributed.scheduler")  # fmt: skip


def _quiet_shutdown() -> None:
    """Run on each worker of a local cluster before it closes: its closing logs nothing."""
    for name in _SHUTDOWN_LOGGERS:
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)


@contextlib.contextmanager
def _quiet_here() -> Iterator[None]:
    """The same for this process (the scheduler and the nannies) while the cluster closes."""
    loggers = [logging.getLogger(name) for name in _SHUTDOWN_LOGGERS]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)


def _kill_workers(cluster: Any) -> None:
    """SIGKILL the worker processes of a local cluster (after an interrupt). A worker busy in a
    compiled solve does not answer its nanny, which would wait 4 s for it before killing it:
    killed first, the cluster closes in about 0.1 s."""
    for nanny in list(getattr(cluster, "workers", {}).values()):
        proc = getattr(getattr(nanny, "process", None), "process", None)
        pid = getattr(proc, "pid", None)
        if pid:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGKILL)


class EngineError(ValueError):
    """The Dask cluster cannot be used: a scheduler address that is malformed, closed or not a
    Dask scheduler, or a local cluster that did not start (the message says which)."""


def _split_address(address: str) -> tuple[str, int]:
    """(host, port) of ``tcp://host:port`` (or ``host:port``), else :class:`EngineError`."""
    where = f"--scheduler {address!r}"
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    if scheme != "tcp":
        raise EngineError(f"{where}: expected tcp://HOST:PORT (the scheduler's address), got "
                          f"the scheme {scheme}://")  # fmt: skip
    host, colon, port_text = rest.rstrip("/").rpartition(":")
    if not colon or not host or "/" in rest.rstrip("/"):
        raise EngineError(f"{where}: no port; expected tcp://HOST:PORT (Dask's default is 8786)")
    if not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
        raise EngineError(f"{where}: the port must be a number in 1..65535, got {port_text!r}")
    return host.strip("[]"), int(port_text)


def check_scheduler(address: str, timeout: float = SCHEDULER_TIMEOUT) -> None:
    """Check that a Dask scheduler answers at ``address`` before anything is written: the
    address's form, a TCP connection (refused at once when nothing listens), then Dask's own
    handshake and an ``identity`` request, within ``timeout`` seconds in all.

    Raises
    ------
    EngineError
        Naming ``--scheduler`` and what is wrong.
    """
    import asyncio
    import socket

    host, port = _split_address(address)
    where = f"--scheduler {address!r}"
    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except socket.gaierror as e:
        raise EngineError(f"{where}: cannot resolve the host {host!r} ({e.strerror})") from None
    except TimeoutError:
        raise EngineError(f"{where}: no answer from {host}:{port} in {timeout:g} s") from None
    except OSError as e:
        raise EngineError(f"{where}: no Dask scheduler listening there ({e.strerror})") from None

    async def identity() -> Any:
        from distributed.comm import connect

        comm = await connect(f"tcp://{host}:{port}", timeout=timeout)
        try:
            await comm.write({"op": "identity"})
            return await asyncio.wait_for(comm.read(), timeout)
        finally:
            comm.abort()

    try:
        reply = asyncio.run(asyncio.wait_for(identity(), timeout))
    except (OSError, TimeoutError, ValueError, TypeError, EOFError) as e:
        raise EngineError(f"{where}: something listens there but it is not a Dask scheduler (no "
                          f"Dask handshake in {timeout:g} s: {type(e).__name__})") from None  # fmt: skip
    kind = reply.get("type") if isinstance(reply, dict) else None
    if kind != "Scheduler":
        raise EngineError(f"{where}: not a Dask scheduler (it says it is a {kind or 'stranger'}); "
                          "give the scheduler's address")  # fmt: skip


def add_timeout_argument(group: Any) -> None:
    """``--scheduler-timeout SECONDS`` (``campaign`` and ``validate``)."""
    lo, hi = SCHEDULER_TIMEOUT_RANGE
    group.add_argument("--scheduler-timeout", type=bounded_arg(lo, hi), metavar="SECONDS",
                       help="with --scheduler: seconds the scheduler has to answer the handshake "
                       f"and the connection (default {SCHEDULER_TIMEOUT:g})")  # fmt: skip


def scheduler_timeout(scheduler: str | None, timeout: float | None) -> float:
    """The seconds a command gives ``scheduler`` (``--scheduler-timeout`` or the default).

    Raises
    ------
    UsageError
        A timeout without a scheduler: the local cluster starts here and waits for nobody.
    """
    if timeout is not None and scheduler is None:
        raise UsageError("--scheduler-timeout is for --scheduler (a local cluster starts here; "
                         "there is nobody to wait for)")  # fmt: skip
    return SCHEDULER_TIMEOUT if timeout is None else timeout


def _has_bokeh() -> bool:
    try:
        import bokeh  # noqa: F401
    except ImportError:
        return False
    return True


@contextlib.contextmanager
def dask_client(
    scheduler: str | None = None,
    workers: int | None = None,
    *,
    dashboard: bool = True,
    dashboard_port: int = DASHBOARD_PORT,
    say: Callable[[str], None] | None = None,
    timeout: float = SCHEDULER_TIMEOUT,
) -> Iterator[Any]:
    """A ``dask.distributed.Client``: of the cluster at ``scheduler``, or of a new
    ``LocalCluster`` of ``workers`` processes (default: the machine's cores) with one thread
    each, bound to 127.0.0.1, its dashboard on 127.0.0.1 (``dashboard=False``: none). Both are
    closed on exit. ``say`` receives the dashboard line; ``timeout`` is the seconds allowed to
    connect to ``scheduler``."""
    require("campaign", "the Dask engine")
    from dask.distributed import Client, LocalCluster

    say = say or (lambda _m: None)
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=timeout)
        except (OSError, TimeoutError) as e:  # it went away since check_scheduler
            raise EngineError(f"--scheduler {scheduler!r}: cannot connect ({e})") from None
        try:
            say(f"scheduler {scheduler}; dashboard {client.dashboard_link}")
            yield client
        finally:
            client.close()
        return
    n = workers or os.cpu_count() or 1
    # The scheduler serves HTTP (health, metrics; the dashboard when bokeh is installed) even
    # when asked for no dashboard: without one, a free port, always on loopback.
    show = dashboard and _has_bokeh()
    address = f"127.0.0.1:{dashboard_port if show else 0}"
    try:
        cluster = LocalCluster(
            n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
            dashboard_address=address, silence_logs=logging.ERROR,
        )  # fmt: skip
    except Exception as e:  # a worker killed while it starts: "Nanny failed to start"
        raise EngineError(
            f"the local Dask cluster did not start ({type(e).__name__}: {str(e)[:200]}); "
            "rerun the same command"
        ) from None
    interrupted = False
    try:
        client = Client(cluster)
        try:
            if show:
                say(
                    f"local cluster: {n} worker process{'es' if n > 1 else ''}; dashboard "
                    f"{client.dashboard_link}"
                )
            elif dashboard:
                say(
                    f"local cluster: {n} worker process{'es' if n > 1 else ''}; no dashboard "
                    "(install bokeh for it)"
                )
            yield client
        except KeyboardInterrupt:  # stop now: the tasks running are given up
            interrupted = True
            raise
        finally:
            # Every result is in; the race of a heartbeat with the closing scheduler (a known
            # distributed race, logged as an error with a traceback) would say otherwise.
            if not interrupted:
                with contextlib.suppress(Exception):
                    client.run(_quiet_shutdown)
            client.close()
    finally:
        with _quiet_here():
            if interrupted:
                _kill_workers(cluster)
            cluster.close()


def run_on_dask(
    client: Any,
    fn: Callable[[Any], Any],
    args: Sequence[Any],
    *,
    prefix: str = "task",
    retries: int = DEFAULT_RETRIES,
) -> Generator[tuple[int, Any, BaseException | None], None, None]:
    """Submit ``fn(arg)`` for every arg and yield ``(index, result, None)`` as they finish, or
    ``(index, None, exception)`` for a task that failed for good. Unfinished tasks are cancelled
    when the generator is closed (an interrupt)."""
    from dask.distributed import as_completed

    token = os.urandom(4).hex()  # keys unique per call (a client may run several)
    futures = {}
    for i, a in enumerate(args):
        fut = client.submit(fn, a, key=f"{prefix}-{i:06d}-{token}", retries=retries, pure=False)
        futures[fut] = i
    try:
        for fut in as_completed(list(futures)):
            i = futures.pop(fut)
            try:
                result, exc = fut.result(), None
            except Exception as e:
                result, exc = None, e
            fut.release()
            yield i, result, exc
    finally:
        if futures:
            client.cancel(list(futures))


class ProgressBar:
    """A tqdm bar (on stderr) with passed / failed / error counts and tqdm's ETA; periodic
    plain lines when stderr is not a terminal (:func:`~sphere_rotors.io.progress.progress_bar`)."""

    def __init__(self, total: int, *, initial: int = 0, desc: str = "cases", unit: str = "case",
                 enabled: bool = True) -> None:  # fmt: skip
        self.counts = {v.value: 0 for v in Verdict}
        self.bar = progress_bar(total=total, initial=initial, desc=desc, unit=unit,
                                file=sys.stderr, enabled=enabled, dynamic_ncols=True,
                                smoothing=0.05)  # fmt: skip
        self.bar.set_postfix(self.counts, refresh=False)

    def update(self, status: str) -> None:
        key = status if status in self.counts else Verdict.ERROR.value
        self.counts[key] += 1
        self.bar.set_postfix(self.counts, refresh=False)
        self.bar.update(1)

    def write(self, say: Callable[[str], None], msg: str) -> None:
        """``say(msg)`` on a line of its own: the bar is cleared first and drawn again after."""
        with self.bar.external_write_mode():
            say(msg)

    def close(self) -> None:
        self.bar.close()
