"""The result store of a campaign: rows streamed as Parquet part files, consolidated at the end,
read back for resume; the campaign folder's state file and its lock."""

from __future__ import annotations

import contextlib
import fcntl
import json
import re
from collections.abc import Iterator
from pathlib import Path

from ..app.atomic import atomic_path, write_atomic
from ..app.jsonio import json_text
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
    """

    def __init__(self, out: Path, spec_hash: str) -> None:
        self.out = Path(out)
        self.parts = self.out / PARTS_DIR
        self.hash = spec_hash

    def _part_files(self) -> list[Path]:
        if not self.parts.is_dir():
            return []
        found = [(int(m.group(1)), p) for p in self.parts.iterdir()
                 if (m := _PART.fullmatch(p.name))]  # fmt: skip
        return [p for _, p in sorted(found)]

    def _check(self, path: Path) -> None:
        """Refuse a part written for another spec (its footer's ``spec_hash``; the rows are not
        read)."""
        import pyarrow.parquet as pq

        meta = pq.read_schema(path).metadata or {}
        got = meta.get(b"spec_hash", b"").decode()
        if got != self.hash:
            raise CampaignError(
                f"{path}: written for another spec (hash {got[:12] or '?'}, this spec "
                f"{self.hash[:12]}); use a new --out"
            )

    def _dataset(self):
        """The consolidated file and the parts, in that order, as one ``pyarrow.dataset`` of
        this version's schema (a folder written with the option columns in another order
        resumes: the columns are matched by name); None when there are none."""
        import pyarrow.dataset as ds

        files = [self.out / RESULTS_FILE] if (self.out / RESULTS_FILE).is_file() else []
        files += self._part_files()
        if not files:
            return None
        for p in files:
            self._check(p)
        return ds.dataset([str(p) for p in files], schema=arrow_schema(), format="parquet")

    def table(self, cases: int | None = None, columns: list[str] | None = None):
        """Every row, one per case id (sorted), optionally only ids below ``cases`` and only
        ``columns`` (read from the files: the others are not decoded)."""
        import pyarrow as pa

        data = self._dataset()
        names = columns if columns is not None else arrow_schema().names
        if data is None:
            return arrow_schema().empty_table().select(names)
        key = [c for c in ("case_id", "lost") if c not in names]
        # Rows come in file order (later parts after earlier ones): the last row wins.
        t = data.to_table(columns=[*names, *key])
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
        return t.take(pa.array(order, type=pa.int64())).select(names)

    def done(self) -> set[int]:
        """Case ids with a row that is not lost (only those two columns are read)."""
        t = self.table(columns=["case_id", "lost"])
        return {c for c, lo in zip(t.column("case_id").to_pylist(), t.column("lost").to_pylist(),
                                   strict=True) if not lo}  # fmt: skip

    def append(self, rows: list[dict]) -> Path | None:
        """Write ``rows`` as the next part file (atomically)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        if not rows:
            return None
        self.parts.mkdir(parents=True, exist_ok=True)
        files = self._part_files()
        seq = int(_PART.fullmatch(files[-1].name).group(1)) + 1 if files else 0  # type: ignore[union-attr]
        path = self.parts / f"part-{seq:05d}.parquet"
        table = pa.Table.from_pylist(rows, schema=self._schema())
        with atomic_path(path) as tmp:
            pq.write_table(table, tmp)
        return path

    def _schema(self):
        return arrow_schema().with_metadata({"spec_hash": self.hash, "version": __version__})

    def consolidate(self, cases: int) -> Path:
        """Write every row into ``results.parquet`` (sorted by case id) and remove the parts."""
        import pyarrow.parquet as pq

        parts = self._part_files()
        table = self.table(cases).cast(self._schema())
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
    return ResultStore(out, state["spec_hash"]).table(state["cases"])


def read_state(out: Path) -> dict | None:
    """The campaign folder's state file (spec, hash, seed, cases), or None when there is none."""
    p = out / STATE_FILE
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise CampaignError(f"{p}: unreadable ({e})") from None


@contextlib.contextmanager
def locked(out: Path) -> Iterator[None]:
    """One campaign process per folder (an advisory lock on ``out/.lock``)."""
    out.mkdir(parents=True, exist_ok=True)
    with open(out / ".lock", "w") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise CampaignError(f"--out {str(out)!r}: another campaign is running there") from None
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def check_new_folder(out: Path) -> None:
    """Refuse a folder that exists and is not a campaign's (a lock file alone is allowed)."""
    if out.exists() and (not out.is_dir() or any(p.name != ".lock" for p in out.iterdir())):
        raise CampaignError(
            f"--out {str(out)!r} exists and is not a campaign folder: choose a new one"
        )


def prepare_folder(spec: CampaignSpec, out: Path) -> dict:
    """Create or check the campaign folder: a new one gets ``campaign.json`` (spec, hash, seed);
    an existing one must hold the same spec (else :class:`CampaignError`)."""
    state = read_state(out) if out.is_dir() else None
    if state is None:
        check_new_folder(out)
        state = {"name": spec.name, "spec_hash": spec.hash, "seed": spec.seed,
                 "cases": spec.cases, "spec": spec.data, "spec_version": SPEC_VERSION,
                 "sphere_rotors": __version__}  # fmt: skip
    elif state.get("spec_hash") != spec.hash:
        raise CampaignError(
            f"--out {str(out)!r} holds a campaign of another spec (hash "
            f"{str(state.get('spec_hash'))[:12]}, this spec {spec.hash[:12]}): the spec changed; "
            "use a new --out, or restore the spec"
        )
    state["cases"] = spec.cases
    write_atomic(out / STATE_FILE, json_text(state))
    return state
