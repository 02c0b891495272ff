"""Output folders, written all or nothing, and the plan as a table.

An output folder holds one run and is written all or nothing (:class:`OutputFolder`): every file
goes into a staging folder next to it, created before the work starts (so an unwritable place is
found at once), and the staging folder replaces the output folder in one rename when the run is
complete. The run it replaces is kept, whole, in ``.previous/`` inside the new folder (one
generation), so a re-run loses nothing and mixes nothing. A manifest (``.sphere_rotors.json``)
lists what the project wrote; a folder holding anything else is never replaced.
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import glob
import io
import json
import math
import os
import shutil
import stat
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from ..interrupts import raise_if_stopped, removed_if_ended
from ..planning.plan import Plan
from ..planning.state import STATE_NAMES, STATE_UNITS
from ..simulation.playback import Playback
from ..simulation.trace import units_entry
from .atomic import names_file, umask
from .jsonio import json_text
from .untrusted import JSON_MAX_BYTES, printable, read_regular

#: The manifest of an output folder: the names of the files the project wrote there.
MANIFEST = ".sphere_rotors.json"
#: The folder, inside an output folder, that keeps the run it replaced.
PREVIOUS = ".previous"
#: Files an earlier version wrote without a manifest (accepted as the project's own).
LEGACY_FILES = frozenset({
    "plan.json", "plan.csv", "plan.npz", "trace.npz", "trace_closed_loop.npz", "report.json",
    "report.md", "recording.rrd", "video.mp4", "run.json", "validation.json", "validation.md",
})  # fmt: skip
#: A file inside a staging folder, locked while its run lives (a killed run's lock is free).
OWNER = ".owner"
#: A staging folder without an owner file (killed between its creation and the lock) is stale
#: after this long [s].
STALE_SECONDS = 60.0
#: Plan sampling step of plan.csv / plan.npz [s of plan time].
PLAN_SAMPLE_STEP = 0.01
#: Units of the columns of :func:`plan_table` ("" for labels and indices).
PLAN_UNITS: dict[str, str] = {
    "t": "s", **dict(zip(STATE_NAMES, STATE_UNITS, strict=True)), "u1": "rad/s", "u2": "rad/s",
    "qdot1": "rad/s", "qdot2": "rad/s", "segment": "", "piece": "", "part": "", "kind": "",
}  # fmt: skip


class OutputError(ValueError):
    """An output path cannot be used (the message names it and why)."""


# ----------------------------------------------------------------------------------------------
# The plan as a table


def plan_table(plan: Plan, step: float = PLAN_SAMPLE_STEP) -> dict[str, np.ndarray]:
    """The plan sampled every ``step`` seconds of plan time (and at its end), as named columns:
    t, the state (STATE_NAMES), inputs u1 = ϑ̇, u2 = ϕ̇ of (11), rotor pair speeds qdot1, qdot2,
    segment, piece, part and kind (units: :data:`PLAN_UNITS`)."""
    n = max(math.floor(plan.duration / step + 1e-9), 0) + 1
    t = np.arange(n) * step
    if t[-1] < plan.duration - 1e-12:
        t = np.r_[t, plan.duration]
    s = plan.sample(t)
    parts = [seg.part for seg in plan.segments]
    kinds = [
        plan.segments[g].pieces[p].kind if plan.segments else "none"
        for g, p in zip(s.segment, s.piece, strict=True)
    ]
    cols: dict[str, np.ndarray] = {"t": t}
    for j, name in enumerate(STATE_NAMES):
        cols[name] = s.state[:, j]
    cols["u1"], cols["u2"] = s.inputs[:, 0], s.inputs[:, 1]
    cols["qdot1"], cols["qdot2"] = s.rotor_speeds[:, 0], s.rotor_speeds[:, 1]
    cols["segment"] = s.segment.astype(np.int64)
    cols["piece"] = s.piece.astype(np.int64)
    cols["part"] = np.array([parts[g] if parts else "none" for g in s.segment], dtype=np.str_)
    cols["kind"] = np.array(kinds, dtype=np.str_)
    return cols


def commands_table(playback: Playback) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """The executed rotor commands of a playback, one row per control step, and their units.

    Columns: ``t`` (start of the step, played time, the time plan's), ``qdot_x``, ``qdot_y``
    (the rotor pair speeds relative to the shell the step holds: what a velocity-controlled
    rotor is to follow), ``angle_x``, ``angle_y`` (their integral from the start: the rotor
    pair angle path the plan asks for, for a position-controlled rotor), and for the simulated
    ``intvelocity`` servos ``ctrl_x``, ``ctrl_y`` (the speed command MuJoCo received: ``qdot``
    plus the velocity and acceleration feed-forward of
    :func:`~sphere_rotors.simulation.playback.shape_commands`) and ``setpoint_x``,
    ``setpoint_y`` (their integral, the servo's position set-point at the step's start).
    """
    ctrl = playback.ctrl
    n = ctrl.shape[0]
    tr = playback.trace
    dt = playback.dt
    qdot = np.asarray(tr.command)[:n]
    start = np.zeros((1, 2))
    cols: dict[str, np.ndarray] = {"t": np.asarray(tr.t)[:n]}
    units = {"t": "s"}
    for name, values, unit in (
        ("qdot", qdot, "rad/s"),
        ("angle", np.vstack([start, np.cumsum(qdot * dt, axis=0)])[:n], "rad"),
        *((("ctrl", ctrl, "rad/s"),
           ("setpoint", np.vstack([start, np.cumsum(ctrl * dt, axis=0)])[:n], "rad"))
          if playback.actuator == "intvelocity" else ()),
    ):  # fmt: skip
        for j, pair in enumerate(("x", "y")):
            cols[f"{name}_{pair}"] = values[:, j]
            units[f"{name}_{pair}"] = unit
    return cols, units


def csv_text(cols: dict[str, np.ndarray], units: dict[str, str] | None = None) -> str:
    """CSV of named columns (floats written exactly, with ``repr``); the header names carry
    their unit from ``units`` as ``name [unit]``."""
    names = list(cols)
    # Column by column, one ``repr`` per float through ``map``: a play's commands table is 80k
    # rows × 9 columns, and a per-cell dtype test and float() took 1.6 s of a 10 s play.
    text = [list(map(repr if cols[k].dtype.kind == "f" else str, cols[k].tolist())) for k in names]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([unit_name(n, (units or {}).get(n, "")) for n in names])
    if all(cols[k].dtype.kind in "fiub" for k in names):  # numbers need no quoting
        buf.write("".join(f"{line}\n" for line in map(",".join, zip(*text, strict=True))))
    else:
        w.writerows(zip(*text, strict=True))
    return buf.getvalue()


def unit_name(name: str, unit: str) -> str:
    """``"t [s]"``; the bare name without a unit."""
    return f"{name} [{unit}]" if unit else name


def npz_bytes(arrays: dict[str, np.ndarray], units: dict[str, str] | None = None) -> bytes:
    """A compressed ``.npz`` of named arrays, in memory, with a ``units`` entry when given."""
    buf = io.BytesIO()
    extra = {} if units is None else {"units": units_entry(units)}
    np.savez_compressed(buf, allow_pickle=False, **arrays, **extra)
    return buf.getvalue()


# ----------------------------------------------------------------------------------------------
# All-or-nothing output folders


def _owned(folder: Path) -> set[str] | None:
    """The names the project wrote in ``folder`` (its manifest, or the legacy names), or None
    when the folder holds something else."""
    entries = {p.name for p in folder.iterdir()}
    manifest = folder / MANIFEST
    if manifest.is_file() or manifest.is_symlink():
        try:  # a manifest that is not a regular file of the folder is not the project's
            text = read_regular(manifest, limit=JSON_MAX_BYTES, inside=folder)
            owned = set(json.loads(text)["files"])
        except (OSError, ValueError, KeyError, TypeError, RecursionError):
            return None
        owned |= {MANIFEST, PREVIOUS}
    else:
        owned = set(LEGACY_FILES)
    return entries if entries <= owned else None


def check_output_folder(out: Path) -> None:
    """Raise :class:`OutputError` unless ``out`` can receive a run: a folder that does not exist
    yet (its parent is made) or holds only files the project wrote."""
    if out.exists() or out.is_symlink():
        if not out.is_dir() or out.is_symlink():
            raise OutputError(f"--out {str(out)!r} exists and is not a folder")
        if _owned(out) is None:
            foreign = sorted(printable(p.name) for p in out.iterdir())[:5]
            raise OutputError(
                f"--out {str(out)!r} holds files sphere-rotors did not write ({', '.join(foreign)}"
                "...): choose an empty or new folder"
            )


def _stale(stage: Path) -> bool:
    """A staging folder whose run is gone: its owner file is not locked (the kernel releases
    the lock of a killed process), or it has none and is older than :data:`STALE_SECONDS`."""
    try:
        fd = os.open(stage / OWNER, os.O_RDWR | os.O_NOFOLLOW | os.O_CLOEXEC)
    except FileNotFoundError:
        return time.time() - stage.lstat().st_mtime > STALE_SECONDS
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False  # a live run holds it
    finally:
        os.close(fd)
    return True


def remove_stale_staging(out: Path) -> list[Path]:
    """Remove the staging folders that killed runs (SIGKILL, a power cut) left next to ``out``;
    returns them. Only folders named as :class:`OutputFolder` names its own are considered."""
    removed = []
    pattern = f".{glob.escape(out.name)}.*.staging"
    for p in out.parent.glob(pattern) if out.parent.is_dir() else []:
        with contextlib.suppress(OSError):
            if stat.S_ISDIR(p.lstat().st_mode) and _stale(p):
                shutil.rmtree(p)
                removed.append(p)
    return removed


class OutputFolder:
    """An output folder written all or nothing.

    ``with OutputFolder(out) as folder:`` creates the staging folder next to ``out`` at once
    (raising :class:`OutputError` if that place is unusable), files are written with
    :meth:`write` or into :meth:`path`, and :meth:`commit` puts the complete set in place. Leaving
    the block without a commit (an exception, Ctrl-C, SIGTERM handled as an exception) removes the
    staging folder and leaves ``out`` as it was.
    """

    def __init__(self, out: str | Path) -> None:
        self.out = Path(out)
        self.stage: Path | None = None
        self.files: list[str] = []
        self.folders: list[str] = []
        self.committed = False
        #: Paths that could not be removed after the commit (e.g. an immutable file in the run
        #: before the previous one); the new run is complete regardless.
        self.leftovers: list[Path] = []
        self._owner: int | None = None
        self._forget: Callable[[], None] = lambda: None

    def __enter__(self) -> OutputFolder:
        check_output_folder(self.out)
        remove_stale_staging(self.out)
        try:
            self.out.parent.mkdir(parents=True, exist_ok=True)
            self.stage = Path(
                tempfile.mkdtemp(
                    prefix=f".{self.out.name}.", suffix=".staging", dir=self.out.parent
                )
            )
            self._forget = removed_if_ended(self.stage)  # by a process ended mid-solve too
            self._owner = os.open(self.stage / OWNER, os.O_RDWR | os.O_CREAT | os.O_EXCL
                                  | os.O_CLOEXEC, 0o600)  # fmt: skip
            fcntl.flock(self._owner, fcntl.LOCK_EX)
        except OSError as e:
            self._release()
            raise OutputError(
                f"--out {str(self.out)!r}: cannot write there ({e.strerror})"
            ) from None
        os.chmod(self.stage, 0o777 & ~umask())
        return self

    def _release(self) -> None:
        """Drop the owner file's lock and remove it (it is not part of the output)."""
        if self._owner is not None:
            os.close(self._owner)
            self._owner = None
            if self.stage is not None:
                with contextlib.suppress(OSError):
                    (self.stage / OWNER).unlink()

    def __exit__(self, kind: object, exc: object, tb: object) -> None:
        if isinstance(exc, OSError) and self.stage is not None and exc.filename:
            # A file that could not be written is named by its place in --out (the staging
            # folder is removed here).
            with contextlib.suppress(ValueError, TypeError):
                exc.filename = str(self.out / Path(exc.filename).relative_to(self.stage))
        self._release()
        if self.stage is not None and self.stage.exists():
            shutil.rmtree(self.stage, ignore_errors=True)
        self._forget()

    def path(self, name: str) -> Path:
        """Where to write the file ``name`` (inside the staging folder); it becomes part of the
        output."""
        assert self.stage is not None, "use OutputFolder as a context manager"
        if name not in self.files:
            self.files.append(name)
        return self.stage / name

    @contextlib.contextmanager
    def writing(self, name: str) -> Iterator[Path]:
        """:meth:`path` for a writer of the block: an :class:`OSError` of the block that names
        no file (the disk full, the file too large) names ``out/name``."""
        with names_file(self.out / name):
            yield self.path(name)

    def folder(self, name: str) -> Path:
        """Where a sub-folder of the output goes (inside the staging folder; not created): one
        run folder of several, itself written all or nothing (``OutputFolder(folder.folder(n))``),
        committed with the rest."""
        assert self.stage is not None, "use OutputFolder as a context manager"
        if name not in self.folders:
            self.folders.append(name)
        return self.stage / name

    def write(self, name: str, data: bytes | str) -> Path:
        """Write one file of the output."""
        with self.writing(name) as p:
            p.write_bytes(data.encode("utf-8") if isinstance(data, str) else data)
        return p

    def commit(self) -> dict[str, Path]:
        """Put the staged files in place as ``out``: the run in ``out`` (if any) moves, whole,
        into the new folder's ``.previous/``, then the new folder takes its place (two renames;
        on failure the previous run is put back). Returns the final paths."""
        assert self.stage is not None
        raise_if_stopped()  # after a signal nothing complete-looking is put in place
        check_output_folder(self.out)  # nothing foreign appeared meanwhile
        missing = [n for n in self.files if not (self.stage / n).is_file()]
        missing += [n for n in self.folders if not (self.stage / n).is_dir()]
        if missing:
            raise OutputError(f"internal: staged files missing: {missing}")
        names = sorted(self.files + self.folders)
        with names_file(self.out / MANIFEST):
            (self.stage / MANIFEST).write_text(json_text({"files": names}), "utf-8")
        mode = 0o666 & ~umask()
        for p in self.stage.iterdir():
            if not p.is_dir():  # a sub-folder keeps the mode its own commit gave it
                os.chmod(p, mode)
        previous = self.stage / PREVIOUS
        self._release()
        had_previous = self.out.exists()
        if had_previous and not any(self.out.iterdir()):
            self.out.rmdir()  # an empty folder holds no run to keep
            had_previous = False
        if had_previous:
            with names_file(self.out):
                os.replace(self.out, previous)
        try:
            with names_file(self.out):
                os.replace(self.stage, self.out)
        except BaseException:
            if had_previous:  # put the previous complete result back
                os.replace(previous, self.out)
            raise
        self.committed = True
        older = self.out / PREVIOUS / PREVIOUS  # one generation is kept
        if older.exists():
            shutil.rmtree(older, ignore_errors=True)
            if older.exists():
                self.leftovers.append(older)
        return {n: self.out / n for n in self.files + self.folders}
