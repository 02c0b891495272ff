"""The stop-and-replan loop's stall rule, measured on recorded runs: when would it end them?

A run's *progress* is where each of its plans began (``FeedbackResult.progress``: the error to
the goal, the plan's duration, the loop's phase). The stall rule
(:func:`~sphere_rotors.simulation.stall.stalled`, ``[feedback] stall_plans``) ends a run at
the first plan where the recent plans of its phase made no progress. It depends only on what came
before, so on a run recorded without it (``stall_plans = 0``) the plan where it would have fired
is the plan where a run with it ends, and everything before is the same run (the loop is
deterministic).

    # record: cases run with the rule off, one JSON line each (a file already holding a case
    # skips it, so a stopped recording resumes)
    .venv/bin/python scripts/measure_stall.py record runs.jsonl robustness:0-39 \\
        robustness_physical_com:0-15 robustness_physical_lag:0-15 closed-loop
    # judge: for each window, the passing runs it would have ended (false stops) and, for the
    # failing ones, the plans it would have saved
    .venv/bin/python scripts/measure_stall.py judge runs.jsonl more.jsonl --windows 6 8 10 12
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


#: The floor of a run recorded before the floor was (the goal tolerance: the raw path's bar).
TOLERANCE = 1e-3


def fires(progress: list[list], window: int, floor: float = 0.0) -> int | None:
    """The plan (0-based) at whose start :func:`~sphere_rotors.simulation.stall.stalled`
    ends the run, or None."""
    from sphere_rotors.simulation.stall import PlanStart, stalled

    starts = [PlanStart(float(e), float(t), bool(r)) for e, t, r in progress]
    for i in range(len(starts)):
        if stalled(starts[: i + 1], window, floor) is not None:
            return i
    return None


def _cases(selection: list[str]) -> list[tuple[str, dict]]:
    from sphere_rotors.batch.spec import CAMPAIGN_DIR, load_spec

    out = []
    for item in selection:
        if item == "closed-loop":
            sys.path.insert(0, str(Path(__file__).parent))
            from measure_closed_loop import CASES

            for name, (start, goal, k_scale, mu) in CASES.items():
                data = {"name": f"cl_{name}", "start": start, "goal": goal,
                        "simulation": {"closed_loop": True, "planner_k_scale": k_scale}}  # fmt: skip
                if mu is not None:
                    data["robot"] = {"friction": mu}
                out.append((f"closed-loop:{name}", data))
            continue
        camp, _, ids = item.partition(":")
        spec = load_spec(CAMPAIGN_DIR / f"{camp}.toml")
        lo, _, hi = ids.partition("-")
        for i in range(int(lo), int(hi or lo) + 1):
            out.append((f"{camp}:{i}", dict(spec.case(i))))
    return out


def record(path: Path, selection: list[str]) -> int:
    from sphere_rotors.io.scenario_files import parse_scenario
    from sphere_rotors.simulation.pipeline import run_pipeline

    done = set()
    if path.exists():
        done = {json.loads(line)["case"] for line in path.read_text().splitlines() if line}
    for key, data in _cases(selection):
        if key in done:
            continue
        data["feedback"] = dict(data.get("feedback", {}), stall_plans=0)  # the rule off
        wall = time.perf_counter()
        run = run_pipeline(parse_scenario(data, name=str(data["name"])))
        cl = run.closed_loop
        assert cl is not None, key
        row = {"case": key, "passed": bool(run.passed), "status": cl.status.value,
               "plans": int(cl.iterations["plans"]), "motion": float(cl.trace.t[-1]),
               "wall": time.perf_counter() - wall, "progress": [list(p) for p in cl.progress], "floor": cl.verdict_tolerance,
               "cause": run.cause}  # fmt: skip
        with path.open("a") as f:
            f.write(json.dumps(row) + "\n")
        print(f"{key:32s} {row['passed']!s:5s} plans {row['plans']:4d} "
              f"wall {row['wall']:6.1f} s  {run.cause[:100]}", flush=True)  # fmt: skip
    return 0


def judge(paths: list[Path], windows: list[int]) -> int:
    rows = [json.loads(line) for p in paths for line in p.read_text().splitlines() if line]
    passed = [r for r in rows if r["passed"]]
    failed = [r for r in rows if not r["passed"]]
    print(
        f"{len(rows)} runs: {len(passed)} passed, {len(failed)} failed; rule: stalled() (window: "
        "the final approach's; the receding phase's is RECEDING_WINDOW times it)"
    )
    print(f"{'window':>6s} {'false stops':>11s} {'failed ended':>12s} {'plans saved':>11s} "
          f"{'of':>6s}  false-stopped runs")  # fmt: skip
    for w in windows:
        false = [
            r["case"]
            for r in passed
            if fires(r["progress"], w, r.get("floor", TOLERANCE)) is not None
        ]
        ended = [(r, fires(r["progress"], w, r.get("floor", TOLERANCE))) for r in failed]
        ended = [(r, i) for r, i in ended if i is not None]
        saved = sum(r["plans"] - i for r, i in ended)
        total = sum(r["plans"] for r in failed)
        print(f"{w:6d} {len(false):11d} {len(ended):6d}/{len(failed):<5d} {saved:11d} "
              f"{total:6d}  {', '.join(false)}")  # fmt: skip
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("record", help="run cases with the rule off and keep their progress")
    rec.add_argument("file", type=Path)
    rec.add_argument("cases", nargs="+",
                     help="<campaign>:<first>-<last> (a shipped spec's cases) or closed-loop")  # fmt: skip
    jd = sub.add_parser("judge", help="where the rule would end the recorded runs")
    jd.add_argument("files", type=Path, nargs="+")
    jd.add_argument("--windows", type=int, nargs="+", default=[6, 8, 10, 12, 15, 20])
    args = ap.parse_args()
    if args.command == "record":
        return record(args.file, args.cases)
    return judge(args.files, args.windows)


if __name__ == "__main__":
    sys.exit(main())
