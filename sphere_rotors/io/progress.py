"""Progress bars: tqdm on a terminal, periodic plain lines anywhere else.

A tqdm bar redraws itself with carriage returns; written into a log, a CI job or a pipe it
becomes one line joined by ``\\r``. Where the stream is not a terminal, :func:`progress_bar`
gives a :class:`PlainProgress` instead, with the part of tqdm's interface the project uses: one
line each time a tenth of the work is done (at most one every :data:`MIN_SECONDS`), one at least
every :data:`MAX_SECONDS` while the work goes on, and one when it ends.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from typing import IO, Any

#: A plain line after each tenth of the total, but not more often than every MIN_SECONDS, and
#: at least every MAX_SECONDS while the work goes on (a heartbeat in a long log).
STEP = 0.1
MIN_SECONDS = 2.0
MAX_SECONDS = 30.0


class PlainProgress:
    """A progress report in plain lines, with the part of tqdm's interface the project uses
    (``update``, ``n``, ``total``, ``set_description``, ``set_postfix``, ``external_write_mode``,
    ``close``, iteration and ``with``).

    Parameters
    ----------
    iterable : iterable, optional
        Iterated over by ``for x in bar`` (each item one step).
    total : int, optional
        The steps of the work (default ``len(iterable)`` when it has one).
    desc, unit : str
        What is counted, as tqdm's.
    initial : int
        Steps already done (a resumed campaign).
    file : text stream
        Where the lines go (default ``sys.stderr``).
    clock : callable
        Seconds (``time.monotonic``; a test passes its own).
    """

    def __init__(self, iterable: Iterable[Any] | None = None, *, total: float | None = None,
                 desc: str = "", unit: str = "it", initial: int = 0, file: IO[str] | None = None,
                 clock: Callable[[], float] = time.monotonic, **_tqdm: Any) -> None:  # fmt: skip
        if total is None and iterable is not None and hasattr(iterable, "__len__"):
            total = len(iterable)  # type: ignore[arg-type]
        self.iterable = iterable
        self.total = total
        self.desc = desc
        self.unit = unit
        self.n: float = initial
        self.postfix = ""
        self.file = file if file is not None else sys.stderr
        self._clock = clock
        self._start = self._last = clock()
        self._last_n: float = initial
        self.closed = False

    def _line(self, done: bool = False) -> str:
        elapsed = self._clock() - self._start
        count = f"{self.n:g}" if self.total is None else f"{self.n:g}/{self.total:g}"
        share = f" ({100 * self.n / self.total:.0f} %)" if self.total else ""
        tail = f", {self.postfix}" if self.postfix else ""
        when = f"done in {elapsed:.1f} s" if done else f"{elapsed:.0f} s"
        return f"{self.desc or 'progress'}: {count} {self.unit}{share}{tail}, {when}"

    def _say(self, line: str) -> None:
        print(line, file=self.file, flush=True)

    def update(self, n: float = 1) -> None:
        """``n`` more steps done; a line when a tenth more of the total is done (not within
        :data:`MIN_SECONDS` of the last one) or :data:`MAX_SECONDS` have passed."""
        self.n += n
        now = self._clock()
        since = now - self._last
        tenth = bool(self.total) and (self.n - self._last_n) >= STEP * (self.total or 0)
        if since >= MAX_SECONDS or (tenth and since >= MIN_SECONDS):
            self._say(self._line())
            self._last, self._last_n = now, self.n

    def set_description(self, desc: str, refresh: bool = True) -> None:
        if desc != self.desc and self.n != self._last_n:
            self._say(self._line(done=True))  # the stage before ends here
        if desc != self.desc:
            self._start = self._last = self._clock()
            self._last_n = self.n
        self.desc = desc

    def set_postfix(self, ordered_dict: dict[str, Any] | None = None, refresh: bool = True,
                    **kwargs: Any) -> None:  # fmt: skip
        items = {**(ordered_dict or {}), **kwargs}
        self.postfix = ", ".join(f"{k} {v}" for k, v in items.items())

    @contextlib.contextmanager
    def external_write_mode(
        self, file: IO[str] | None = None, nolock: bool = False
    ) -> Iterator[None]:
        yield  # nothing to clear: plain lines do not redraw

    def close(self) -> None:
        """The last line (how much was done, in how long), once."""
        if not self.closed:
            self.closed = True
            self._say(self._line(done=True))

    def __iter__(self) -> Iterator[Any]:
        for item in () if self.iterable is None else self.iterable:
            yield item
            self.update(1)
        self.close()

    def __enter__(self) -> PlainProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def is_terminal(stream: IO[str]) -> bool:
    """Whether ``stream`` is a terminal (a closed or odd stream is not)."""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):
        return False


def progress_bar(iterable: Iterable[Any] | None = None, *, enabled: bool = True,
                 file: IO[str] | None = None, **kwargs: Any) -> Any:  # fmt: skip
    """A tqdm bar on ``file`` (default stderr) when it is a terminal, a :class:`PlainProgress`
    when it is not, a disabled tqdm bar (silent) when not ``enabled``. ``kwargs`` are tqdm's
    (``total``, ``desc``, ``unit``, ``initial``, ...)."""
    from tqdm import tqdm

    stream = file if file is not None else sys.stderr
    if enabled and not is_terminal(stream):
        return PlainProgress(iterable, file=stream, **kwargs)
    return tqdm(iterable, file=stream, disable=not enabled, **kwargs)
