"""Compare two output trees number by number: ``plan --json`` files, ``play`` folders, campaigns.

Before a change that must not move a number (a renovation), write the outputs of the old code
into one folder and those of the new code into another, then compare them:

    .venv/bin/python scripts/compare_runs.py /tmp/baseline/main /tmp/baseline/new

Every file of the old tree is read with its twin in the new tree: JSON (``.json``) value by
value, NumPy archives (``.npz``) array by array, CSV (``.csv``) cell by cell, Parquet folders
(``results*.parquet``, ``part-*.parquet``) row by row (by ``case_id``, column by column).
Numbers count as equal only when they are bitwise equal (NaN equals NaN); strings, booleans and
nulls must be equal. Keys whose values are wall-clock or the environment (``--ignore``: timings,
versions) are skipped, and ``--rename OLD=NEW`` pairs a key or column of the old tree with its new
name (``sim_friction=robot_friction``), ``--moved OLD.KEY=NEW.KEY`` a key that moved from one
table to another (``simulation.friction=robot.friction``, in JSON and TOML), and ``--added KEY``
a key or column only the new tree has (counted, not a difference). Scenario files (``.toml``)
are compared value by value too. Prints the files and numbers compared, the largest
absolute difference and every difference (the first ``--show``). Exit code 0 when identical, 1
when something differs, 2 on bad input.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

#: Keys (JSON) and columns (Parquet) that are not reproducible: wall clock, machine, versions.
IGNORE = ("timings_seconds", "plan_seconds", "playback_wall_seconds", "wall_seconds", "seconds",
          "cpu_seconds", "t_robot", "t_planning", "t_playback", "t_checks", "t_closed_loop",
          "worker", "python", "platform", "versions", "sphere_rotors", "started", "finished",
          "elapsed", "wall", "solver_seconds", "argv", "timings")  # fmt: skip
#: Files that are not outputs to compare (logs, pictures, recordings).
SKIP_SUFFIXES = (".png", ".rrd", ".mp4", ".html", ".log", ".md", ".err", ".lock", ".out")


@dataclass
class Tally:
    """What was compared and what differed."""

    files: int = 0
    numbers: int = 0
    values: int = 0
    max_diff: float = 0.0
    diffs: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    added: int = 0
    moved: dict[tuple[str, str], tuple[str, str]] = field(default_factory=dict)
    allowed: set[str] = field(default_factory=set)

    def number(self, where: str, a: float, b: float) -> None:
        self.numbers += 1
        if math.isnan(a) and math.isnan(b):
            return
        if np.float64(a).tobytes() == np.float64(b).tobytes():
            return
        d = abs(a - b) if math.isfinite(a) and math.isfinite(b) else math.inf
        self.max_diff = max(self.max_diff, d)
        self.diffs.append(f"{where}: {a!r} -> {b!r} (|Δ| {d:.3g})")

    def value(self, where: str, a: Any, b: Any) -> None:
        self.values += 1
        if a != b:
            self.diffs.append(f"{where}: {str(a)[:80]!r} -> {str(b)[:80]!r}")


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)


def _move(t: Tally, d: dict) -> dict:
    """``d`` with the moved keys (``--moved``) in their new tables."""
    out = dict(d)
    for (os_, ok), (ns, nk) in t.moved.items():
        old = out.get(os_)
        if isinstance(old, dict) and ok in old:
            out[os_] = {k: v for k, v in old.items() if k != ok}
            if not out[os_]:
                del out[os_]
            out[ns] = {**out.get(ns, {}), nk: old[ok]}
    return out


def compare_values(t: Tally, where: str, a: Any, b: Any, ignore: set[str],
                   rename: dict[str, str]) -> None:  # fmt: skip
    """Compare two JSON-like values recursively."""
    if isinstance(a, dict) and isinstance(b, dict):
        a = _move(t, a)
        for k, va in a.items():
            if k in ignore:
                continue
            kb = rename.get(k, k)
            if kb not in b:
                t.missing.append(f"{where}/{k}")
                continue
            compare_values(t, f"{where}/{k}", va, b[kb], ignore, rename)
        extra = set(b) - {rename.get(k, k) for k in a} - ignore
        t.added += len(extra & t.allowed)
        t.missing += [f"{where}/{k} (new only)" for k in sorted(extra - t.allowed)]
        return
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        if len(a) != len(b):
            t.diffs.append(f"{where}: length {len(a)} -> {len(b)}")
            return
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            compare_values(t, f"{where}[{i}]", x, y, ignore, rename)
        return
    if _is_number(a) and _is_number(b):
        t.number(where, float(a), float(b))
        return
    t.value(where, a, b)


def compare_arrays(t: Tally, where: str, a: np.ndarray, b: np.ndarray) -> None:
    if a.shape != b.shape or a.dtype != b.dtype:
        t.diffs.append(f"{where}: {a.dtype}{a.shape} -> {b.dtype}{b.shape}")
        return
    if a.dtype.kind in "fc":
        t.numbers += a.size
        same = a.tobytes() == b.tobytes()
        if not same:
            bad = ~((a == b) | (np.isnan(a) & np.isnan(b)))
            if bad.any():
                d = np.abs(a[bad] - b[bad])
                t.max_diff = max(
                    t.max_diff, float(np.nanmax(d)) if np.isfinite(d).any() else math.inf
                )
                t.diffs.append(f"{where}: {int(bad.sum())} of {a.size} values differ "
                               f"(largest |Δ| {float(np.max(d)):.3g})")  # fmt: skip
    else:
        t.values += a.size
        if not np.array_equal(a, b):
            t.diffs.append(f"{where}: {a.dtype} values differ")


def _cell(s: str) -> Any:
    try:
        return float(s)
    except ValueError:
        return s


def compare_file(t: Tally, rel: str, a: Path, b: Path, ignore: set[str],
                 rename: dict[str, str]) -> None:  # fmt: skip
    t.files += 1
    if a.suffix == ".json":
        ja, jb = json.loads(a.read_text()), json.loads(b.read_text())
        compare_values(t, rel, ja, jb, ignore, rename)
    elif a.suffix == ".npz":
        with np.load(a, allow_pickle=False) as za, np.load(b, allow_pickle=False) as zb:
            for k in za.files:
                if k not in zb.files:
                    t.missing.append(f"{rel}:{k}")
                    continue
                compare_arrays(t, f"{rel}:{k}", za[k], zb[k])
    elif a.suffix == ".toml":
        ta, tb = tomllib.loads(a.read_text()), tomllib.loads(b.read_text())
        compare_values(t, rel, ta, tb, ignore, rename)
    elif a.suffix == ".csv":
        with a.open() as fa, b.open() as fb:
            ra, rb = list(csv.reader(fa)), list(csv.reader(fb))
        compare_values(t, rel, [[_cell(c) for c in r] for r in ra],
                       [[_cell(c) for c in r] for r in rb], ignore, rename)  # fmt: skip
    else:
        t.value(rel, a.read_bytes(), b.read_bytes())


def _parquet_rows(folder: Path) -> dict[int, dict]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    files = sorted(folder.glob("results*.parquet")) + sorted(folder.rglob("part-*.parquet"))
    tables = [pq.read_table(p) for p in files]
    if not tables:
        return {}
    rows: dict[int, dict] = {}
    for r in pa.concat_tables(tables, promote_options="default").to_pylist():
        if not r.get("lost"):
            rows[r["case_id"]] = r
    return rows


def files_of(root: Path) -> Iterator[Path]:
    for p in sorted(root.rglob("*")):
        if p.is_file() and p.suffix not in SKIP_SUFFIXES and p.suffix != ".parquet":
            yield p


def compare_trees(old: Path, new: Path, ignore: set[str], rename: dict[str, str],
                  t: Tally | None = None) -> Tally:  # fmt: skip
    """Compare every file of ``old`` with its twin in ``new``."""
    t = Tally() if t is None else t
    for a in files_of(old):
        rel = str(a.relative_to(old))
        b = new / rel
        if not b.is_file():
            t.missing.append(rel)
            continue
        compare_file(t, rel, a, b, ignore, rename)
    parquet_folders = sorted({p.parent if p.name.startswith("results") else p.parent.parent
                              for p in old.rglob("*.parquet")})  # fmt: skip
    for fa in parquet_folders:
        rel = str(fa.relative_to(old))
        ra, rb = _parquet_rows(fa), _parquet_rows(new / rel)
        t.files += 1
        for cid in sorted(ra):
            if cid not in rb:
                t.missing.append(f"{rel} case {cid}")
                continue
            compare_values(t, f"{rel} case {cid}", ra[cid], rb[cid], ignore, rename)
    return t


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old", type=Path)
    ap.add_argument("new", type=Path)
    ap.add_argument("--ignore", action="append", default=[],
                    help=f"a key or column to skip, besides {', '.join(IGNORE)}")  # fmt: skip
    ap.add_argument(
        "--rename",
        action="append",
        default=[],
        metavar="OLD=NEW",
        help="a key or column of the old tree and its name in the new one",
    )
    ap.add_argument("--moved", action="append", default=[], metavar="OLD.KEY=NEW.KEY",
                    help="a key that moved between tables")  # fmt: skip
    ap.add_argument("--added", action="append", default=[], metavar="KEY",
                    help="a key or column only the new tree has")  # fmt: skip
    ap.add_argument("--show", type=int, default=40, help="differences printed (default 40)")
    args = ap.parse_args(argv)
    for p in (args.old, args.new):
        if not p.is_dir():
            print(f"error: {p} is not a folder", file=sys.stderr)
            return 2
    try:
        rename = dict(r.split("=", 1) for r in args.rename)
    except ValueError:
        print("error: --rename takes OLD=NEW", file=sys.stderr)
        return 2
    try:
        moved = {tuple(o.split(".", 1)): tuple(n.split(".", 1))
                 for o, n in (m.split("=", 1) for m in args.moved)}  # fmt: skip
    except ValueError:
        print("error: --moved takes OLD.KEY=NEW.KEY", file=sys.stderr)
        return 2
    tally = Tally(moved=moved, allowed=set(args.added))  # type: ignore[arg-type]
    t = compare_trees(args.old, args.new, set(IGNORE) | set(args.ignore), rename, tally)
    print(f"{t.files} files, {t.numbers} numbers and {t.values} other values compared; "
          f"largest |difference| {t.max_diff:.3g}; {len(t.diffs)} differences, "
          f"{len(t.missing)} keys or files in one tree only, {t.added} added keys")  # fmt: skip
    for line in t.diffs[: args.show]:
        print("  differs:", line)
    for line in t.missing[: args.show]:
        print("  only in one:", line)
    return 0 if not t.diffs and not t.missing else 1


if __name__ == "__main__":
    sys.exit(main())
