"""The result store of a campaign: rows streamed as Parquet part files, consolidated at the end,
read back for resume; the campaign folder's state file and its lock."""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import re
import stat
from collections.abc import Iterator, Sequence
from pathlib import Path

from ..app.atomic import atomic_path, write_atomic
from ..app.jsonio import json_text
from ..app.untrusted import JSON_MAX_BYTES, read_regular
from ..version import __version__
from .rows import arrow_schema
from .spec import SPEC_VERSION, CampaignError, CampaignSpec

RESULTS_FILE = "results.parquet"
PARTS_DIR = "results"
STATE_FILE = "campaign.json"
_PART = re.compile(r"part-(\d{5,})\.parquet")


class ResultStore:
    """The rows of a campaign in ``out``: part files ``results/part-XXXXX.parquet`` (each
    written to a temporary name and moved into place) and the consolidated ``results.parquet``.

    A case may appear more than once (a lost row recomputed, a crash between consolidation and
    the removal of the parts); :meth:`table` keeps, per case id, the last row that is not lost.

    A file written by an older version may lack columns added since (a new option, a new
    figure): they are read as nulls, and the folder is written back with this version's schema.
    With ``repair`` (the campaign process, which holds the folder's lock), a file that cannot
    be read (truncated, not Parquet) is set aside, renamed ``NAME.corrupt-N`` and never deleted,
    and its cases count as not done; without it, such a file is a :class:`CampaignError`.
    """

    def __init__(self, out: Path, spec_hash: str, *, repair: bool = False) -> None:
        self.out = Path(out)
        self.parts = self.out / PARTS_DIR
        self.hash = spec_hash
        self.repair = repair
        #: Files set aside by this store (their new paths), and columns found missing.
        self.set_aside: list[Path] = []
        self.missing_columns: set[str] = set()

    def _part_files(self) -> list[Path]:
        if not self.parts.is_dir():
            return []
        found = [(int(m.group(1)), p) for p in self.parts.iterdir()
                 if (m := _PART.fullmatch(p.name))]  # fmt: skip
        return [p for _, p in sorted(found)]

    def _set_aside(self, path: Path) -> None:
        n = 0
        while (dest := path.with_name(f"{path.name}.corrupt-{n}")).exists() or dest.is_symlink():
            n += 1
        os.replace(path, dest)
        self.set_aside.append(dest)

    def _read(self, path: Path):
        """One file's rows in this version's columns, or None when it was set aside."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        if path.is_symlink() or not path.is_file():
            raise CampaignError(f"{path}: not a regular file (a link?); sphere-rotors did not "
                                "write it, remove it or use a new --out")  # fmt: skip
        try:
            t = pq.read_table(path)
        except (pa.ArrowException, OSError) as e:
            if not self.repair:
                raise CampaignError(f"{path}: unreadable ({e})") from None
            self._set_aside(path)
            return None
        meta = t.schema.metadata or {}
        got = meta.get(b"spec_hash", b"").decode()
        if got != self.hash:
            raise CampaignError(
                f"{path}: written for another spec (hash {got[:12] or '?'}, this spec "
                f"{self.hash[:12]}); use a new --out"
            )
        return self._conform(t, path)

    def _conform(self, t, path: Path):
        """``t`` with this version's columns, in its order (a folder written by a version that
        ordered the option columns differently, or had fewer, resumes); a column this version no
        longer knows is kept after them."""
        import pyarrow as pa

        schema = arrow_schema()
        cols, names = [], []
        for f in schema:
            if f.name in t.column_names:
                col = t.column(f.name)
                if col.type != f.type:
                    try:
                        col = col.cast(f.type)
                    except (pa.ArrowException, ValueError):
                        raise CampaignError(
                            f"{path}: column {f.name} is {col.type}, this version writes "
                            f"{f.type}; use a new --out"
                        ) from None
            else:
                self.missing_columns.add(f.name)
                col = pa.nulls(t.num_rows, f.type)
            cols.append(col)
            names.append(f.name)
        for name in t.column_names:
            if name not in schema.names:
                cols.append(t.column(name))
                names.append(name)
        return pa.table(cols, names=names)

    def table(self, cases: int | None = None, columns: list[str] | None = None):
        """Every row, one per case id (sorted), optionally only ids below ``cases`` and only
        ``columns``.

        The files are read one at a time rather than as one ``pyarrow.dataset``: each is checked
        on its own (its spec hash; a corrupt one is set aside, not the whole read failed) and
        brought to this version's columns, which a dataset with a fixed schema cannot do for a
        file that fails to open.
        """
        import pyarrow as pa

        results = self.out / RESULTS_FILE
        files = [results] if results.is_file() or results.is_symlink() else []
        files += self._part_files()
        schema = arrow_schema()
        tables = [t for p in files if (t := self._read(p)) is not None]
        if not tables:
            empty = schema.empty_table()
            return empty if columns is None else empty.select(columns)
        t = pa.concat_tables(tables, promote_options="default")
        ids = t.column("case_id").to_pylist()
        lost = t.column("lost").to_pylist()
        keep: dict[int, int] = {}
        for j, (cid, is_lost) in enumerate(zip(ids, lost, strict=True)):
            if cases is not None and cid >= cases:
                continue
            prev = keep.get(cid)
            if prev is None or not is_lost or lost[prev]:
                keep[cid] = j
        order = [keep[c] for c in sorted(keep)]
        t = t.take(pa.array(order, type=pa.int64()))
        return t if columns is None else t.select(columns)

    def done(self) -> set[int]:
        """Case ids with a row that is not lost."""
        t = self.table()
        return {c for c, lo in zip(t.column("case_id").to_pylist(), t.column("lost").to_pylist(),
                                   strict=True) if not lo}  # fmt: skip

    def highest_case(self) -> int | None:
        """The largest case id with a row (None when there is none)."""
        ids = self.table().column("case_id").to_pylist()
        return max(ids) if ids else None

    def append(self, rows: list[dict]) -> Path | None:
        """Write ``rows`` as the next part file (atomically)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        if not rows:
            return None
        self.parts.mkdir(parents=True, exist_ok=True)
        taken = [int(m.group(1)) for p in self.parts.iterdir()
                 if (m := re.match(r"part-(\d{5,})\.parquet", p.name))]  # fmt: skip
        path = self.parts / f"part-{max(taken, default=-1) + 1:05d}.parquet"
        table = pa.Table.from_pylist(rows, schema=self._schema())
        with atomic_path(path) as tmp:
            pq.write_table(table, tmp)
        return path

    def _schema(self):
        return arrow_schema().with_metadata({"spec_hash": self.hash, "version": __version__})

    def consolidate(self) -> Path:
        """Write every row into ``results.parquet`` (sorted by case id, in this version's
        schema) and remove the parts. No row is dropped: a case id beyond the spec's count
        (a re-run with fewer cases) is kept."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        parts = self._part_files()
        table = self.table()
        known = arrow_schema()
        extra = [table.schema.field(n) for n in table.column_names if n not in known.names]
        schema = pa.schema([*known, *extra], metadata=self._schema().metadata)
        table = table.cast(schema)
        path = self.out / RESULTS_FILE
        with atomic_path(path) as tmp:
            pq.write_table(table, tmp)
        for p in parts:
            p.unlink(missing_ok=True)
        return path


def read_results(out: str | Path):
    """The consolidated rows of the campaign in ``out`` (a pyarrow Table, one row per case)."""
    out = Path(out)
    state = read_state(out)
    if state is None:
        raise CampaignError(f"{out}: no {STATE_FILE} (not a campaign folder)")
    return ResultStore(out, state["spec_hash"]).table()


def _regular(path: Path, what: str) -> bool:
    """``path`` is a regular file (False: it does not exist); a link or anything else is a
    :class:`CampaignError` (it is never followed, read or replaced)."""
    try:
        st = path.lstat()
    except FileNotFoundError:
        return False
    except OSError as e:
        raise CampaignError(f"{path}: cannot read the {what} ({e.strerror})") from None
    if stat.S_ISLNK(st.st_mode):
        raise CampaignError(
            f"{path}: the {what} is a symbolic link; sphere-rotors does not follow links in a "
            "campaign folder (remove it, or use a new --out)"
        )
    if not stat.S_ISREG(st.st_mode):
        raise CampaignError(f"{path}: the {what} is not a regular file")
    return True


def read_state(out: Path) -> dict | None:
    """The campaign folder's state file (spec, hash, seed, cases), or None when there is none."""
    p = out / STATE_FILE
    if not _regular(p, "state file"):
        return None
    try:
        state = json.loads(read_regular(p, limit=JSON_MAX_BYTES, inside=out))
    except (OSError, ValueError, RecursionError) as e:
        raise CampaignError(f"{p}: unreadable ({e}); it is left as it is") from None
    if not isinstance(state, dict) or not isinstance(state.get("spec_hash"), str):
        raise CampaignError(f"{p}: not a campaign state file (no spec_hash); it is left as it is")
    return state


@contextlib.contextmanager
def locked(out: Path) -> Iterator[None]:
    """One campaign process per folder: an advisory lock on ``out/.lock``, a file opened
    without following a link and never truncated (a link or anything that is not a regular
    file there is refused; a file that is there already is locked as it is)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CampaignError(
            f"--out {str(out)!r}: cannot create the folder ({e.strerror})"
        ) from None
    path = out / ".lock"
    _regular(path, "lock file")
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o666)
    except OSError as e:
        if e.errno == errno.ELOOP:  # a link appeared since the check
            raise CampaignError(f"{path}: the lock file is a symbolic link; refused") from None
        raise CampaignError(f"{path}: cannot open the lock file ({e.strerror})") from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise CampaignError(f"{path}: the lock file is not a regular file")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise CampaignError(f"--out {str(out)!r}: another campaign is running there") from None
        try:
            yield
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def check_new_folder(out: Path) -> None:
    """Refuse a folder that exists and is not a campaign's (a lock file alone is allowed)."""
    if out.exists() and not out.is_dir():
        raise CampaignError(f"--out {str(out)!r} exists and is not a folder")
    if out.exists() and any(p.name != ".lock" for p in out.iterdir()):
        raise CampaignError(
            f"--out {str(out)!r} exists and is not a campaign folder: choose a new one"
        )


def folder_cases(spec: CampaignSpec, state: dict | None, store: ResultStore) -> int:
    """The number of cases of the folder: a campaign folder only grows, so a spec asking for
    fewer cases than the folder holds (its ``campaign.json``, or its rows) gets the folder's."""
    held = state.get("cases") if state is not None else None
    held = held if isinstance(held, int) and not isinstance(held, bool) else 0
    top = store.highest_case()
    return max(spec.cases, held, 0 if top is None else top + 1)


def check_same_spec(spec: CampaignSpec, out: Path, state: dict | None) -> None:
    """Refuse a folder that holds a campaign of another spec (``state``: its state file)."""
    if state is not None and state.get("spec_hash") != spec.hash:
        raise CampaignError(
            f"--out {str(out)!r} holds a campaign of another spec (hash "
            f"{str(state.get('spec_hash'))[:12]}, this spec {spec.hash[:12]}): the spec changed; "
            "use a new --out, or restore the spec"
        )


def prepare_folder(spec: CampaignSpec, out: Path, cases: int | None = None, *,
                   set_aside: Sequence[Path] = ()) -> dict:  # fmt: skip
    """Create or check the campaign folder: a new one gets ``campaign.json`` (spec, hash, seed);
    an existing one must hold the same spec (else :class:`CampaignError`). ``cases``: the
    folder's case count (default the spec's); ``set_aside``: files just set aside, recorded in
    the state file (the report lists them)."""
    state = read_state(out) if out.is_dir() else None
    check_same_spec(spec, out, state)
    if state is None:
        check_new_folder(out)
        state = {"name": spec.name, "spec_hash": spec.hash, "seed": spec.seed,
                 "cases": spec.cases, "spec": spec.data, "spec_version": SPEC_VERSION,
                 "sphere_rotors": __version__}  # fmt: skip
    state["cases"] = spec.cases if cases is None else cases
    if set_aside:
        known = [str(p) for p in state.get("set_aside", []) if isinstance(p, str)]
        state["set_aside"] = known + [str(p.relative_to(out)) for p in set_aside]
    write_atomic(out / STATE_FILE, json_text(state))  # replaces the file, never writes through
    return state
