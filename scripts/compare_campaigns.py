"""Compare two folders of one campaign spec row by row: which cases changed, and how.

After a change to the planner or the closed loop, run the campaign into a new folder and compare
it with the previous one: a case is *identical* when every compared column is equal (NaN equals
NaN), else it is listed with its old and new values. Rows are read as the campaign reads them
(``batch.store.read_results``: one per case, a lost row only where no other exists). Exit code 1
when a case differs, 2 on bad input (not a campaign folder, or folders of different specs).

    .venv/bin/python scripts/compare_campaigns.py out/campaigns/robustness /tmp/robustness_new
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from sphere_rotors.batch.spec import CampaignError
from sphere_rotors.batch.store import read_results

#: The columns compared: the outcome and the figures a README quotes.
COLUMNS = ("status", "passed", "plan_method", "plan_duration", "goal_error",
           "closed_loop_passed", "closed_loop_iterations", "closed_loop_goal_error",
           "closed_loop_tracking_error", "closed_loop_duration")  # fmt: skip


def rows(folder: Path) -> dict[int, dict]:
    """The campaign's rows in ``folder``, by case id."""
    return {r["case_id"]: r for r in read_results(folder).to_pylist()}


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old", type=Path)
    ap.add_argument("new", type=Path)
    args = ap.parse_args(argv)
    try:
        a, b = rows(args.old), rows(args.new)
    except CampaignError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    hashes = [{r["spec_hash"] for r in x.values()} for x in (a, b)]
    if hashes[0] != hashes[1]:
        old, new = (", ".join(sorted(h)) for h in hashes)
        print(f"error: the folders hold different specs ({old} and {new})", file=sys.stderr)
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
