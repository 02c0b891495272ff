"""Batch validation: the pipeline (plan, MuJoCo playback, checks, closed loop) on every scenario.

``sphere-rotors validate [SCENARIO ...] [--out DIR] [--json] [--jobs N] [--scheduler ADDRESS]``,
on the batch's Dask engine (:mod:`sphere_rotors.batch.engine`). Per-coordinate lists are
in the order (ϑ, ϕ, ψ, x, y); errors in ϑ and ψ are modulo 2π. Exit code 0 when every scenario
passes, 1 when one fails (or crashes, recorded with its cause), 2 on bad input: every scenario
is read and validated, and ``--out`` checked, before any is run.
"""

from __future__ import annotations

import argparse
import time
import traceback
from pathlib import Path

from ..io.arguments import UsageError, path_arg
from ..io.jsonio import json_text
from ..io.markdown import clip, fmt
from ..io.markdown import table as markdown_table
from ..io.outputs import OutputFolder
from ..io.scenario_files import load_scenario, resolve_scenario_path, shipped_scenarios
from ..planning.results import figure_of, summary_keys
from ..planning.state import STATE_NAMES
from ..planning.status import Verdict
from ..planning.timing.time_plan import LAW_LABELS, motion_seconds
from ..simulation.pipeline import PipelineResult, run_pipeline
from ..simulation.reports import CheckReport
from . import engine

DEFAULT_OUT = Path("out/validation")
DEFAULT_JOBS = 2
#: Keys of a result that are timings (not reproducible).
TIMING_KEYS = ("seconds",)


#: Keys a validation row has before the run's record: the scenario, the planner, the physical note.
ROW_KEYS = ("name", "planner", "note")


def result_row(run: PipelineResult) -> dict:
    """The validation row of one pipeline run: its record
    (:meth:`~sphere_rotors.simulation.pipeline.PipelineResult.to_dict`, without the binding
    series), the scenario under ``name`` and the physical note under ``note``."""
    rec = run.to_dict(series_points=0)
    return {"name": rec.pop("scenario"), "planner": run.plan.planner,
            "note": rec.pop("physical_note"), **rec}  # fmt: skip


def validate_scenario(path: str) -> dict:
    """The pipeline on one scenario file; never raises.

    Returns a JSON-ready dict: ``name``, ``passed``, ``status`` (``passed``, ``failed`` or
    ``error``), ``cause``, ``plan`` (its status and ``final_state``), ``final_state`` (MuJoCo's),
    ``max_error`` / ``final_error`` between them (per-coordinate lists), the check figures, and
    ``closed_loop`` when the scenario asks for it (then ``passed`` is the closed loop's).
    """
    wall = time.perf_counter()
    out: dict = {"name": Path(path).stem, "path": str(path), "passed": False,
                 "status": Verdict.ERROR.value}  # fmt: skip
    try:
        sc = load_scenario(path)
        out["name"] = sc.name
        out.update(result_row(run_pipeline(sc)))
    except Exception as exc:  # one scenario's crash must not stop the batch
        out["passed"] = False
        out["status"] = Verdict.ERROR.value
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
    timeout: float = engine.SCHEDULER_TIMEOUT,
) -> list[dict]:
    """Validate ``paths`` on the batch's Dask engine (:mod:`sphere_rotors.batch.engine`): a local
    cluster of ``jobs`` worker processes (each builds its own robot), or the cluster at
    ``scheduler``; one scenario or ``jobs == 1`` runs in this process. Results in the given
    order; ``progress`` shows a bar with passed / failed counts and an ETA on stderr; ``timeout``
    is the seconds allowed to connect to ``scheduler``."""
    if jobs < 1:
        raise ValueError(f"jobs must be at least 1, got {jobs}")
    results: list[dict] = [{} for _ in paths]
    bar = engine.ProgressBar(len(paths), desc="validate", unit="scenario", enabled=progress)
    try:
        if scheduler is None and (jobs == 1 or len(paths) == 1):
            for i, p in enumerate(paths):
                results[i] = validate_scenario(p)
                bar.update(results[i]["status"])
            return results
        workers = None if scheduler else min(jobs, len(paths))
        with engine.dask_client(scheduler, workers, dashboard=False, timeout=timeout) as client:
            for i, r, exc in engine.run_on_dask(
                client, validate_scenario, paths, prefix="validate"
            ):
                if exc is not None:  # the task never returned (its workers died)
                    r = {"name": Path(paths[i]).stem, "path": str(paths[i]), "passed": False,
                     "status": Verdict.ERROR.value,
                     "cause": f"lost: {type(exc).__name__}: {exc}"}  # fmt: skip
                results[i] = r
                bar.update(r["status"])
    finally:
        bar.close()
    return results


#: The slip's figure (its declaration: key and unit).
_SLIP = figure_of(CheckReport, "slip_max")
#: Columns of the validation table.
TABLE_HEADER = ("scenario", "planner", "physically possible", "status", "final error",
                "max error", "fidelity", f"slip max [{_SLIP.unit}]", "friction demand / μ",
                "momentum drift", "timing", "motion [s]", "closed loop", "cause")  # fmt: skip


def _cells(r: dict) -> list[str]:
    def num(x: float | None, spec: str = ".2e") -> str:
        return fmt(x, spec, missing="-")

    def worst(key: str) -> float | None:
        return max(r[key]) if key in r else None

    cl = r.get("closed_loop")
    ol = r.get("open_loop")  # the judged run is the plan tracked: the open loop drifted
    drift = "" if not ol else f" (tracked; open loop {num(max(ol['max_error']))})"
    pp = r.get("physically_possible")
    tp = r.get("time_plan")
    mu, fd = r.get("mu"), r.get("friction_demand_max")
    motion = r.get("motion_duration")
    return [
        r["name"], r.get("planner", "-"),
        "-" if pp is None else ("yes" if pp else f"no: {r.get('note', '')}"),
        r["status"], num(worst("final_error")), num(worst("max_error")) + drift,
        num(worst("fidelity_error")), num(r.get(_SLIP.key)),
        "-" if fd is None or not mu else num(fd / mu, ".3f"), num(r.get("momentum_drift")),
        f"uniform × {num(r.get('playback', {}).get('time_scale'), 'g')}" if tp is None
        else LAW_LABELS.get(tp["law"], tp["law"]),
        "-" if motion is None else motion_seconds(motion),
        "-" if not cl else f"{cl['status']} {num(max(cl['goal_error']))}",
        clip(r.get("cause", ""), 160),
    ]  # fmt: skip


def table(results: list[dict]) -> str:
    """A Markdown table of the results."""
    return "\n".join(markdown_table(TABLE_HEADER, [_cells(r) for r in results]))


def report_texts(results: list[dict]) -> dict[str, str]:
    """``validation.json`` and ``validation.md`` of the results."""
    payload = {"passed": all(r["passed"] for r in results), "scenarios": results,
               "coordinates": list(STATE_NAMES)}  # fmt: skip
    md = (
        "# MuJoCo validation\n\nPer coordinate (ϑ, ϕ, ψ, x, y), ϑ and ψ modulo 2π; largest shown. "
        "final/max error: MuJoCo vs the plan's prediction; fidelity: MuJoCo vs the reduced model "
        "driven by MuJoCo's rotor angles. planner: the paper's steering planner (Fig. 3) or the "
        "minimum-time planner; timing: how the planned path was played (time-optimal: the "
        "fastest timing of that path within the robot's limits; uniform × f: f times slower than "
        "planned); motion: seconds of the executed motion.\n\n" + table(results) + "\n"
    )
    return {"validation.json": json_text(payload, indent=1), "validation.md": md}


def write_reports(results: list[dict], out_dir: Path) -> tuple[Path, Path]:
    """``validation.json`` and ``validation.md`` in ``out_dir``, all or nothing."""
    with OutputFolder(out_dir) as folder:
        for name, text in report_texts(results).items():
            folder.write(name, text)
        files = folder.commit()
    return files["validation.json"], files["validation.md"]


#: Keys of a row's summary (``validate --json``): the row's own, then the run's declared summary
#: figures (:func:`~sphere_rotors.planning.results.summary_keys`).
SUMMARY_KEYS = (*ROW_KEYS, *summary_keys(PipelineResult))


def _json_summary(r: dict) -> dict:
    out = {k: r[k] for k in SUMMARY_KEYS if k in r}
    out["plan_final_state"] = r.get("plan", {}).get("final_state")
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``validate``."""
    p.add_argument("scenarios", nargs="*", metavar="SCENARIO",
                   help="scenario files or shipped names (default: all shipped)")  # fmt: skip
    p.add_argument(
        "--out", type=path_arg, default=DEFAULT_OUT, help=f"report folder (default {DEFAULT_OUT})"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--jobs", type=int, default=DEFAULT_JOBS, help="worker processes (default 2)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on the Dask cluster at ADDRESS instead of local workers")  # fmt: skip
    engine.add_timeout_argument(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    """Run ``validate``: exit 0 when every scenario passes, 1 otherwise."""
    if args.jobs < 1:
        raise UsageError(f"--jobs must be at least 1, got {args.jobs}")
    timeout = engine.scheduler_timeout(args.scheduler, args.scheduler_timeout)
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
    if args.scheduler is not None:  # a handshake, before the staging folder is made
        engine.check_scheduler(args.scheduler, timeout)
    with OutputFolder(args.out) as folder:  # an unusable --out is found before the work
        results = run_validation(paths, jobs=args.jobs, scheduler=args.scheduler,
                                 progress=not args.no_progress, timeout=timeout)  # fmt: skip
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
