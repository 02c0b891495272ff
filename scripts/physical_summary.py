"""The figures of issue 34's "What must hold" from a physical campaign's folder (Markdown).

The campaign report (``OUT/report/report.md``) gives the success rate with its Wilson interval
and the open loop beside it. This adds what it does not: the closed loop's executed time over
the open-loop minimum time (the stop loop's rows carry no ``closed_loop_time_ratio``; the hold
is left out), the filter's accuracy, the failures grouped by the gates that failed with the
fault levels of each, and, for a grid spec, the success of every grid cell.

    .venv/bin/python scripts/physical_summary.py /tmp/phys/physical
    .venv/bin/python scripts/physical_summary.py out/campaigns/robustness_physical_com --grid
"""

from __future__ import annotations

import argparse
import math
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from sphere_rotors.batch.report import wilson_interval
from sphere_rotors.batch.spec import CampaignError
from sphere_rotors.batch.store import read_results

#: A failed check's clause (of the row's ``cause``) → the gate it belongs to, first match wins.
GATES = (
    ("plan budget exhausted", "plan budget (max_replans)"),
    ("no progress in", "stall (stall_plans)"),
    ("hold", "hold"),
    ("error to the goal", "goal"),
    ("error to plan", "tracking"),
    ("friction demand", "friction"),
    ("slip", "slip"),
    ("normal force", "contact"),
)
DEG = 180 / math.pi


def gates(cause: str | None) -> list[str]:
    """The gates named by a row's cause, in first-seen order (the unknown clauses as written)."""
    out: list[str] = []
    for clause in (cause or "").split("; "):
        gate = next((g for key, g in GATES if key in clause), clause.split(":")[0][:60])
        if gate and gate not in out:
            out.append(gate)
    return out


def faults_of(r: dict, rolling_mass: float) -> str:
    """The fault levels of a row that matter most, in the issue's units (the push as the
    centre's speed change, impulse / ``rolling_mass``)."""
    com = 1e3 * math.hypot(r["fault_com_offset_x"], r["fault_com_offset_y"]) * r["model_R"]
    push = r["fault_push_impulse"] / rolling_mass
    sx, sy = (r.get(f"fault_speed_scale_{a}") or 1.0 for a in "xy")  # absent: an older folder
    return (f"attitude {r['fault_attitude_noise'] * DEG:.2f}°, CoM {com:.1f} mm, lag "
            f"{1e3 * r['fault_actuator_lag']:.0f} ms, speed × {sx:.3f}/{sy:.3f}, k × {r['fault_plant_k_scale']:.2f}, push "
            f"{push:.2f} m/s, μ {r['model_mu']:.2f}")  # fmt: skip


def ratio(r: dict) -> float:
    """Executed closed-loop time (the hold left out) / the open-loop minimum time."""
    hold = r.get("closed_loop_hold_time") or 0.0
    ol = (r.get("plan_duration") or math.nan) * (r.get("time_scale") or 1.0)
    return ((r.get("closed_loop_duration") or math.nan) - hold) / ol


def summary(rows: list[dict], rolling_mass: float) -> list[str]:
    n, k = len(rows), sum(bool(r["passed"]) for r in rows)
    lo, hi = wilson_interval(k, n)
    ko = sum(bool(r["open_loop_reached"]) for r in rows)
    olo, ohi = wilson_interval(ko, n)
    ratios = np.array([ratio(r) for r in rows])
    ok = np.isfinite(ratios)
    att = np.array([r["closed_loop_estimator_attitude_rms"] or math.nan for r in rows])
    pos = np.array([r["closed_loop_estimator_position_rms"] or math.nan for r in rows])
    secs = np.array([r["seconds"] or math.nan for r in rows])
    lines = [
        f"- closed loop passed (goal, hold, every gate): {k}/{n} = {k / n:.3f}, 95 % Wilson "
        f"interval {lo:.3f} – {hi:.3f}",
        f"- open loop on the same plant reached the goal: {ko}/{n}, {olo:.3f} – {ohi:.3f}",
        f"- executed / open-loop minimum time: median {np.median(ratios[ok]):.2f} "
        f"(range {ratios[ok].min():.2f} – {ratios[ok].max():.2f}, {ok.sum()} cases)"
        if ok.any() else "- executed / open-loop minimum time: no case",
        f"- filter vs truth: attitude RMS median {np.nanmedian(att) * DEG:.3f}°, position RMS "
        f"median {np.nanmedian(pos) * 1e3:.2f} mm",
        f"- wall time per case: median {np.nanmedian(secs):.0f} s, max {np.nanmax(secs):.0f} s",
    ]  # fmt: skip
    failed = [r for r in rows if not r["passed"]]
    if failed:
        count = Counter(g for r in failed for g in gates(r["cause"]))
        lines += ["", "| gate failed | cases |", "|---|---|"]
        lines += [f"| {g} | {c} |" for g, c in count.most_common()]
        lines += ["", "| case | distance [m] | gates | plans | faults |", "|---|---|---|---|---|"]
        lines += [f"| {r['case_id']} | {r['distance']:.2f} | {', '.join(gates(r['cause']))} | "
                  f"{r['closed_loop_iterations']} | {faults_of(r, rolling_mass)} |" for r in failed]  # fmt: skip
    return lines


def grid(rows: list[dict]) -> list[str]:
    """Success per (attitude noise, the other grid fault) cell."""
    # The grid spec's other fault: the lag grid's name says it (its first cases share a lag).
    other = "fault_actuator_lag" if "lag" in str(rows[0].get("name")) else "fault_com_offset_x"
    unit, scale = ("CoM offset [mm]", 1e3) if "com" in other else ("lag [ms]", 1e3)
    cells: dict[tuple[float, float], list[bool]] = {}
    for r in rows:
        cells.setdefault((r["fault_attitude_noise"], r[other]), []).append(bool(r["passed"]))
    cols = sorted({b for _, b in cells})
    lines = [f"| attitude noise \\ {unit} | " + " | ".join(f"{scale * b:g}" for b in cols) + " |",
             "|---|" + "---|" * len(cols)]  # fmt: skip
    for a in sorted({a for a, _ in cells}):
        v = [cells.get((a, b), []) for b in cols]
        lines.append(f"| {a * DEG:.2f}° | " + " | ".join(f"{sum(x)}/{len(x)}" if x else "–"
                                                        for x in v) + " |")  # fmt: skip
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path, help="a campaign folder")
    ap.add_argument("--grid", action="store_true", help="also the success per grid cell")
    args = ap.parse_args(argv)
    try:
        rows = sorted(read_results(args.folder).to_pylist(), key=lambda r: r["case_id"])
    except (CampaignError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if not rows:
        print(f"error: {args.folder}: no rows yet", file=sys.stderr)
        return 2
    from sphere_rotors.simulation.robot import build_robot

    p = build_robot().physical  # a push J at the centre changes its speed by J / (M + Jzz/R²)
    lines = summary(rows, p.M + p.Jzz / p.R**2)
    print("\n".join(lines + (["", *grid(rows)] if args.grid else [])))
    return 0


if __name__ == "__main__":
    sys.exit(main())
