"""Batch validation: the pipeline (plan, MuJoCo playback, checks, closed loop) on every scenario.

``sphere-rotors validate [SCENARIO ...] [--out DIR] [--json] [--jobs N] [--scheduler ADDRESS]``,
on the Dask engine of :mod:`sphere_rotors.campaign`. Per-coordinate lists are
in the order (ϑ, ϕ, ψ, x, y); errors in ϑ and ψ are modulo 2π. Exit code 0 when every scenario
passes, 1 when one fails (or crashes, recorded with its cause), 2 on bad input: every scenario
is read and validated, and ``--out`` checked, before any is run.
"""

from __future__ import annotations

import argparse
import math
import time
import traceback
from pathlib import Path

from ..app.arguments import UsageError
from ..app.jsonio import json_text
from ..app.outputs import OutputFolder
from ..app.scenario_files import load_scenario, resolve_scenario_path, shipped_scenarios
from ..planning.state import STATE_NAMES
from ..planning.timing import time_plan_report
from ..simulation.pipeline import PipelineResult, run_pipeline

DEFAULT_OUT = Path("out/validation")
DEFAULT_JOBS = 2
#: Keys of a result that are timings (not reproducible).
TIMING_KEYS = ("seconds",)


def _floats(x) -> list[float]:
    return [float(v) for v in x]


def result_row(run: PipelineResult) -> dict:
    """The validation row of one pipeline run (JSON-ready): verdict, plan, errors to plan and
    goal, the check figures, the playback and the closed loop."""
    res, pb, rep, sim = run.plan, run.playback, run.checks, run.scenario.simulation
    mp = run.robot.physical
    row: dict = {"name": run.scenario.name, "physically_possible": mp.physically_possible,
                 "note": mp.note}  # fmt: skip
    row["plan"] = {
        "status": res.status.value, "final_state": _floats(res.final_state),
        "final_error": res.final_error, "duration": res.duration,
        "iterations": {p.name: p.iterations for p in res.parts},
    }  # fmt: skip
    row.update(
        final_state=_floats(pb.final_state),
        max_error=list(rep.max_error), final_error=list(rep.final_error),
        goal_error=run.goal_error, fidelity_error=list(rep.fidelity_error),
        slip_max=rep.slip_max, slip_rms=rep.slip_rms, momentum_drift=rep.momentum_drift,
        realisability_residual=rep.realisability_residual,
        playback=pb.summary(),
        tolerance=sim.tolerance, fidelity_tolerance=sim.fidelity_tolerance,
        checks_passed=rep.passed, reasons=list(rep.reasons),
        executed_duration=pb.executed_duration,
        friction_demand_max=rep.friction_demand_max, mu=rep.mu,
    )  # fmt: skip
    if pb.time_plan is not None:
        row["time_plan"] = time_plan_report(pb.time_plan, max_points=0)
    cl = run.closed_loop
    if cl is not None:
        row["closed_loop"] = {
            "status": cl.status.value, "message": cl.message, "iterations": cl.iterations,
            "final_state": _floats(cl.final_state), "goal_error": _floats(cl.errors),
            "passed": run.closed_loop_passed, "steps": len(cl.trace) - 1,
        }  # fmt: skip
    row["passed"] = run.passed
    row["status"] = "passed" if run.passed else "failed"
    row["cause"] = run.cause
    return row


def validate_scenario(path: str) -> dict:
    """The pipeline on one scenario file; never raises.

    Returns a JSON-ready dict: ``name``, ``passed``, ``status`` (``passed``, ``failed`` or
    ``error``), ``cause``, ``plan`` (its status and ``final_state``), ``final_state`` (MuJoCo's),
    ``max_error`` / ``final_error`` between them (per-coordinate lists), the check figures, and
    ``closed_loop`` when the scenario asks for it (then ``passed`` is the closed loop's).
    """
    wall = time.perf_counter()
    out: dict = {"name": Path(path).stem, "path": str(path), "passed": False, "status": "error"}
    try:
        sc = load_scenario(path)
        out["name"] = sc.name
        out.update(result_row(run_pipeline(sc)))
    except Exception as exc:  # one scenario's crash must not stop the batch
        out["passed"] = False
        out["status"] = "error"
        out["cause"] = f"{type(exc).__name__}: {exc}"
        out["traceback"] = traceback.format_exc(limit=8)
    out["seconds"] = time.perf_counter() - wall
    return out


def run_validation(
    paths: list[str],
    *,
    jobs: int = DEFAULT_JOBS,
    scheduler: str | None = None,
    progress: bool = False,
) -> list[dict]:
    """Validate ``paths`` on the campaign's Dask engine (:mod:`sphere_rotors.campaign`): a local
    cluster of ``jobs`` worker processes (each builds its own robot), or the cluster at
    ``scheduler``; one scenario or ``jobs == 1`` runs in this process. Results in the given
    order; ``progress`` shows a bar with passed / failed counts and an ETA on stderr."""
    from .campaign import ProgressBar, dask_client, run_on_dask

    if jobs < 1:
        raise ValueError(f"jobs must be at least 1, got {jobs}")
    results: list[dict] = [{} for _ in paths]
    bar = ProgressBar(len(paths), desc="validate", unit="scenario", enabled=progress)
    try:
        if scheduler is None and (jobs == 1 or len(paths) == 1):
            for i, p in enumerate(paths):
                results[i] = validate_scenario(p)
                bar.update(results[i]["status"])
            return results
        workers = None if scheduler else min(jobs, len(paths))
        with dask_client(scheduler, workers, dashboard=False) as client:
            for i, r, exc in run_on_dask(client, validate_scenario, paths, prefix="validate"):
                if exc is not None:  # the task never returned (its workers died)
                    r = {"name": Path(paths[i]).stem, "path": str(paths[i]), "passed": False,
                         "status": "error", "cause": f"lost: {type(exc).__name__}: {exc}"}  # fmt: skip
                results[i] = r
                bar.update(r["status"])
    finally:
        bar.close()
    return results


def _fmt(x, spec=".2e") -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def table(results: list[dict]) -> str:
    """A Markdown table of the results."""
    head = ("| scenario | physically possible | status | final error | max error | fidelity | "
            "slip max [m/s] | friction demand / μ | momentum drift | time law | motion [s] | "
            "closed loop | cause |")  # fmt: skip
    lines = [head, "|" + "---|" * 13]
    for r in results:
        cl = r.get("closed_loop")
        cl_txt = "-" if not cl else f"{cl['status']} {_fmt(max(cl['goal_error']))}"
        pbk = r.get("playback", {})
        pp = r.get("physically_possible")
        pp_txt = "-" if pp is None else ("yes" if pp else f"no: {r.get('note', '')}")
        tp = r.get("time_plan")
        law = f"uniform × {_fmt(pbk.get('time_scale'), 'g')}" if tp is None else tp["law"]
        mu, fd = r.get("mu"), r.get("friction_demand_max")
        fd_txt = "-" if fd is None or not mu else _fmt(fd / mu, ".3f")

        def worst(key: str, r: dict = r) -> float | None:
            return max(r[key]) if key in r else None

        lines.append(
            f"| {r['name']} | {pp_txt} | {r['status']} | {_fmt(worst('final_error'))}"
            f" | {_fmt(worst('max_error'))} | {_fmt(worst('fidelity_error'))}"
            f" | {_fmt(r.get('slip_max'))} | {fd_txt} | {_fmt(r.get('momentum_drift'))}"
            f" | {law} | {_fmt(r.get('executed_duration'), '.1f')} | {cl_txt}"
            f" | {r.get('cause', '')[:160]} |"
        )
    return "\n".join(lines)


def report_texts(results: list[dict]) -> dict[str, str]:
    """``validation.json`` and ``validation.md`` of the results."""
    payload = {"passed": all(r["passed"] for r in results), "scenarios": results,
               "coordinates": list(STATE_NAMES)}  # fmt: skip
    md = (
        "# MuJoCo validation\n\nPer coordinate (ϑ, ϕ, ψ, x, y), ϑ and ψ modulo 2π; largest shown. "
        "final/max error: MuJoCo vs the plan's prediction; fidelity: MuJoCo vs the reduced model "
        "driven by MuJoCo's rotor angles.\n\n" + table(results) + "\n"
    )
    return {"validation.json": json_text(payload, indent=1), "validation.md": md}


def write_reports(results: list[dict], out_dir: Path) -> tuple[Path, Path]:
    """``validation.json`` and ``validation.md`` in ``out_dir``, all or nothing."""
    with OutputFolder(out_dir) as folder:
        for name, text in report_texts(results).items():
            folder.write(name, text)
        files = folder.commit()
    return files["validation.json"], files["validation.md"]


def _json_summary(r: dict) -> dict:
    keys = ("name", "physically_possible", "note", "passed", "status", "cause", "final_state",
            "max_error", "final_error", "goal_error", "fidelity_error", "slip_max", "slip_rms",
            "momentum_drift", "realisability_residual", "friction_demand_max", "mu",
            "executed_duration", "playback", "closed_loop")  # fmt: skip
    out = {k: r[k] for k in keys if k in r}
    out["plan_final_state"] = r.get("plan", {}).get("final_state")
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``validate``."""
    p.add_argument("scenarios", nargs="*", metavar="SCENARIO",
                   help="scenario files or shipped names (default: all shipped)")  # fmt: skip
    p.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, help=f"report folder (default {DEFAULT_OUT})"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--jobs", type=int, default=DEFAULT_JOBS, help="worker processes (default 2)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on the Dask cluster at ADDRESS instead of local workers")  # fmt: skip
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    """Run ``validate``: exit 0 when every scenario passes, 1 otherwise."""
    if args.jobs < 1:
        raise UsageError(f"--jobs must be at least 1, got {args.jobs}")
    paths = [str(resolve_scenario_path(s)) for s in args.scenarios] or [
        str(p) for p in shipped_scenarios()
    ]
    # Bad input is found before the work (exit 2); a scenario that fails or crashes while it
    # runs is a row of the report (exit 1).
    for path in paths:
        sc = load_scenario(path)
        if sc.robot.k == 0.0:
            raise UsageError(
                f"{path}: k = 0 is the hypothetical kinematic case, which has no MuJoCo model "
                "(plan it with `sphere-rotors plan`)"
            )
    with OutputFolder(args.out) as folder:  # an unusable --out is found before the work
        results = run_validation(paths, jobs=args.jobs, scheduler=args.scheduler,
                                 progress=not args.no_progress)  # fmt: skip
        for name, text in report_texts(results).items():
            folder.write(name, text)
        folder.commit()
    ok = all(r["passed"] for r in results)
    if args.json:
        print(json_text({"passed": ok, "scenarios": [_json_summary(r) for r in results]},
                        indent=None), end="")  # fmt: skip
    else:
        print(table(results))
        print(f"\n{sum(r['passed'] for r in results)}/{len(results)} passed; reports in {args.out}")
    return 0 if ok else 1
