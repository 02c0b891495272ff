"""Compare two folders of one campaign spec row by row: which cases changed, and how.

After a change to the planner or the closed loop, run the campaign into a new folder and compare
it with the previous one: a case is *identical* when every compared column is equal (NaN equals
NaN), else it is listed with its old and new values. Exit code 1 when a case differs, 2 on bad
input (a folder without rows).

    .venv/bin/python scripts/compare_campaigns.py out/campaigns/robustness /tmp/robustness_new
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import pyarrow.parquet as pq

#: The columns compared: the outcome and the figures a README quotes.
COLUMNS = ("status", "passed", "plan_method", "plan_duration", "goal_error",
           "closed_loop_passed", "closed_loop_iterations", "closed_loop_goal_error",
           "closed_loop_tracking_error", "closed_loop_duration")  # fmt: skip


def rows(folder: Path) -> dict[int, dict]:
    """Every row of a campaign folder (the consolidated file, then the parts), by case id."""
    files = [folder / "results.parquet"] if (folder / "results.parquet").is_file() else []
    files += sorted((folder / "results").glob("*.parquet"))
    out: dict[int, dict] = {}
    for f in files:
        for r in pq.read_table(f).to_pylist():
            out[r["case_id"]] = r
    return out


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old", type=Path)
    ap.add_argument("new", type=Path)
    args = ap.parse_args(argv)
    a, b = rows(args.old), rows(args.new)
    if not a or not b:
        print(f"error: no rows in {args.old if not a else args.new}", file=sys.stderr)
        return 2
    common = sorted(set(a) & set(b))
    changed = 0
    for cid in common:
        diff = {c: (a[cid].get(c), b[cid].get(c)) for c in COLUMNS
                if not _same(a[cid].get(c), b[cid].get(c))}  # fmt: skip
        if diff:
            changed += 1
            print(f"case {cid}: " + "; ".join(f"{c} {o!r} -> {n!r}" for c, (o, n) in diff.items()))
    passed = [sum(bool(r["passed"]) for r in x.values()) for x in (a, b)]
    print(f"{len(common)} cases in both: {len(common) - changed} identical, {changed} changed; "
          f"passed {passed[0]}/{len(a)} -> {passed[1]}/{len(b)}")  # fmt: skip
    return 1 if changed else 0


if __name__ == "__main__":
    sys.exit(main())
