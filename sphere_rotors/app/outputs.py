"""Output folders and the files in them: the plan table, the run report.

An output folder holds one run and is written all or nothing (:class:`OutputFolder`): every file
goes into a staging folder next to it, created before the work starts (so an unwritable place is
found at once), and the staging folder replaces the output folder in one rename when the run is
complete. The run it replaces is kept, whole, in ``.previous/`` inside the new folder (one
generation), so a re-run loses nothing and mixes nothing. A manifest (``.sphere_rotors.json``)
lists what the project wrote; a folder holding anything else is never replaced.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from ..planning.plan import Plan
from ..planning.state import STATE_NAMES, STATE_SYMBOLS
from ..planning.timing import time_plan_report
from ..simulation.pipeline import PipelineResult
from .atomic import umask
from .jsonio import json_text
from .report import plot_binding

#: The manifest of an output folder: the names of the files the project wrote there.
MANIFEST = ".sphere_rotors.json"
#: The folder, inside an output folder, that keeps the run it replaced.
PREVIOUS = ".previous"
#: Files an earlier version wrote without a manifest (accepted as the project's own).
LEGACY_FILES = frozenset({
    "plan.json", "plan.csv", "plan.npz", "trace.npz", "trace_closed_loop.npz", "report.json",
    "report.md", "recording.rrd", "video.mp4", "run.json", "validation.json", "validation.md",
})  # fmt: skip
#: Plan sampling step of plan.csv / plan.npz [s of plan time].
PLAN_SAMPLE_STEP = 0.01


class OutputError(ValueError):
    """An output path cannot be used (the message names it and why)."""


# ----------------------------------------------------------------------------------------------
# The plan as a table


def plan_table(plan: Plan, step: float = PLAN_SAMPLE_STEP) -> dict[str, np.ndarray]:
    """The plan sampled every ``step`` seconds of plan time (and at its end), as named columns:
    t, the state (STATE_NAMES), inputs u1, u2, rotor speeds qdot1, qdot2, segment, piece, part
    and kind."""
    n = max(math.floor(plan.duration / step + 1e-9), 0) + 1
    t = np.arange(n) * step
    if t[-1] < plan.duration - 1e-12:
        t = np.r_[t, plan.duration]
    s = plan.sample(t)
    parts = [seg.part for seg in plan.segments]
    kinds = [
        plan.segments[g].pieces[p].kind if plan.segments else "none"
        for g, p in zip(s.segment, s.piece, strict=True)
    ]
    cols: dict[str, np.ndarray] = {"t": t}
    for j, name in enumerate(STATE_NAMES):
        cols[name] = s.state[:, j]
    cols["u1"], cols["u2"] = s.inputs[:, 0], s.inputs[:, 1]
    cols["qdot1"], cols["qdot2"] = s.rotor_speeds[:, 0], s.rotor_speeds[:, 1]
    cols["segment"] = s.segment.astype(np.int64)
    cols["piece"] = s.piece.astype(np.int64)
    cols["part"] = np.array([parts[g] if parts else "none" for g in s.segment], dtype=np.str_)
    cols["kind"] = np.array(kinds, dtype=np.str_)
    return cols


def csv_text(cols: dict[str, np.ndarray]) -> str:
    """CSV of named columns (floats written exactly, with ``repr``)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    names = list(cols)
    w.writerow(names)
    for i in range(len(cols[names[0]])):
        w.writerow([repr(float(cols[k][i])) if cols[k].dtype.kind == "f" else str(cols[k][i])
                    for k in names])  # fmt: skip
    return buf.getvalue()


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """A compressed ``.npz`` of named arrays, in memory."""
    buf = io.BytesIO()
    np.savez_compressed(buf, allow_pickle=False, **arrays)
    return buf.getvalue()


# ----------------------------------------------------------------------------------------------
# Markdown


def _fmt(v: Any) -> str:
    """A number as a person reads it: 4 significant digits, scientific outside [1e-3, 1e5)
    (0.02100000000000003 -> 0.021, 1.2583e-06 -> 1.26e-06); other values as text."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        return "none" if v is None or v == "" else str(v)
    if isinstance(v, int):
        return str(v)
    if not math.isfinite(v):
        return "-"
    if v == 0.0:
        return "0"
    if 1e-3 <= abs(v) < 1e5:
        return f"{v:.4g}"
    return f"{v:.2e}"


#: Units of the coordinates (R = 1 m in the shipped model).
COORD_UNITS = ("rad", "rad", "rad", "m", "m")
#: Figures of the report with their label and unit, in the order they are listed.
_MEASURES = (
    ("slip_max", "slip speed of the contact point, max", "m/s"),
    ("slip_rms", "slip speed of the contact point, rms", "m/s"),
    ("momentum_drift", "angular momentum drift about the contact point (relative)", "1"),
    ("momentum_scale", "momentum scale (largest rotor momentum)", "kg m²/s"),
    ("realisability_residual", "realisability residual n3·Jω ⁄ ‖Jω‖, max", "1"),
)
_COORD_ROWS = (
    ("final_error", "final error to plan"),
    ("max_error", "max error to plan"),
    ("fidelity_error", "model fidelity (max)"),
)
_MODEL_UNITS = {"R": "m", "M": "kg", "Jzz": "kg m²", "Jxx": "kg m²", "Jr": "kg m²", "k": "1",
                "c": "1", "planner_k": "1"}  # fmt: skip
#: Keys report_markdown writes in its own sections.
_KNOWN = {"scenario", "passed", "cause", "physically_possible", "physical_note", "plan_status",
          "checks_passed", "reasons", "tolerance", "fidelity_tolerance", "playback", "model",
          "closed_loop", "time_plan", "executed_duration", "run_tolerance", "slip_tolerance",
          "friction_gate", "mu", "friction_demand_max", "gates_passed",
          } | {k for k, _, _ in _MEASURES} | {k for k, _ in _COORD_ROWS}  # fmt: skip


def _coord_row(label: str, values: Any) -> str:
    cells = [_fmt(float(v)) for v in values] if isinstance(values, list | tuple) else ["-"] * 5
    return f"| {label} | " + " | ".join(cells) + " |"


def report_markdown(report: dict, name: str) -> str:
    """The run report as Markdown: the verdict and any physical caveat first, then the errors
    per coordinate, the physics checks, the playback and the model, with units and 4 significant
    digits. Keys it does not know are listed at the end as they are."""
    r = report
    passed = r.get("passed")
    lines = [f"# Realisability report: {name}", ""]
    verdict = "PASSED" if passed else "FAILED"
    tol, ftol = r.get("tolerance"), r.get("fidelity_tolerance")
    if passed:
        lines.append(f"**Verdict: {verdict}.** MuJoCo ended within {_fmt(tol)} of the plan in "
                     f"every coordinate and the rolling was the reduced model's to within "
                     f"{_fmt(ftol)} over the whole run.")  # fmt: skip
    else:
        cause = r.get("cause") or "see the reasons below"
        lines.append(f"**Verdict: {verdict}** ({cause}).")
        for reason in r.get("reasons") or []:
            lines.append(f"- {reason}")
    if r.get("physically_possible") is False:
        lines += ["", f"> **Physical caveat:** this robot is not physically possible as modelled: "
                      f"{r.get('physical_note', '')}"]  # fmt: skip
    pb = r.get("playback") or {}
    facts = []
    if "plan_status" in r:
        facts.append(f"plan {r['plan_status']}")
    if pb:
        facts.append(f"playback {pb.get('status')} ({pb.get('message')})")
        tp = r.get("time_plan")
        if isinstance(tp, dict) and tp.get("law") == "optimal":
            facts.append(f"executed with the time-optimal timing of the path "
                         f"({_fmt(tp.get('executed_duration'))} s of motion)")  # fmt: skip
        elif pb.get("time_scale") is not None:
            facts.append(f"played {_fmt(pb['time_scale'])}× slower than planned")
    if facts:
        lines += ["", "; ".join(facts).capitalize() + "."]

    if any(k in r for k, _ in _COORD_ROWS):
        header = " | ".join(f"{s} [{u}]" for s, u in zip(STATE_SYMBOLS, COORD_UNITS, strict=True))
        lines += ["", "## Errors per coordinate", "", f"| | {header} |",
                  "|---|" + "---:|" * len(STATE_SYMBOLS)]  # fmt: skip
        lines += [_coord_row(label, r[k]) for k, label in _COORD_ROWS if k in r]
        lines += ["", f"Tolerances: final error {_fmt(tol)}, fidelity {_fmt(ftol)} "
                      "(every coordinate; x, y in units of R)."]  # fmt: skip

    rows = [(label, r[k], unit) for k, label, unit in _MEASURES if k in r]
    if rows:
        lines += ["", "## Physics checks", "", "| measure | value | unit |", "|---|---:|---|"]
        lines += [f"| {label} | {_fmt(v)} | {unit} |" for label, v, unit in rows]

    if pb:
        lines += ["", "## Playback", ""]
        steps, dt = pb.get("steps"), pb.get("dt")
        if isinstance(steps, int) and isinstance(dt, int | float):
            lines.append(f"- {steps} steps of {_fmt(dt)} s ({_fmt(steps * dt)} s simulated)")
        for k, v in pb.items():
            if k not in ("status", "message", "time_scale", "steps", "dt"):
                unit = " m" if k == "rest_height" else ""
                lines.append(f"- {k.replace('_', ' ')}: {_fmt(v)}{unit}")

    model = r.get("model") or {}
    if model:
        lines += ["", "## Model", "", "| " + " | ".join(
            f"{k} [{_MODEL_UNITS[k]}]" if _MODEL_UNITS.get(k, "1") != "1" else k for k in model
        ) + " |", "|" + "---:|" * len(model), "| " + " | ".join(_fmt(v) for v in model.values())
            + " |"]  # fmt: skip
        note = r.get("physical_note")
        if r.get("physically_possible") is not False and note and note != "ok":
            lines.append(f"\nPhysical realisability of the model: {note}.")

    tp = r.get("time_plan")
    if isinstance(tp, dict):
        uni = tp.get("uniform") or {}
        shares = tp.get("binding_shares") or {}
        lines += ["", "## Time plan and gates", ""]
        lines.append(f"- {tp.get('law')} timing: {tp.get('message')}")
        lines.append(f"- executed: {_fmt(tp.get('executed_duration'))} s of motion (uniform factor "
                     f"{_fmt(uni.get('scale'))}: {_fmt(uni.get('duration'))} s)")  # fmt: skip
        if shares:
            lines.append("- binding limit, share of the time: "
                         + ", ".join(f"{k} {100 * v:.0f} %" for k, v in shares.items()))  # fmt: skip
        lines.append("- binding limit over time: binding.png (series in report.json)")
    if "friction_demand_max" in r:
        lines.append(f"- gates: error to plan ≤ {_fmt(r.get('run_tolerance'))} at every sample, "
                     f"slip ≤ {_fmt(r.get('slip_tolerance'))} m/s, measured friction demand "
                     f"{_fmt(r.get('friction_demand_max'))} ≤ {_fmt(r.get('friction_gate'))} μ "
                     f"(μ = {_fmt(r.get('mu'))}): "
                     f"{'passed' if r.get('gates_passed') else 'failed'}")  # fmt: skip

    cl = r.get("closed_loop")
    if isinstance(cl, dict):
        lines += ["", "## Closed loop", ""]
        lines.append(f"- {'passed' if cl.get('passed') else 'failed'}: {cl.get('status')} "
                     f"({cl.get('message')}), {cl.get('iterations')} iterations")  # fmt: skip
        if "goal_error" in cl:
            lines += ["", f"| | {' | '.join(STATE_SYMBOLS)} |",
                      "|---|" + "---:|" * len(STATE_SYMBOLS)]  # fmt: skip
            lines.append(_coord_row("error to goal", cl["goal_error"]))
            if "final_state" in cl:
                lines.append(_coord_row("final state", cl["final_state"]))

    other = {k: v for k, v in r.items() if k not in _KNOWN}
    if other:
        lines += ["", "## Other", ""]
        for k, v in other.items():
            if isinstance(v, dict):
                lines.append(f"- {k}: " + ", ".join(f"{kk} {_fmt(vv)}" for kk, vv in v.items()))
            elif isinstance(v, list):
                lines.append(f"- {k}: " + (", ".join(_fmt(x) for x in v) if v else "none"))
            else:
                lines.append(f"- {k}: {_fmt(v)}")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------------------------
# All-or-nothing output folders


def _owned(folder: Path) -> set[str] | None:
    """The names the project wrote in ``folder`` (its manifest, or the legacy names), or None
    when the folder holds something else."""
    entries = {p.name for p in folder.iterdir()}
    manifest = folder / MANIFEST
    if manifest.is_file():
        try:
            owned = set(json.loads(manifest.read_text(encoding="utf-8"))["files"])
        except (OSError, ValueError, KeyError, TypeError):
            return None
        owned |= {MANIFEST, PREVIOUS}
    else:
        owned = set(LEGACY_FILES)
    return entries if entries <= owned else None


def check_output_folder(out: Path) -> None:
    """Raise :class:`OutputError` unless ``out`` can receive a run: a folder that does not exist
    yet (its parent is made) or holds only files the project wrote."""
    if out.exists() or out.is_symlink():
        if not out.is_dir() or out.is_symlink():
            raise OutputError(f"--out {str(out)!r} exists and is not a folder")
        if _owned(out) is None:
            foreign = sorted(p.name for p in out.iterdir())[:5]
            raise OutputError(
                f"--out {str(out)!r} holds files sphere-rotors did not write ({', '.join(foreign)}"
                "...): choose an empty or new folder"
            )


class OutputFolder:
    """An output folder written all or nothing.

    ``with OutputFolder(out) as folder:`` creates the staging folder next to ``out`` at once
    (raising :class:`OutputError` if that place is unusable), files are written with
    :meth:`write` or into :meth:`path`, and :meth:`commit` puts the complete set in place. Leaving
    the block without a commit (an exception, Ctrl-C, SIGTERM handled as an exception) removes the
    staging folder and leaves ``out`` as it was.
    """

    def __init__(self, out: str | Path) -> None:
        self.out = Path(out)
        self.stage: Path | None = None
        self.files: list[str] = []
        self.committed = False
        #: Paths that could not be removed after the commit (e.g. an immutable file in the run
        #: before the previous one); the new run is complete regardless.
        self.leftovers: list[Path] = []

    def __enter__(self) -> OutputFolder:
        check_output_folder(self.out)
        try:
            self.out.parent.mkdir(parents=True, exist_ok=True)
            self.stage = Path(
                tempfile.mkdtemp(
                    prefix=f".{self.out.name}.", suffix=".staging", dir=self.out.parent
                )
            )
        except OSError as e:
            raise OutputError(
                f"--out {str(self.out)!r}: cannot write there ({e.strerror})"
            ) from None
        os.chmod(self.stage, 0o777 & ~umask())
        return self

    def __exit__(self, *exc: object) -> None:
        if self.stage is not None and self.stage.exists():
            shutil.rmtree(self.stage, ignore_errors=True)

    def path(self, name: str) -> Path:
        """Where to write the file ``name`` (inside the staging folder); it becomes part of the
        output."""
        assert self.stage is not None, "use OutputFolder as a context manager"
        if name not in self.files:
            self.files.append(name)
        return self.stage / name

    def write(self, name: str, data: bytes | str) -> Path:
        """Write one file of the output."""
        p = self.path(name)
        p.write_bytes(data.encode("utf-8") if isinstance(data, str) else data)
        return p

    def commit(self) -> dict[str, Path]:
        """Put the staged files in place as ``out``: the run in ``out`` (if any) moves, whole,
        into the new folder's ``.previous/``, then the new folder takes its place (two renames;
        on failure the previous run is put back). Returns the final paths."""
        assert self.stage is not None
        check_output_folder(self.out)  # nothing foreign appeared meanwhile
        missing = [n for n in self.files if not (self.stage / n).is_file()]
        if missing:
            raise OutputError(f"internal: staged files missing: {missing}")
        (self.stage / MANIFEST).write_text(json_text({"files": sorted(self.files)}), "utf-8")
        mode = 0o666 & ~umask()
        for p in self.stage.iterdir():
            os.chmod(p, mode)
        previous = self.stage / PREVIOUS
        had_previous = self.out.exists()
        if had_previous and not any(self.out.iterdir()):
            self.out.rmdir()  # an empty folder holds no run to keep
            had_previous = False
        if had_previous:
            os.replace(self.out, previous)
        try:
            os.replace(self.stage, self.out)
        except BaseException:
            if had_previous:  # put the previous complete result back
                os.replace(previous, self.out)
            raise
        self.committed = True
        older = self.out / PREVIOUS / PREVIOUS  # one generation is kept
        if older.exists():
            shutil.rmtree(older, ignore_errors=True)
            if older.exists():
                self.leftovers.append(older)
        return {n: self.out / n for n in self.files}


# ----------------------------------------------------------------------------------------------
# The files of one run


def plan_json(run: PipelineResult) -> dict:
    """``plan.json``: the planner's summary (no wall-clock time: that is in run.json) with the
    scenario and the playback's time scale."""
    out = run.plan.to_dict()
    out.pop("plan_seconds", None)
    out.update(scenario=run.scenario.name, time_scale=run.playback.time_scale,
               playback_status=run.playback.status.value)  # fmt: skip
    return out


def run_report(run: PipelineResult) -> dict:
    """``report.json``: the verdict and any physical caveat first, then the checks' figures, the
    playback, the model's parameters and the closed loop."""
    pb, mp = run.playback, run.robot.physical
    report: dict = {
        "scenario": run.scenario.name,
        "passed": run.passed,
        "cause": run.cause,
        "physically_possible": mp.physically_possible,
        "physical_note": mp.note,
        "plan_status": run.plan.status.value,
        "checks_passed": run.checks.passed,
        **{k: v for k, v in run.checks.to_dict().items() if k != "passed"},
    }
    report["playback"] = pb.summary()
    report["executed_duration"] = pb.executed_duration
    if pb.time_plan is not None:
        report["time_plan"] = time_plan_report(pb.time_plan)
    report["model"] = {
        "R": mp.R, "M": mp.M, "Jzz": mp.Jzz, "Jxx": mp.Jxx, "Jr": mp.Jr, "k": mp.k, "c": mp.c,
        "planner_k": run.robot.planner_params.k,
    }  # fmt: skip
    cl = run.closed_loop
    if cl is not None:
        report["closed_loop"] = {
            "status": cl.status.value, "message": cl.message, "iterations": cl.iterations,
            "final_state": [float(v) for v in cl.final_state],
            "goal_error": [float(v) for v in cl.errors], "passed": run.closed_loop_passed,
        }  # fmt: skip
    return report


def write_run_data(folder: OutputFolder, run: PipelineResult) -> dict[str, Any]:
    """Write the data files of a run into ``folder``: plan.json, plan.csv, plan.npz, trace.npz
    (and trace_closed_loop.npz), report.json, report.md and binding.png (the limit that binds
    the time plan over time). Returns the plan summary and the report (for the recording)."""
    summary = plan_json(run)
    folder.write("plan.json", json_text(summary))
    table = plan_table(run.plan.plan)
    folder.write("plan.csv", csv_text(table))
    folder.write("plan.npz", npz_bytes(table))
    run.playback.trace.save(folder.path("trace.npz"))
    if run.closed_loop is not None:
        run.closed_loop.trace.save(folder.path("trace_closed_loop.npz"))
    report = run_report(run)
    if run.playback.time_plan is not None:
        plot_binding(run.playback.time_plan, folder.path("binding.png"))
    folder.write("report.json", json_text(report))
    folder.write("report.md", report_markdown(report, run.scenario.name))
    return {"plan": summary, "report": report}
