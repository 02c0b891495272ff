"""Monte Carlo campaigns: a population of scenarios drawn from a spec, run on Dask, streamed to
Parquet, resumable.

``sphere-rotors campaign SPEC.toml --out DIR [--scheduler ADDRESS | --workers N]``. A spec (TOML)
gives distributions over the start and goal states (ϑ, ϕ, ψ, x, y), the robot (k, c, R), the
planner options and the simulation settings, a seed and a number of cases. Case ``i`` is drawn from
its own generator, ``default_rng(SeedSequence(seed, spawn_key=(i,)))`` (the ``i``-th child of
``SeedSequence(seed).spawn``), so the same seed gives the same cases whatever the number of
workers and the order in which they finish. Each case is a complete scenario file (``cases/``)
that ``sphere-rotors play`` replays on its own.

Every case runs :func:`sphere_rotors.simulation.pipeline.run_pipeline` (plan, MuJoCo playback, checks,
closed loop) on a Dask worker and becomes one flat row (:data:`~sphere_rotors.batch.rows.COLUMNS`); a case that raises is a
row with status ``error`` and its cause. Finished rows are written in batches as Parquet part
files (``results/part-XXXXX.parquet``, each moved into place atomically); a re-run of the same
command reads them, skips the cases already done and computes only the missing ones. At the end
the parts are consolidated into ``results.parquet`` (sorted by case id).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import socket
import sys
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..extras import require
from ..io.arguments import UsageError, path_arg
from ..io.jsonio import json_text
from ..io.scenario_files import parse_scenario, toml_text
from ..planning.schema import options_of
from ..planning.status import Verdict
from ..simulation.attribution import AttributionError, attribute, failed_gates
from ..simulation.faults import FAULT_GROUPS
from ..simulation.pipeline import run_pipeline
from ..simulation.scenario import SECTIONS
from .engine import (
    DEFAULT_RETRIES,
    SCHEDULER_TIMEOUT,
    ProgressBar,
    add_timeout_argument,
    check_scheduler,
    dask_client,
    run_on_dask,
    scheduler_timeout,
)
from .rows import (
    PATH_POINTS,
    TIMING_COLUMNS,
    finish_row,
    input_columns,
    lost_row,
    outcome_columns,
)
from .spec import CampaignError, CampaignSpec, case_rng, load_spec, parse_spec, write_cases
from .store import (
    PARTS_DIR,
    RESULTS_FILE,
    ResultStore,
    check_new_folder,
    check_same_spec,
    folder_cases,
    locked,
    prepare_folder,
    read_results,
    read_state,
)

__all__ = [
    "PATH_POINTS",
    "TIMING_COLUMNS",
    "CampaignError",
    "CampaignOutcome",
    "CampaignSpec",
    "ProgressBar",
    "ResultStore",
    "add_arguments",
    "case_rng",
    "load_spec",
    "lost_row",
    "parse_spec",
    "read_results",
    "run",
    "run_campaign",
    "run_case",
    "run_on_dask",
    "toml_text",
    "write_cases",
]


def run_case(case: dict) -> dict[str, Any]:
    """Run one case on this process and return its row; never raises (Dask worker function).

    ``case``: ``case_id``, ``seed``, ``spec_hash`` and ``scenario`` (the scenario dict);
    ``attribute`` (optional): a failed case is run again without each of its faults
    (:func:`~sphere_rotors.simulation.attribution.attribute`), into the ``attribution`` columns.
    """
    wall, cpu = time.perf_counter(), time.process_time()
    row = input_columns(case)
    try:
        scenario = parse_scenario(case["scenario"], name=row["name"] or "case")
        run = run_pipeline(scenario)
        rec = run.to_dict(series_points=0)
        timings = dict(run.timings)
        if case.get("attribute") and not run.passed:
            t0 = time.perf_counter()
            try:
                found = attribute(scenario, run)
                rec["attribution"] = found.to_dict()
                row["attribution_cpu_seconds"] = found.cpu_seconds
            except AttributionError:  # no fault in this case (a grid's nominal cell)
                gates = failed_gates(run)
                rec["attribution"] = {"line": "no fault to remove", "passes_without": [],
                                      "gate": gates[0].gate if gates else ""}  # fmt: skip
            except Exception as exc:  # a trial that raised leaves the case's own row as it is
                rec["attribution"] = {"line": f"attribution failed: {type(exc).__name__}: {exc}"}
            timings["attribution"] = time.perf_counter() - t0
        row.update(outcome_columns(rec, run.plan.plan, timings))
    except Exception as exc:  # a case's crash is a row, never a lost campaign
        row.update(status=Verdict.ERROR.value, passed=False, error=f"{type(exc).__name__}: {exc}",
                   cause=f"{type(exc).__name__}: {exc}",
                   traceback=traceback.format_exc(limit=8))  # fmt: skip
    row["seconds"] = time.perf_counter() - wall
    row["cpu_seconds"] = time.process_time() - cpu
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    return finish_row(row)


def spec_has_faults(spec: CampaignSpec) -> bool:
    """The spec sets an option of a fault group (:data:`~sphere_rotors.simulation.faults.
    FAULT_GROUPS`: its ``[faults]``, the floor's μ or the planner's k error)."""
    names = {(g.section, o.name) for g in FAULT_GROUPS
             for o in options_of(SECTIONS[g.section]) if o.attr in g.fields}  # fmt: skip
    return any(s == "faults" or (s, k) in names for s, k, _ in spec.entries)


# ----------------------------------------------------------------------------------------------
# Running a campaign


@dataclass(frozen=True)
class CampaignOutcome:
    """What :func:`run_campaign` did.

    Attributes
    ----------
    out : Path
    cases : int
        Cases of the spec.
    skipped : int
        Cases already done when the run started (resume).
    computed : int
        Cases computed by this run (rows written, lost ones included).
    counts : dict
        ``passed``, ``failed``, ``error`` over the rows written by this run.
    totals : dict
        ``passed``, ``failed``, ``error`` over every row of the campaign (a resumed campaign's
        earlier rows included), ``lost`` rows counted as errors.
    complete : bool
        Every case has a row that is not lost.
    interrupted : bool
    seconds : float
        Wall time from the first submission to the last row.
    set_aside : tuple of str
        Files of the folder that could not be read and were set aside (renamed, never
        deleted), by this run or an earlier one; their cases were computed again.
    """

    out: Path
    cases: int
    skipped: int
    computed: int
    counts: dict[str, int]
    totals: dict[str, int]
    complete: bool
    interrupted: bool
    seconds: float
    set_aside: tuple[str, ...] = ()


def run_campaign(
    spec: CampaignSpec,
    out: str | Path,
    *,
    client: Any = None,
    scheduler: str | None = None,
    workers: int | None = None,
    limit: int | None = None,
    batch: int = 16,
    flush_seconds: float = 10.0,
    retries: int = DEFAULT_RETRIES,
    progress: bool = True,
    dashboard: bool = True,
    write_case_files: bool = True,
    say: Callable[[str], None] | None = None,
    timeout: float = SCHEDULER_TIMEOUT,
    attribute: bool = False,
) -> CampaignOutcome:
    """Run the cases of ``spec`` that ``out`` does not have yet; stream rows to ``out``.

    Parameters
    ----------
    client : dask.distributed.Client, optional
        Use this client (else one is made: ``scheduler``, or a local cluster of ``workers``).
    limit : int, optional
        Compute at most this many new cases, then stop (a slice of the campaign; resume later).
    batch, flush_seconds : int, float
        Rows are written as a part file every ``batch`` rows or ``flush_seconds``, and on any
        exit (an interrupt included).
    retries : int
        Dask task retries.
    timeout : float
        Seconds allowed to connect to ``scheduler``.
    attribute : bool
        The failed cases this run computes are run again without each of their faults (their
        ``attribution`` columns); the rows already done stay as they are.
    """
    require("campaign", "a campaign")  # before anything is written
    quiet = say or (lambda _m: None)
    out = Path(out)
    if not (out.is_dir() and read_state(out) is not None):
        check_new_folder(out)  # before the lock file is made in it
    with locked(out):
        state = read_state(out)
        check_same_spec(spec, out, state)
        store = ResultStore(out, spec.hash, repair=True)
        done = store.done()  # sets aside the files that cannot be read
        cases = folder_cases(spec, state, store)
        state = prepare_folder(spec, out, cases, set_aside=store.set_aside)
        for p in store.set_aside:
            quiet(f"set aside {p} (unreadable Parquet); its cases are computed again")
        if store.missing_columns:
            quiet(f"rows written before the column(s) {', '.join(sorted(store.missing_columns))} "
                  "existed: read as null (the folder is rewritten with every column)")  # fmt: skip
        if cases > spec.cases:
            quiet(f"{out} holds {cases} cases and a campaign folder only grows: running all "
                  f"{cases} (the spec asks for {spec.cases}); use a new --out for fewer")  # fmt: skip
            spec = dataclasses.replace(spec, cases=cases)
        todo = [i for i in range(spec.cases) if i not in done]
        if limit is not None:
            todo = todo[:limit]
        if write_case_files:  # only the cases this run computes (a slice writes its own)
            write_cases(spec, out / "cases", todo)
        skipped = len(done & set(range(spec.cases)))
        payloads = [{"case_id": i, "seed": spec.seed, "spec_hash": spec.hash,
                     "scenario": spec.case(i), "attribute": attribute} for i in todo]  # fmt: skip
        counts = {v.value: 0 for v in Verdict}
        pending: list[dict] = []
        interrupted = False
        t0 = time.perf_counter()
        last_flush = t0
        bar = ProgressBar(spec.cases, initial=skipped, enabled=progress)

        def say(msg: str) -> None:  # on its own line, never into the bar's
            bar.write(quiet, msg)

        def flush() -> None:
            nonlocal last_flush
            store.append(pending)
            pending.clear()
            last_flush = time.perf_counter()

        if skipped:
            say(f"resuming: {skipped} of {spec.cases} cases already done")
        if attribute and skipped:  # done rows are complete: they are not run again
            old = store.table(spec.cases, columns=["status", "attribution"]).to_pylist()
            bare = sum(r["status"] == Verdict.FAILED.value and r["attribution"] is None
                       for r in old)  # fmt: skip
            if bare:
                say(f"--attribute: {bare} failed case(s) already done keep no attribution (done "
                    "rows are not run again; a new --out runs them with it)")  # fmt: skip
        try:
            if payloads:
                ctx = (contextlib.nullcontext(client) if client is not None else
                       dask_client(scheduler, workers, dashboard=dashboard, say=say,
                                   timeout=timeout))  # fmt: skip
                with ctx as cl:
                    t0 = time.perf_counter()
                    results = run_on_dask(cl, run_case, payloads, prefix="case", retries=retries)
                    try:
                        for j, row, exc in results:
                            if exc is not None:
                                row = lost_row(payloads[j], exc)
                            pending.append(row)
                            counts[
                                row["status"] if row["status"] in counts else Verdict.ERROR.value
                            ] += 1
                            bar.update(row["status"])
                            if (
                                len(pending) >= batch
                                or time.perf_counter() - last_flush >= flush_seconds
                            ):
                                flush()
                    finally:
                        results.close()
        except KeyboardInterrupt:
            interrupted = True
        finally:
            bar.close()
            flush()
        seconds = time.perf_counter() - t0
        rows = store.table(spec.cases, columns=["status"])
        complete = not interrupted and len(store.done() & set(range(spec.cases))) == spec.cases
        if complete:  # in this version's schema: columns an older version lacked are null
            store.consolidate()
    totals = {v.value: 0 for v in Verdict}
    for status in rows.column("status").to_pylist():
        totals[status if status in totals else Verdict.ERROR.value] += 1
    return CampaignOutcome(out=out, cases=spec.cases, skipped=skipped,
                           computed=sum(counts.values()), counts=counts, totals=totals,
                           complete=complete, interrupted=interrupted, seconds=seconds,
                           set_aside=tuple(state.get("set_aside", ())))  # fmt: skip


# ----------------------------------------------------------------------------------------------
# Command line

DEFAULT_OUT = Path("out/campaigns")


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``campaign``."""
    p.add_argument("spec", metavar="SPEC", help="campaign spec (.toml) or a shipped spec's name")
    p.add_argument("--out", type=path_arg,
                   help=f"campaign folder (default {DEFAULT_OUT}/<spec name>)")  # fmt: skip
    g = p.add_argument_group("where it runs")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="address of a running Dask scheduler (tcp://host:8786)")  # fmt: skip
    add_timeout_argument(g)
    g.add_argument("--workers", type=int,
                   help="local cluster: worker processes (default: the machine's cores)")  # fmt: skip
    g.add_argument("--retries", type=int, default=DEFAULT_RETRIES,
                   help=f"Dask retries of a failed task (default {DEFAULT_RETRIES})")  # fmt: skip
    g.add_argument("--no-dashboard", action="store_true", help="local cluster without dashboard")
    g = p.add_argument_group("what it does")
    g.add_argument("--limit", type=int, help="compute at most N new cases, then stop")
    g.add_argument("--batch", type=int, default=16,
                   help="rows per Parquet part file (default 16; also flushed every 10 s)")  # fmt: skip
    g.add_argument("--write-cases", type=path_arg, metavar="DIR",
                   help="only write every case's scenario file into DIR, run nothing")  # fmt: skip
    g.add_argument("--attribute", action="store_true",
                   help="run each failed case again without each of its faults, one at a time, "
                        "and say which removals make it pass (the attribution columns; a few "
                        "runs more per failed case)")  # fmt: skip
    g.add_argument("--no-report", action="store_true", help="do not write the report")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    g.add_argument("--json", action="store_true", help="print one JSON summary object")


def run(args: argparse.Namespace) -> int:
    """Run ``campaign``: exit 0 when every case has a row, 1 when some are missing (``--limit``,
    lost cases), 2 on bad input (or a changed spec), 130 when interrupted."""
    for name in ("workers", "batch", "limit"):
        v = getattr(args, name)
        if v is not None and v < 1:
            raise UsageError(f"--{name} must be at least 1, got {v}")
    if args.retries < 0:
        raise UsageError(f"--retries must be at least 0, got {args.retries}")
    if args.scheduler and args.workers:
        raise UsageError("--workers is for the local cluster; with --scheduler the cluster "
                         "decides")  # fmt: skip
    timeout = scheduler_timeout(args.scheduler, args.scheduler_timeout)
    spec = load_spec(args.spec)
    if args.attribute and args.write_cases is not None:
        raise UsageError("--attribute runs cases; --write-cases only writes them")
    if args.attribute and not spec_has_faults(spec):
        raise UsageError(f"--attribute: the spec {spec.name!r} draws no fault (no [faults] and "
                         "no [robot] friction): there is nothing to attribute")  # fmt: skip
    if args.write_cases is not None:
        try:
            n = write_cases(spec, args.write_cases)
        except CampaignError as e:
            raise UsageError(f"--write-cases: {e}") from None
        print(f"{spec.cases} case files in {args.write_cases} ({n} written)")
        return 0
    out = args.out or DEFAULT_OUT / spec.name
    if args.scheduler is not None:  # a handshake, before anything is written
        check_scheduler(args.scheduler, timeout)

    def say(msg: str) -> None:
        print(msg, file=sys.stderr if args.json else sys.stdout, flush=True)

    # SIGTERM arrives as KeyboardInterrupt (cli.main): the finished rows are written
    res = run_campaign(
        spec, out, scheduler=args.scheduler, workers=args.workers, limit=args.limit,
        batch=args.batch, retries=args.retries, progress=not args.no_progress,
        dashboard=not args.no_dashboard, say=say, timeout=timeout, attribute=args.attribute,
    )  # fmt: skip
    report = None
    if not args.no_report and not res.interrupted:
        from .report import write_report

        notes = [f"{p}: could not be read (truncated or not Parquet); set aside (renamed, not "
                 "deleted) and its cases computed again" for p in res.set_aside]  # fmt: skip
        report = write_report(read_results(out), out / "report",
                              spec=dataclasses.replace(spec, cases=res.cases), notes=notes)  # fmt: skip
    summary = {"out": str(out), "cases": res.cases, "rows": sum(res.totals.values()),
               **res.totals, "skipped": res.skipped, "computed": res.computed,
               "this_run": {"computed": res.computed, **res.counts}, "complete": res.complete,
               "interrupted": res.interrupted, "seconds": res.seconds,
               "results": str(out / RESULTS_FILE) if res.complete else str(out / PARTS_DIR),
               "report": None if report is None else str(report)}  # fmt: skip
    if args.json:
        print(json_text(summary, indent=None), end="")
    else:
        tot = res.totals
        say(f"{res.computed} cases computed ({res.counts['passed']} passed, "
            f"{res.counts['failed']} failed, {res.counts['error']} errors) in "
            f"{res.seconds:.1f} s; {res.skipped} were already done")  # fmt: skip
        say(f"campaign: {sum(tot.values())} of {res.cases} cases have a row ({tot['passed']} "
            f"passed, {tot['failed']} failed, {tot['error']} errors)")  # fmt: skip
        if res.interrupted:
            say(f"interrupted: rerun the same command to resume ({out})")
        elif not res.complete:
            say(f"incomplete: rerun the same command to compute the rest ({out})")
        else:
            say(f"results: {out / RESULTS_FILE}")
        if report is not None:
            say(f"report: {report}")
    if res.interrupted:
        return 130
    return 0 if res.complete else 1
