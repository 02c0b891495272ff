"""The report of a campaign: success rates, error and timing distributions, the cases' contact paths.

From the rows of :mod:`sphere_rotors.batch.campaign` (a pyarrow Table, one row per case) it writes, all
or nothing into one folder (:class:`~sphere_rotors.io.outputs.OutputFolder`):

- ``report.md``: counts, success rate with its 95 % Wilson interval, error and timing quantiles,
  success by distance, k and friction, the cases per planner, the failing cases with their
  planner and cause;
- ``summary.json``: the same figures as strict JSON;
- ``success_vs_distance.png``, ``success_vs_k.png``, ``success_vs_friction.png``,
  ``errors.png`` and ``timings.png``;
- for a campaign of closed-loop cases with drawn ``[faults]``: the open loop's rate beside the
  closed loop's, and ``success_vs_fault_<name>.png`` for every fault whose level varies (both
  loops, 95 % Wilson intervals);
- ``contact_paths.rrd``: a Rerun recording overlaying every case's planned contact path on the
  plane and on the sphere (shell frame), coloured by the case's status.

Errors are the largest over the coordinates (ϑ, ϕ, ψ, x, y), R = 1 units unless the robot says
otherwise; ϑ and ψ modulo 2π.
"""

from __future__ import annotations

import io
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..io.jsonio import json_text
from ..io.markdown import clip, fmt
from ..io.markdown import table as markdown_table
from ..io.outputs import OutputFolder
from ..planning.planner import PLANNERS
from ..planning.status import Verdict

#: Colours of the case statuses (RGB), in the figures and the recording.
STATUS_COLOURS: dict[str, tuple[int, int, int]] = {
    Verdict.PASSED.value: (20, 160, 40),
    Verdict.FAILED.value: (230, 120, 20),
    Verdict.ERROR.value: (200, 30, 30),
}
#: Failing cases listed in report.md, and the longest cause shown (cut at a clause).
MAX_LISTED = 25
MAX_CAUSE = 200
#: Prefix of the fault columns (:data:`~sphere_rotors.batch.rows.COLUMN_PREFIXES`).
FAULT_PREFIX = "fault_"


def column(table: Any, name: str) -> NDArray[np.float64]:
    """A numeric column as floats, NaN where null."""
    return np.array([np.nan if v is None else float(v) for v in table.column(name).to_pylist()])


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion, scipy's
    (``binomtest(...).proportion_ci(method="wilson")``); (0, 1) when n = 0, where scipy has
    no interval."""
    if n == 0:
        return 0.0, 1.0
    from scipy.stats import binomtest

    ci = binomtest(int(successes), int(n)).proportion_ci(confidence, method="wilson")
    p = successes / n
    # The interval holds p; rounding can put an end 1e-17 past it at p = 0 or 1 (a negative
    # error bar, which matplotlib refuses).
    return min(p, max(0.0, float(ci.low))), max(p, min(1.0, float(ci.high)))


def binned_success(
    x: NDArray[np.float64], ok: NDArray[np.bool_], bins: int = 8
) -> list[dict[str, float]]:
    """Success rate in bins of ``x`` (equal counts where x varies; one bin per distinct value when
    there are few): ``lo``, ``hi``, ``n``, ``passed``, ``rate``, ``ci_lo``, ``ci_hi``."""
    m = np.isfinite(x)
    x, ok = x[m], ok[m]
    if x.size == 0:
        return []
    distinct = np.unique(x)
    if distinct.size <= bins:
        groups = [(v, v, x == v) for v in distinct]
    else:
        edges = np.unique(np.quantile(x, np.linspace(0.0, 1.0, bins + 1)))
        idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, edges.size - 2)
        groups = [(edges[j], edges[j + 1], idx == j) for j in range(edges.size - 1)]
    out = []
    for lo, hi, sel in groups:
        n, k = int(sel.sum()), int(ok[sel].sum())
        if n == 0:
            continue
        ci = wilson_interval(k, n)
        out.append({"lo": float(lo), "hi": float(hi), "n": n, "passed": k, "rate": k / n,
                    "ci_lo": ci[0], "ci_hi": ci[1]})  # fmt: skip
    return out


def _quantiles(v: NDArray[np.float64]) -> dict[str, float | None]:
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"n": 0, "median": None, "p95": None, "max": None}
    return {"n": int(v.size), "median": float(np.median(v)),
            "p95": float(np.quantile(v, 0.95)), "max": float(v.max())}  # fmt: skip


#: The error columns of the report: (column, label).
ERRORS = (
    ("final_error", "MuJoCo vs plan at the end"),
    ("max_error", "MuJoCo vs plan, largest over the run"),
    ("plan_final_error", "plan vs goal (planner's own error)"),
    ("goal_error", "MuJoCo vs goal"),
    ("fidelity_error", "MuJoCo vs reduced model (fidelity)"),
    ("closed_loop_goal_error", "closed loop: MuJoCo vs goal"),
)


def _k(table: Any) -> NDArray[np.float64]:
    """k of every case: the model's (when it was built), else the spec's."""
    k = column(table, "model_k")
    given = column(table, "robot_k")
    return np.where(np.isfinite(k), k, given)


def _friction(table: Any) -> NDArray[np.float64]:
    """μ of every case: the spec's (when it gives one), else the model's (when it was built)."""
    given = column(table, "robot_friction")
    return np.where(np.isfinite(given), given, column(table, "model_mu"))


def _planners(table: Any) -> list[str]:
    """The planner of every case (``steering`` or ``minimum_time``; from ``plan_method`` where a
    folder written before the ``planner`` column has none; ``-`` where no plan was made)."""
    methods = table.column("plan_method").to_pylist()
    given = (table.column("planner").to_pylist() if "planner" in table.column_names
             else [None] * len(methods))  # fmt: skip
    return [p or PLANNERS.get(m or "", "-") for p, m in zip(given, methods, strict=True)]


def summary(table: Any, *, cases: int | None = None) -> dict[str, Any]:
    """The figures of the report (JSON-ready)."""
    status = np.array(table.column("status").to_pylist(), dtype=object)
    ok = status == Verdict.PASSED.value
    n = int(status.size)
    k = int(ok.sum())
    ci = wilson_interval(k, n)
    plan_ok = np.array([bool(v) for v in table.column("plan_converged").to_pylist()])
    mujoco_s = column(table, "t_playback") + column(table, "t_checks")
    out: dict[str, Any] = {
        "cases": cases if cases is not None else n,
        "rows": n,
        "counts": {s: int((status == s).sum()) for s in STATUS_COLOURS},
        "lost": int(sum(bool(v) for v in table.column("lost").to_pylist())),
        # Judged on the plan tracked with LQR: their open loop drifted (a folder written before
        # the column existed has none).
        "tracked": (
            int(sum(v is True for v in table.column("tracked").to_pylist()))
            if "tracked" in table.column_names
            else 0
        ),
        "success_rate": k / n if n else None,
        "success_ci95": list(ci),
        "plan_converged_rate": float(plan_ok.mean()) if n else None,
        "planners": dict(sorted(Counter(_planners(table)).items())),
        "errors": {c: _quantiles(column(table, c)) for c, _ in ERRORS},
        "timings": {
            "case_seconds": _quantiles(column(table, "seconds")),
            "plan_seconds": _quantiles(column(table, "t_planning")),
            "mujoco_seconds": _quantiles(mujoco_s),
            "total_case_seconds": float(np.nansum(column(table, "seconds"))),
        },
        "success_by": {
            "distance": binned_success(column(table, "distance"), ok),
            "k": binned_success(_k(table), ok),
            "friction": binned_success(_friction(table), ok),
        },
    }
    out.update(_faults_summary(table, ok))
    return out


def _faults_summary(table: Any, ok: NDArray[np.bool_]) -> dict[str, Any]:
    """For closed-loop cases: the open loop's rate (``open_loop_reached``: the plan played once
    on the same faulted plant ended within tolerance of the goal) beside the closed loop's, and
    both against the level of every fault that varies over the cases."""
    names = set(table.column_names)
    if "closed_loop_status" not in names or "open_loop_reached" not in names:
        return {}
    if all(v is None for v in table.column("closed_loop_status").to_pylist()):
        return {}
    opened = np.array([bool(v) for v in table.column("open_loop_reached").to_pylist()])
    n, k = int(opened.size), int(opened.sum())
    by: dict[str, dict[str, list[dict[str, float]]]] = {}
    for name in sorted(c for c in names if c.startswith(FAULT_PREFIX)):
        try:
            x = column(table, name)
        except (TypeError, ValueError):  # a text fault (the weak pair): not a level
            continue
        if np.unique(x[np.isfinite(x)]).size > 1:
            by[name[len(FAULT_PREFIX) :]] = {"closed": binned_success(x, ok),
                                             "open": binned_success(x, opened)}  # fmt: skip
    return {"open_loop_rate": k / n if n else None, "open_loop_ci95": list(wilson_interval(k, n)),
            "success_by_fault": by}  # fmt: skip


# ----------------------------------------------------------------------------------------------
# Figures


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return buf.getvalue()


def _rgb(s: str) -> tuple[float, float, float]:
    r, g, b = STATUS_COLOURS[s]
    return r / 255, g / 255, b / 255


def _error_bars(bins: Sequence[dict], rate: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
    """Distances from the rates to their interval's ends, never negative (at a rate of 0 or 1
    the Wilson bound equals the rate up to rounding, which matplotlib refuses)."""
    lo = rate - np.array([b["ci_lo"] for b in bins])
    hi = np.array([b["ci_hi"] for b in bins]) - rate
    return np.maximum(lo, 0.0), np.maximum(hi, 0.0)


def success_figure(bins: Sequence[dict], *, xlabel: str, title: str,
                   open_bins: Sequence[dict] | None = None) -> bytes:  # fmt: skip
    """Success rate per bin with its 95 % Wilson interval and the bin's count (with
    ``open_bins``, the open loop's rate on the same cases beside it)."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    if open_bins:
        x = np.array([(b["lo"] + b["hi"]) / 2 for b in open_bins])
        rate = np.array([b["rate"] for b in open_bins])
        lo, hi = _error_bars(open_bins, rate)
        ax.errorbar(x, rate, yerr=[lo, hi], fmt="s--", color=(0.45, 0.45, 0.45), capsize=3,
                    label="open loop, same cases (95 % Wilson interval)")  # fmt: skip
    if bins:
        x = np.array([(b["lo"] + b["hi"]) / 2 for b in bins])
        rate = np.array([b["rate"] for b in bins])
        lo, hi = _error_bars(bins, rate)
        ax.errorbar(x, rate, yerr=[lo, hi], fmt="o-", color=_rgb(Verdict.PASSED.value), capsize=3,
                    label=("closed loop" if open_bins else "success rate")
                    + " (95 % Wilson interval)")  # fmt: skip
        for b, xi, r in zip(bins, x, rate, strict=True):
            ax.annotate(f"n={b['n']}", (xi, r), textcoords="offset points", xytext=(0, 8),
                        ha="center", fontsize=7)  # fmt: skip
        ax.legend(loc="lower left", fontsize=8)
    else:
        ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes)
    ax.set_ylim(-0.05, 1.1)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("success rate [fraction of cases]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _png(fig)


def _log10(v: NDArray[np.float64]) -> NDArray[np.float64]:
    v = v[np.isfinite(v)]
    return np.log10(np.maximum(v, 1e-16))


def errors_figure(table: Any) -> bytes:
    """Histograms of log10 of the error columns (:data:`ERRORS`), by status."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(11, 6.2))
    status = np.array(table.column("status").to_pylist(), dtype=object)
    for ax, (col, label) in zip(axes.flat, ERRORS, strict=False):
        v = column(table, col)
        data = [(s, _log10(v[status == s])) for s in (Verdict.PASSED.value, Verdict.FAILED.value)]
        data = [(s, d) for s, d in data if d.size]
        if data:
            ax.hist([d for _, d in data], bins=20, stacked=True,
                    color=[_rgb(s) for s, _ in data], label=[s for s, _ in data])  # fmt: skip
            ax.legend(fontsize=7)
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("log10 error [m or rad; R = 1]")
        ax.set_ylabel("cases")
    for ax in axes.flat[len(ERRORS) :]:
        ax.axis("off")
    fig.suptitle("Error distributions (largest over ϑ, ϕ, ψ, x, y)")
    fig.tight_layout()
    return _png(fig)


def timings_figure(table: Any) -> bytes:
    """Histograms of the planning time and of the MuJoCo time (playback + checks) per case."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, (v, title) in zip(axes, (
        (column(table, "t_planning"), "Planning time per case"),
        (column(table, "t_playback") + column(table, "t_checks"),
         "MuJoCo time per case (playback + checks)"),
    ), strict=True):  # fmt: skip
        v = v[np.isfinite(v)]
        if v.size:
            ax.hist(v, bins=20, color=(0.3, 0.45, 0.7))
            ax.axvline(float(np.median(v)), color="k", ls="--", lw=1,
                       label=f"median {np.median(v):.3g} s")  # fmt: skip
            ax.legend(fontsize=8)
        ax.set_title(title)
        ax.set_xlabel("wall time [s]")
        ax.set_ylabel("cases")
    fig.tight_layout()
    return _png(fig)


# ----------------------------------------------------------------------------------------------
# Markdown


def _g(v: Any, spec: str = ".3g") -> str:
    return fmt(v, spec, missing="-")


def _faults_markdown(s: dict) -> list[str]:
    """The closed loop beside the open loop, overall and against every varying fault."""
    if "open_loop_rate" not in s:
        return []
    lo, hi = s["open_loop_ci95"]
    lines = ["## Closed loop beside open loop", "",
             f"- closed loop (the verdict above): {_g(s['success_rate'], '.3f')} "
             f"({s['success_ci95'][0]:.3f} – {s['success_ci95'][1]:.3f})",
             f"- open loop on the same cases and faults (reached the goal within tolerance): "
             f"{_g(s['open_loop_rate'], '.3f')} ({lo:.3f} – {hi:.3f})", ""]  # fmt: skip
    for name, both in s["success_by_fault"].items():
        fig = f"success_vs_fault_{name}"
        lines += [f"### Against the fault `{name}`", "", f"![{fig}]({fig}.png)", ""]
        rows = [(_g(c["lo"]) if c["lo"] == c["hi"] else f"{_g(c['lo'])} – {_g(c['hi'])}",
                 c["n"], f"{c['rate']:.2f} ({c['ci_lo']:.2f} – {c['ci_hi']:.2f})",
                 f"{o['rate']:.2f} ({o['ci_lo']:.2f} – {o['ci_hi']:.2f})")
                for c, o in zip(both["closed"], both["open"], strict=True)]  # fmt: skip
        lines += [*markdown_table([name, "cases", "closed loop (95 %)", "open loop (95 %)"],
                                  rows), ""]  # fmt: skip
    return lines


def _bins_table(bins: Sequence[dict], name: str, unit: str) -> list[str]:
    rows = [(_g(b["lo"]) if b["lo"] == b["hi"] else f"{_g(b['lo'])} – {_g(b['hi'])}", b["n"],
             b["passed"], f"{b['rate']:.2f}", f"{b['ci_lo']:.2f} – {b['ci_hi']:.2f}")
            for b in bins]  # fmt: skip
    return markdown_table([f"{name} [{unit}]", "cases", "passed", "rate", "95 % interval"], rows)


def _cell(text: str | None) -> str:
    """A cause or an attribution in a table cell: one line, cut at a clause."""
    return clip((text or "").replace("\n", " "), MAX_CAUSE).replace("|", "\\|")


def report_markdown(table: Any, spec: Any = None) -> str:
    """``report.md``: the verdict first, then the figures and the failing cases."""
    s = summary(table, cases=getattr(spec, "cases", None))
    title = getattr(spec, "name", "campaign")
    lines = [f"# Campaign report: {title}", ""]
    if spec is not None:
        lines += [spec.description or "", "",
                  f"- seed {spec.seed}, spec hash `{spec.hash[:16]}`"]  # fmt: skip
    c = s["counts"]
    lines += [
        f"- rows: {s['rows']} of {s['cases']} cases ({c['passed']} passed, {c['failed']} failed, "
        f"{c['error']} errors; {s['lost']} lost to workers; {s['tracked']} judged tracked after "
        "an open-loop drift)",
        f"- **success rate {_g(s['success_rate'], '.3f')}** (95 % Wilson interval "
        f"{s['success_ci95'][0]:.3f} – {s['success_ci95'][1]:.3f}); plan converged in "
        f"{_g(s['plan_converged_rate'], '.3f')} of the cases",
        "- planner (the plan played): "
        + ", ".join(f"{name} {count}" for name, count in s["planners"].items()),
        "- a case passes when the plan converged and MuJoCo passed the checks of `validate` "
        "(error to plan at the end and over the run, the reduced model's fidelity, slip, "
        "friction demand); a closed-loop case when the closed loop reached the goal",
        "", "## Errors (largest over ϑ, ϕ, ψ, x, y)", "",
    ]  # fmt: skip
    errors = [(label, q["n"], *(_g(q[k], ".2e") for k in ("median", "p95", "max")))
              for col, label in ERRORS for q in [s["errors"][col]]]  # fmt: skip
    lines += markdown_table(("error", "cases", "median", "95th percentile", "max"), errors)
    t = s["timings"]
    timings = [(label, *(_g(t[key][k]) for k in ("median", "p95", "max")))
               for key, label in (("case_seconds", "whole case"), ("plan_seconds", "planning"),
                                  ("mujoco_seconds", "MuJoCo playback + checks"))]  # fmt: skip
    lines += [
        "",
        "## Timings (wall clock per case)",
        "",
        *markdown_table(("", "median [s]", "95th percentile [s]", "max [s]"), timings),
    ]
    lines += ["", f"Sum over cases: {t['total_case_seconds']:.1f} s.", ""]
    for key, name, unit, fig in (("distance", "distance start → goal", "m", "success_vs_distance"),
                                 ("k", "k = Jxx/Jzz", "-", "success_vs_k"),
                                 ("friction", "friction μ", "-", "success_vs_friction")):  # fmt: skip
        lines += [f"## Success against {name}", "", f"![{fig}]({fig}.png)", ""]
        lines += [*_bins_table(s["success_by"][key], name, unit), ""]
    lines += _faults_markdown(s)
    lines += ["## Distributions", "", "![errors](errors.png)", "", "![timings](timings.png)", ""]
    status = table.column("status").to_pylist()
    bad = [j for j, st in enumerate(status) if st != Verdict.PASSED.value]
    lines += [f"## Cases that did not pass ({len(bad)})", ""]
    if bad:
        names, causes = table.column("name").to_pylist(), table.column("cause").to_pylist()
        ids = table.column("case_id").to_pylist()
        planners = _planners(table)
        rows = [(ids[j], names[j], planners[j], status[j], _cell(causes[j]))
                for j in bad[:MAX_LISTED]]  # fmt: skip
        head = ("case", "name", "planner", "status", "cause")
        found = (table.column("attribution").to_pylist() if "attribution" in table.column_names
                 else [None] * len(status))  # fmt: skip
        if any(found[j] for j in bad):  # campaign --attribute: which fault each one needs
            rows = [(*r, _cell(found[j])) for r, j in zip(rows, bad, strict=False)]
            head = (*head, "attribution")
        lines += markdown_table(head, rows)
        if len(bad) > MAX_LISTED:
            lines.append(f"\n… and {len(bad) - MAX_LISTED} more (see results.parquet).")
    else:
        lines.append("none")
    lines += ["", "Replay a case on its own: `sphere-rotors play <campaign>/cases/<name>.toml`. "
              "The contact paths of every case: `rerun contact_paths.rrd`.", ""]  # fmt: skip
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------
# Rerun overlay


def contact_paths_recording(table: Any, path: str | Path, *, name: str = "campaign") -> Path:
    """A Rerun recording of every case's planned contact path, on the plane (``world/paths/
    <status>``) and on the sphere in the shell frame (``sphere/paths/<status>``), with the starts
    and goals, coloured by status (:data:`STATUS_COLOURS`)."""
    import rerun as rr
    import rerun.blueprint as rrb

    from ..app.recording import (
        APP_ID,
        great_circle,
        plane_path,
        recording_file,
        recording_id_for,
        sphere_path,
    )

    rec = rr.RecordingStream(APP_ID, recording_id=recording_id_for(f"campaign:{name}"),
                             send_properties=False)  # fmt: skip
    bp = rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="Planned contact paths on the plane"),
            rrb.Spatial3DView(origin="sphere", name="Contact paths on the sphere (shell frame)"),
            rrb.TextDocumentView(origin="description", name="Campaign"),
            column_shares=[3, 2, 1],
        ),
        collapse_panels=True,
    )
    with recording_file(rec, path, default_blueprint=bp):
        rec.send_recording_name(f"campaign {name}")
        status = table.column("status").to_pylist()
        names = table.column("name").to_pylist()
        cols = {c: table.column(c).to_pylist() for c in ("path_theta", "path_phi", "path_x",
                                                         "path_y")}  # fmt: skip
        radius = column(table, "model_R")
        R = float(np.nanmedian(radius)) if np.isfinite(radius).any() else 1.0
        starts, goals = [], []
        for s in STATUS_COLOURS:
            plane, sphere, labels = [], [], []
            for j, st in enumerate(status):
                if st != s or not cols["path_x"][j]:
                    continue
                st5 = np.zeros((len(cols["path_x"][j]), 5))
                st5[:, 0], st5[:, 1] = cols["path_theta"][j], cols["path_phi"][j]
                st5[:, 3], st5[:, 4] = cols["path_x"][j], cols["path_y"][j]
                plane.append(plane_path(st5))
                sphere.append(sphere_path(st5, R))
                labels.append(names[j])
                starts.append(plane[-1][0])
                goals.append(plane[-1][-1])
            if not plane:
                continue
            colour = (*STATUS_COLOURS[s], 170)
            rec.log(f"world/paths/{s}", rr.LineStrips3D(plane, radii=0.006 * R, colors=colour,
                                                       labels=labels, show_labels=False),
                    static=True)  # fmt: skip
            rec.log(f"sphere/paths/{s}", rr.LineStrips3D(sphere, radii=0.005 * R, colors=colour,
                                                        labels=labels, show_labels=False),
                    static=True)  # fmt: skip
        if starts:
            rec.log("world/starts", rr.Points3D(starts, radii=0.02 * R, colors=(0, 0, 0)),
                    static=True)  # fmt: skip
            rec.log("world/goals", rr.Points3D(goals, radii=0.02 * R, colors=(40, 90, 230)),
                    static=True)  # fmt: skip
        rec.log("sphere/shell", rr.Ellipsoids3D(half_sizes=[[R, R, R]],
                                                colors=[(150, 170, 200, 40)], fill_mode="solid"),
                static=True)  # fmt: skip
        rec.log("sphere/singular_circle", rr.LineStrips3D(
            [great_circle(R, 2)], radii=0.01 * R, colors=(200, 0, 200),
            labels=["singular great circle ϑ = ±π/2"], show_labels=True), static=True)  # fmt: skip
        figs = summary(table)
        text = "\n".join(
            [f"# Campaign {name}", "", f"{figs['rows']} cases: " + ", ".join(
                f"{v} {k}" for k, v in figs["counts"].items()), "",
             "Colours: " + ", ".join(f"{k} rgb{STATUS_COLOURS[k]}" for k in STATUS_COLOURS),
             "", "Black points: starts; blue points: goals (planned end)."]
        )  # fmt: skip
        rec.log("description", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN),
                static=True)  # fmt: skip
    return Path(path)


# ----------------------------------------------------------------------------------------------
# The report folder


def write_report(table: Any, out: str | Path, *, spec: Any = None, recording: bool = True,
                 notes: Sequence[str] = ()) -> Path:  # fmt: skip
    """Write the campaign report into ``out`` (all or nothing); returns the path of report.md.
    ``notes``: what happened to the folder (files set aside), listed at the end of report.md."""
    import matplotlib

    matplotlib.use("Agg")
    s = summary(table, cases=getattr(spec, "cases", None))
    figures = {
        "success_vs_distance": success_figure(
            s["success_by"]["distance"], xlabel="distance start → goal on the plane [m]",
            title="Success rate against the distance to the goal"),
        "success_vs_k": success_figure(
            s["success_by"]["k"], xlabel="inertia ratio k = Jxx/Jzz [-]",
            title="Success rate against k"),
        "success_vs_friction": success_figure(
            s["success_by"]["friction"], xlabel="shell-floor friction coefficient μ [-]",
            title="Success rate against friction"),
        "errors": errors_figure(table),
        "timings": timings_figure(table),
    }  # fmt: skip
    for name, both in s.get("success_by_fault", {}).items():
        figures[f"success_vs_fault_{name}"] = success_figure(
            both["closed"], open_bins=both["open"], xlabel=f"fault {name}",
            title=f"Closed loop (and open loop) against {name}")  # fmt: skip
    with OutputFolder(out) as folder:
        for name, png in figures.items():
            folder.write(f"{name}.png", png)
        md = report_markdown(table, spec)
        if notes:
            md += "\n## Notes on the folder\n\n" + "".join(f"- {n}\n" for n in notes)
        folder.write("report.md", md)
        folder.write("summary.json", json_text(s))
        if recording:
            contact_paths_recording(table, folder.path("contact_paths.rrd"),
                                    name=getattr(spec, "name", "campaign"))  # fmt: skip
        files = folder.commit()
    return files["report.md"]
