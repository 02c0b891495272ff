"""Files of run folders are data from elsewhere: read them as such.

A run folder (or a campaign folder) may come from a shared drive or an archive. Every reader of
one goes through :func:`read_regular`, which opens regular files only (a FIFO would block the
read, a device such as ``/dev/zero`` never ends), refuses files above a size cap before reading
them, and with ``inside`` refuses a link that leads out of the folder. Every string taken from
such a file and printed goes through :func:`printable`, so that no terminal escape sequence (or
other control character) reaches the terminal. Paths given to a subprocess go through
:func:`argument_path` (absolute, so that a folder named ``--save=zz`` is never an option).
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

#: Size caps [bytes]: a report or a manifest (a play's report.json is about 20 kB) ...
JSON_MAX_BYTES = 16 * 2**20
#: ... and a recording handed to the Rerun viewer (a play's recording.rrd is a few MB).
RECORDING_MAX_BYTES = 4 * 2**30


class UntrustedFileError(ValueError):
    """A file of a run folder that is not read: not a regular file, too large, or outside the
    folder (the message names the file; exit code 2 on the command line)."""


def _size(n: int) -> str:
    return f"{n / 2**20:.0f} MiB" if n < 2**30 else f"{n / 2**30:.1f} GiB"


def check_regular(path: Path, *, limit: int, inside: Path | None = None) -> Path:
    """The resolved ``path`` after checking it is a regular file of at most ``limit`` bytes
    (and, with ``inside``, that it resolves to a place inside that folder).

    Raises
    ------
    UntrustedFileError
        Naming the file and what is wrong with it (also when it does not exist or cannot be
        looked at).
    """
    real = Path(os.path.realpath(path))
    if inside is not None:
        root = Path(os.path.realpath(inside))
        if real != root and root not in real.parents:
            raise UntrustedFileError(f"{printable(str(path))}: a link that leads out of "
                                     f"{printable(str(inside))} (to {printable(str(real))}); "
                                     "not read")  # fmt: skip
    try:
        st = os.stat(real)
    except OSError as e:  # a dangling link, a loop of links, a folder that cannot be searched
        raise UntrustedFileError(f"{printable(str(path))}: {e.strerror}; not read") from None
    _check_stat(path, st, limit)
    return real


def _check_stat(path: Path, st: os.stat_result, limit: int) -> None:
    if not stat.S_ISREG(st.st_mode):
        what = ("a FIFO" if stat.S_ISFIFO(st.st_mode) else "a device"
                if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else
                "a folder" if stat.S_ISDIR(st.st_mode) else "a socket")  # fmt: skip
        raise UntrustedFileError(f"{printable(str(path))}: {what}, not a regular file; not read")
    if st.st_size > limit:
        raise UntrustedFileError(f"{printable(str(path))}: {_size(st.st_size)}, larger than the "
                                 f"{_size(limit)} such a file may have; not read")  # fmt: skip


def read_regular(path: Path, *, limit: int, inside: Path | None = None) -> bytes:
    """The bytes of ``path``: a regular file of at most ``limit`` bytes (checked on the open
    file, which is opened without blocking, so that a FIFO cannot hang the read), inside the
    folder ``inside`` when given (see :func:`check_regular`).

    Raises
    ------
    UntrustedFileError
        Not a regular file, too large, outside ``inside``, or missing.
    OSError
        When it cannot be opened or read (no permission, say).
    """
    real = check_regular(path, limit=limit, inside=inside)
    fd = os.open(real, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC | os.O_NOCTTY)
    try:
        _check_stat(path, os.fstat(fd), limit)  # the file opened is the file checked
        chunks, n = [], 0
        while chunk := os.read(fd, min(2**20, limit + 1 - n)):
            chunks.append(chunk)
            n += len(chunk)
            if n > limit:  # grew since the check
                _check_stat(path, os.fstat(fd), limit)
                raise UntrustedFileError(f"{printable(str(path))}: grew past {_size(limit)} "
                                         "while read; not read")  # fmt: skip
        return b"".join(chunks)
    finally:
        os.close(fd)


def printable(text: object, *, lines: bool = False, limit: int | None = None) -> str:
    """``str(text)`` with every control or format character (C0, DEL, C1: the terminal's escape
    sequences; Unicode's invisible format characters such as bidirectional overrides) written
    as a Python escape (``\\x1b``, ``\\u202e``), so that it prints as what it is; with
    ``lines``, newlines are kept (a message of several lines); with ``limit``, at most that
    many characters of the text are shown (then ``…``)."""
    s = str(text)
    if limit is not None and len(s) > limit:
        return printable(s[:limit], lines=lines) + "…"
    if s.isprintable():
        return s
    return "".join(ch if ch.isprintable() or (lines and ch == "\n")
                   else ch.encode("unicode_escape").decode("ascii") for ch in s)  # fmt: skip


def argument_path(path: Path) -> str:
    """``path`` as an argument of another program: absolute, so that it never starts with
    ``-`` (a folder named ``--save=zz`` is a path, not an option) nor reads as a URL."""
    return os.path.abspath(path)
