"""Reproduce the simulation study of Section III-C (Figs. 4-8) of the seed paper.

Usage::

    .venv/bin/python scripts/reproduce_paper.py [--out out/reproduction] [--quick] [--workers 2]

Writes ``report.md``, ``data.json``, ``sweep.csv`` and ``fig4.png`` ... ``fig8.png`` (plus
``fig_eta_scan.png`` and ``fig_laws.png``, the constant-versus-automatic η comparison) into the
output folder, each file atomically.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import platform
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import matplotlib.ticker
import numpy as np

from sphere_rotors import reproduction as rp
from sphere_rotors.app.atomic import write_atomic
from sphere_rotors.app.jsonio import json_text
from sphere_rotors.app.paths_figure import contact_paths_figure, style_plane
from sphere_rotors.batch.engine import dask_client
from sphere_rotors.planning.orientation import contact_point_on_sphere

#: One colour per coordinate in every figure (Figs. 4, 5 and the η scan); none of them is a
#: part colour of Figs. 6-7.
COORD_COLOURS = {"theta": "#7b3294", "phi": "#e08214", "psi": "#1b9e9e", "x": "#8c510a",
                 "y": "#2166ac"}  # fmt: skip
COORD_LABELS = {"theta": "ϑ", "phi": "ϕ", "psi": "ψ", "x": "x", "y": "y"}
QUICK_KS = (0.0, 2.5, 10.0)
QUICK_ETAS = (0.2, 0.4, 0.6, 0.8, 0.96)
QUICK_SCAN = tuple(round(0.3 + 0.1 * j, 2) for j in range(8))
QUICK_LAW_KS = (0.0, 2.5, 10.0)
QUICK_LAW_DISTANCES = (1.0, 2.0 * 2**0.5, 10.0)
QUICK_LAW_DISTANCE_KS = (2.5,)


# --------------------------------------------------------------------------------------------
# Atomic output


def write_text(path: Path, text: str) -> None:
    """Write a text file atomically (temp file in the same folder, then ``os.replace``)."""
    write_atomic(path, text.encode("utf-8"))


def save_figure(fig: plt.Figure, path: Path) -> None:
    """Save a figure as PNG atomically and close it."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    write_atomic(path, buf.getvalue())


# --------------------------------------------------------------------------------------------
# Figures


def fig_time_histories(run: rp.ExampleRun, part: str, title: str) -> plt.Figure:
    """Figs. 4-5: x, y (top) and ψ, ϑ, ϕ (bottom) over one part; one colour per coordinate,
    the same in both figures (:data:`COORD_COLOURS`)."""
    s = rp.sample_part(run.result, [part])
    t, x = s["t"], s["state"]
    fig, (a, b) = plt.subplots(2, 1, figsize=(8, 6), sharex=True, layout="constrained")
    for j, name in ((3, "x"), (4, "y")):
        a.plot(t, x[:, j], color=COORD_COLOURS[name], label=COORD_LABELS[name])
    a.set_ylabel("x, y [m]")
    a.grid(alpha=0.3)
    for j, name in ((2, "psi"), (0, "theta"), (1, "phi")):
        b.plot(t, x[:, j], color=COORD_COLOURS[name], label=COORD_LABELS[name])
    b.set_ylabel("ϑ, ϕ, ψ [rad]")
    b.set_xlabel("t [s] (plan time)")
    b.grid(alpha=0.3)
    # Beside the axes: inside, a legend covers a curve somewhere over a whole part.
    for ax in (a, b):
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9, borderaxespad=0)
    a.set_title(title)
    return fig


def fig_contact_paths(run: rp.ExampleRun, title: str) -> plt.Figure:
    """Figs. 6-7: the contact point on the plane and on the sphere in the shell frame, over the
    nontrivial manoeuvre (:func:`~sphere_rotors.app.paths_figure.contact_paths_figure`, the
    figure every run folder's ``paths.png`` is)."""
    return contact_paths_figure(run.result.plan, title, goal=rp.PAPER_GOAL,
                                parts=("heading", "position"))  # fmt: skip


# --------------------------------------------------------------------------------------------
# Optimal refinement (sphere_rotors/refine.py): the steering plan and the refined plans


REFINE_C = 0.02  # the rotor ratio of issue 10's measurements


def refinement_runs() -> dict:
    """The paper's example (k = 2.5, η = 0.6, quintic timing, c = 0.02): the steering plan and
    its refinements for rotor effort and for rolling distance, with their quality measures."""
    from sphere_rotors.planning.params import RobotParams
    from sphere_rotors.planning.planner import PlannerOptions, plan_motion
    from sphere_rotors.planning.quality import plan_quality
    from sphere_rotors.planning.refine import RefineOptions, refine_plan

    params = RobotParams(R=1.0, k=rp.PAPER_K, c=REFINE_C)
    opts = PlannerOptions(
        eta_law="constant", eta=rp.PAPER_ETA, dT=rp.PAPER_DT, tol=rp.PAPER_TOL, timing="quintic"
    )
    steer = plan_motion(rp.PAPER_START, rp.PAPER_GOAL, params, opts)
    runs = {
        "steering": (steer.plan, plan_quality(steer.plan), steer.plan_seconds, steer.final_error)
    }
    for objective in ("rotor_effort", "rolling_distance"):
        ref = refine_plan(steer.plan, rp.PAPER_GOAL, RefineOptions(objective=objective))
        runs[objective] = (ref.plan, ref.quality, steer.plan_seconds + ref.seconds,
                           ref.final_error)  # fmt: skip
    return runs


def fig_refined_paths(runs: dict) -> plt.Figure:
    """The steering plan and the refined plans: contact path on the plane and on the sphere."""
    style = {"steering": ("0.5", "-", "steering plan"),
             "rotor_effort": ("tab:red", "-", "refined for rotor effort"),
             "rolling_distance": ("tab:blue", "--", "refined for rolling distance")}  # fmt: skip
    fig = plt.figure(figsize=(12, 6))
    a = fig.add_subplot(1, 2, 1)
    b = fig.add_subplot(1, 2, 2, projection="3d")
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 40), np.linspace(0, np.pi, 20))
    b.plot_wireframe(np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v), color="0.88", lw=0.4)
    w = np.linspace(0, 2 * np.pi, 200)
    b.plot(np.cos(w), np.sin(w), 0 * w, color="k", lw=1.2, label="singular circle")
    for key, (plan, q, _, _) in runs.items():
        colour, ls, label = style[key]
        x = plan.state(np.linspace(0.0, plan.duration, 6000))
        text = f"{label}: {q.rolling_distance:.2f} m, effort×T {q.rotor_effort:.3g}"
        a.plot(x[:, 3], x[:, 4], color=colour, ls=ls, lw=1.0, label=text)
        c = contact_point_on_sphere(x[:, 0], x[:, 1], 1.0)
        b.plot(c[:, 0], c[:, 1], c[:, 2], color=colour, ls=ls, lw=1.0)
    a.plot([rp.PAPER_START[3]], [rp.PAPER_START[4]], "ko", ms=4)
    a.plot([0.0], [0.0], "k*", ms=8)
    style_plane(a, "contact path on the plane (k = 2.5, T = 33 s)", fontsize=7, loc="upper left")
    # Few, small ticks and the title lifted clear of them (the z ticks ran into it).
    for setter in (b.set_xticks, b.set_yticks, b.set_zticks):
        setter([-1, 0, 1])
    b.tick_params(labelsize=8, pad=0)
    b.set_xlabel("shell x [m]", labelpad=2)
    b.set_ylabel("shell y [m]", labelpad=2)
    b.set_zlabel("shell z [m]", labelpad=2)
    b.view_init(elev=-30, azim=-60)
    b.set_box_aspect((1, 1, 1), zoom=0.8)
    b.set_title("contact path on the sphere (shell frame)", pad=2)
    fig.tight_layout()
    return fig


def refinement_lines(runs: dict) -> list[str]:
    """Report section: the quality measures of the three plans."""
    names = {"steering": "steering plan", "rotor_effort": "refined, rotor effort",
             "rolling_distance": "refined, rolling distance"}  # fmt: skip
    lines = [
        "",
        "## Optimal refinement of the example",
        "",
        f"`sphere_rotors.planning.refine` (c = {REFINE_C}, |ϑ|, |ϕ| ≤ 1.4, same start, goal and duration; "
        "rotor speeds start and end at 0). Figure: `fig_refined.png`.",
        "",
        "| plan | rolling distance [m] | rotor effort × T | peak rotor speed [rad/s] | "
        "max abs ϑ | final error | time to plan [s] |",
        "|---|---|---|---|---|---|---|",
    ]
    for key, (_, q, seconds, err) in runs.items():
        lines.append(f"| {names[key]} | {q.rolling_distance:.3f} | {q.rotor_effort:.4g} | "
                     f"{q.peak_rotor_speed:.4g} | {q.max_abs_theta:.4f} | {err:.1e} | "
                     f"{seconds:.3f} |")  # fmt: skip
    return lines


STATUS_MARKERS = {
    "converged": ("o", "filled"),
    "max_iterations": ("x", "cap"),
    "diverged": ("v", "diverged"),
    "singular": ("s", "singular"),
    "not_run": ("D", "part 1 failed"),
}


#: Horizontal shift [η] between the open markers of neighbouring k in Fig. 8.
ETA_DODGE = 0.006


def fig_sweep(points: Sequence[rp.SweepPoint], cap: int, title: str) -> plt.Figure:
    """Fig. 8: iterations of the second part vs η per k; non-converged points marked by status."""
    fig, ax = plt.subplots(figsize=(7, 5))
    ks = sorted({p.k for p in points})
    # A qualitative palette: in viridis k = 0 and k = 2.5 were two close shades.
    colours = [plt.cm.tab10(j) for j in (0, 1, 2, 3, 4, 5, 6, 8, 9)][: len(ks)]
    if len(ks) > len(colours):
        colours = list(plt.cm.tab20(np.linspace(0, 1, len(ks))))
    for j, (k, col) in enumerate(zip(ks, colours, strict=True)):
        pts = sorted((p for p in points if p.k == k), key=lambda p: p.eta)
        conv = [p for p in pts if p.converged]
        ax.plot([p.eta for p in conv], [p.iterations for p in conv], "-o", color=col, ms=4,
                label=f"k = {k:g}")  # fmt: skip
        # Non-converged runs of several k often share η and the iteration count (the cap, or
        # the iteration of divergence): each k is shifted by 0.006 in η (1/7 of the 0.04 grid).
        dodge = (j - (len(ks) - 1) / 2) * ETA_DODGE
        for status, (m, _) in STATUS_MARKERS.items():
            if status == "converged":
                continue
            bad = [p for p in pts if p.status == status]
            if bad:
                ax.plot([p.eta + dodge for p in bad], [p.iterations for p in bad], m, color=col,
                        ms=7, mfc="none", mew=1.5)  # fmt: skip
    for status, (m, label) in STATUS_MARKERS.items():
        if status != "converged" and any(p.status == status for p in points):
            ax.plot([], [], m, color="k", mfc="none", label=f"not converged: {label}")
    ax.axhline(cap, color="0.6", ls=":", lw=1)
    ax.set_xlabel("η (open markers of different k shifted apart)")
    ax.set_ylabel("iterations of the second part")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def fig_eta_scan(analysis: dict) -> plt.Figure:
    """Part-1 end (x, y) and iterations versus η, with the paper's values."""
    scan = analysis["scan"]
    eta = [p["eta"] for p in scan]
    fig, (a, b) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    a.plot(eta, [p["end_x"] for p in scan], ".-", color=COORD_COLOURS["x"], label="x")
    a.plot(eta, [p["end_y"] for p in scan], ".-", color=COORD_COLOURS["y"], label="y")
    a.axhline(rp.PAPER_PART1_END_XY[0], color=COORD_COLOURS["x"], ls=":",
              label=f"paper x = {rp.PAPER_PART1_END_XY[0]:g}")  # fmt: skip
    a.axhline(rp.PAPER_PART1_END_XY[1], color=COORD_COLOURS["y"], ls=":",
              label=f"paper y = {rp.PAPER_PART1_END_XY[1]:g}")  # fmt: skip
    a.axvline(rp.PAPER_ETA, color="k", ls="--", lw=0.8)
    a.set_ylabel("end of part 1 [m]")
    a.set_title(f"Part 1 (heading) versus η, k = 2.5 (dashed: the paper's η = {rp.PAPER_ETA:g})")
    a.legend(fontsize=8)
    a.grid(alpha=0.3)
    b.plot(eta, [p["iterations"] for p in scan], "k.-", label="iterations (original model)")
    b.plot(eta, [p["nilpotent_iterations"] for p in scan], "--", color="0.5",
           label="(1 − η)ⁿ contraction")  # fmt: skip
    b.axhline(rp.PAPER_HEADING_ITERATIONS, color="m", ls=":",
              label=f"paper: {rp.PAPER_HEADING_ITERATIONS}")  # fmt: skip
    b.axvline(rp.PAPER_ETA, color="k", ls="--", lw=0.8)
    b.set_xlabel("η (part 1, k = 2.5)")
    b.set_ylabel("iterations of part 1")
    b.legend(fontsize=8)
    b.grid(alpha=0.3)
    fig.tight_layout()
    return fig


# --------------------------------------------------------------------------------------------
# Report


SWEEP_FIELDS = [
    "variant", "k", "eta", "part1_eta", "part1_status", "part1_iterations", "status",
    "iterations", "final_error", "min_error", "start_x", "start_y", "bounds_ok",
    "first_bound_ok", "max_excursion", "seconds",
]  # fmt: skip


def sweep_csv(points: Sequence[rp.SweepPoint]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=SWEEP_FIELDS, lineterminator="\n")
    w.writeheader()
    for p in points:
        row = asdict(p)
        w.writerow({k: (f"{row[k]:.6g}" if isinstance(row[k], float) else row[k])
                    for k in SWEEP_FIELDS})  # fmt: skip
    return buf.getvalue()


def sweep_table(points: Sequence[rp.SweepPoint]) -> str:
    """η rows × k columns: iterations, with the status of non-converged points."""
    ks = sorted({p.k for p in points})
    etas = sorted({p.eta for p in points})
    cell = {(p.k, p.eta): p for p in points}
    lines = ["| η | " + " | ".join(f"k = {k:g}" for k in ks) + " |",
             "|---|" + "---|" * len(ks)]  # fmt: skip
    for e in etas:
        row = []
        for k in ks:
            p = cell.get((k, e))
            if p is None:
                row.append("")
            elif p.converged:
                row.append(str(p.iterations))
            elif p.status == "not_run":
                row.append(f"**part 1 {p.part1_status}**")
            else:
                row.append(f"**{p.status}** ({p.iterations}, err {p.final_error:.2g})")
        lines.append(f"| {e:.2f} | " + " | ".join(row) + " |")
    return "\n".join(lines)


def example_lines(run: rp.ExampleRun) -> list[str]:
    h, p = run.heading, run.position
    out = [
        f"- k = {run.k:g}, η = {run.eta:g}: **{run.status}**, planned in {run.plan_seconds:.3f} s"
    ]
    for part in (h, p):
        if part is None:
            continue
        errs = ", ".join(f"{e:.3g}" for e in part.errors)
        out.append(
            f"  - {part.name}: {part.iterations} iterations ({part.status}); end state "
            f"({', '.join(f'{v:.4f}' for v in part.end_state)}); errors: {errs}"
        )
    return out


def fig_laws(laws: dict) -> plt.Figure:
    """Constant versus automatic η: motion duration over k (paper distance) and over distance."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2))
    rows = laws["k"]
    ks = [r["k"] for r in rows]

    def dur(r: dict, key: str) -> float:
        p = r[key]
        return p["duration"] if p and p["status"] == "converged" else np.nan

    a.plot(ks, [dur(r, "auto") for r in rows], "o-", color="k", label="automatic η (default)")
    a.plot(ks, [dur(r, "constant_paper_eta") for r in rows], "s--", color="tab:red",
           label="constant η = 0.6")  # fmt: skip
    a.plot(ks, [dur(r, "constant_best") for r in rows], "^:", color="tab:blue",
           label="constant, best η of the scan")  # fmt: skip
    a.set_xlabel("k")
    a.set_ylabel("motion duration [s] (ΔT = 1)")
    a.set_title("paper example (distance 2√2)")
    a.grid(alpha=0.3)
    a.legend(loc="best", fontsize=8)
    for k, colour in zip(sorted({r["k"] for r in laws["distance"]}), ("k", "tab:green", "tab:purple"),
                         strict=False):  # fmt: skip
        rr = [r for r in laws["distance"] if r["k"] == k]
        ds = [r["distance"] for r in rr]
        b.plot(ds, [dur(r, "auto") for r in rr], "o-", color=colour, label=f"auto, k = {k:g}")
        b.plot(ds, [dur(r, "constant_best") for r in rr], "^:", color=colour,
               label=f"constant best η, k = {k:g}")  # fmt: skip
    b.set_xscale("log")
    b.set_yscale("log")
    # Plain numbers on the log axes (matplotlib's default labels read "2×10¹").
    plain = matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}")
    for axis in (b.xaxis, b.yaxis):
        axis.set_major_formatter(plain)
        axis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    b.yaxis.set_major_locator(matplotlib.ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
    b.xaxis.set_major_locator(matplotlib.ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
    b.set_xlabel("distance start–goal [m]")
    b.set_ylabel("motion duration [s]")
    b.set_title("over distance (missing: no η of the scan converges)")
    b.grid(alpha=0.3, which="both")
    b.legend(loc="best", fontsize=7)
    fig.tight_layout()
    return fig


def law_lines(laws: dict, n_etas: int) -> list[str]:
    """The constant-versus-automatic section of the report."""

    def cell(p: dict | None) -> str:
        if p is None:
            return "none converges"
        its = f"{p['heading_iterations']} + {p['position_iterations']}"
        if p["status"] != "converged":
            return f"**{p['status']}** ({its})"
        return f"{its}, {p['duration']:.0f} s"

    def ratio(x: float | None) -> str:
        return "–" if x is None else f"{x:.2f}"

    out = [
        "## Constant versus automatic η",
        "",
        'The automatic law (`eta_law = "auto"`, the planner\'s default; '
        "`sphere_rotors.planning.steering.steering_iteration`) against the paper's constant law, on the "
        "example (start (0, 0, 3π/4, d/√2, d/√2), goal 0, ΔT = 1, tol 0.001). For the constant "
        f"law both the paper's η = 0.6 and the best of {n_etas} values of η (converged, shortest "
        "motion: a user of the constant law would have to find it by such a scan) are shown. "
        "Cells: iterations heading + position, motion duration. Plan times are wall-clock "
        "measurements (2 worker processes, shared machine).",
        "",
        "### Fig. 8-style sweep of k (distance 2√2, the paper's)",
        "",
        "| k | constant η = 0.6 | constant, best η | automatic | rejected candidates | "
        "plan time auto / constant 0.6 [ms] | duration auto / constant 0.6 | auto / best |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in laws["k"]:
        b = r["constant_best"]
        best = f"η = {b['eta']:.2f}: {cell(b)}" if b else "none converges"
        out.append(
            f"| {r['k']:g} | {cell(r['constant_paper_eta'])} | {best} | {cell(r['auto'])} | "
            f"{r['auto']['rejected']} | {1e3 * r['auto']['plan_seconds']:.1f} / "
            f"{1e3 * r['constant_paper_eta']['plan_seconds']:.1f} | "
            f"{ratio(r['ratio_to_paper_eta'])} | {ratio(r['ratio_to_best'])} |"
        )
    out += [
        "",
        "### Over distance",
        "",
        "| k | distance [m] | constant η = 0.6 | constant, best η | converging η of the scan | "
        "automatic | plan time auto [ms] | auto / best |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in laws["distance"]:
        b = r["constant_best"]
        best = f"η = {b['eta']:.2f}: {cell(b)}" if b else "none converges"
        etas = r["constant_converged_etas"]
        rng = f"{len(etas)} ({min(etas):.2f}–{max(etas):.2f})" if etas else "0"
        out.append(
            f"| {r['k']:g} | {r['distance']:.3g} | {cell(r['constant_paper_eta'])} | {best} | "
            f"{rng} | {cell(r['auto'])} | {1e3 * r['auto']['plan_seconds']:.1f} | "
            f"{ratio(r['ratio_to_best'])} |"
        )
    out += ["", "Figure: `fig_laws.png`.", ""]
    return out


def build_report(data: dict, claims: Sequence[rp.Claim], points: Sequence[rp.SweepPoint],
                 extra_points: Sequence[rp.SweepPoint]) -> str:  # fmt: skip
    s = data["settings"]
    lines = [
        "# Reproduction of Section III-C (Morinaga, Svinin, Yamamoto, IEEE T-RO 2014)",
        "",
        f"Generated by `scripts/reproduce_paper.py{' --quick' if s['quick'] else ''}` in "
        f"{data['wall_seconds']:.1f} s (Python {platform.python_version()}, numpy "
        f"{np.__version__}). Deterministic: no randomness.",
        "",
        "Setup (paper): R = 1, ΔT = 1, start (ϑ, ϕ, ψ, x, y) = (0, 0, 3π/4, 2, 2), goal 0, "
        "tolerance 0.001, constant η in both parts. The library's algorithm is used unchanged.",
        "",
        "## Paper versus ours",
        "",
        rp.claims_markdown(claims),
        "",
        "## Example runs",
        "",
    ]
    for key in ("paper_k2.5_eta0.6", "k10_eta0.5", "k10_eta0.6"):
        lines += example_lines(data["_runs"][key])
    lines += [
        "",
        "Figures: `fig4.png` (part 1 time histories), `fig5.png` (part 2), `fig6.png` (contact "
        "path on the plane and on the sphere, k = 2.5, η = 0.6), `fig7.png` (k = 10, η = 0.5), "
        "`fig8.png` (Fig. 8 sweep), `fig8_part1_eta0.6.png` (sweep variant: part 1 at η = 0.6), "
        "`fig_eta_scan.png` (part-1 η scan).",
        "",
        "## First part: which η reproduces the paper's numbers",
        "",
    ]
    a = data["heading_eta_analysis"]
    lo, hi = a["eta_interval_for_five_iterations"]
    b = a["best_match"]
    lines += [
        f"- Constant-η contraction: |ψ − ψf| → (1 − η)|ψ − ψf| per iteration in the nilpotent "
        f"approximation; from 3π/4 to 0.001 it takes ⌈{a['nilpotent_bound_real']:.3f}⌉ = "
        f"{a['nilpotent_iterations_at_paper_eta']} iterations at η = 0.6. Five iterations need "
        f"η ∈ [{lo:.4f}, {hi:.4f}).",
        f"- Scan ({len(a['scan'])} values of η, k = 2.5): best reproduction of (1.51, 2.85) is "
        f"η = {b['eta']:.2f} → ({b['end_x']:.4f}, {b['end_y']:.4f}) in {b['iterations']} "
        f"iterations (distance {b['distance_to_paper']:.4f}).",
        "",
        "| η | iterations | (1 − η)ⁿ bound | end x | end y | distance to (1.51, 2.85) |",
        "|---|---|---|---|---|---|",
    ]
    for q in a["scan"]:
        if (round(q["eta"] * 100) % 5 == 0) or q["iterations"] == rp.PAPER_HEADING_ITERATIONS:
            lines.append(
                f"| {q['eta']:.2f} | {q['iterations']} | {q['nilpotent_iterations']} | "
                f"{q['end_x']:.4f} | {q['end_y']:.4f} | {q['distance_to_paper']:.4f} |"
            )
    sw = data["sweep"]
    lines += [
        "",
        "## Fig. 8 sweep",
        "",
        f"{len(points)} runs ({len(sw['ks'])} k × {len(sw['etas'])} η), second part capped at "
        f"{sw['cap']} iterations, first part at {sw['part1_cap']} (it must reach the tolerance "
        f"to give the start of the second part); both parts use the same η (variant "
        f"`shared_eta`, as the planner does). Wall time **{sw['wall_seconds']:.1f} s** with "
        f"{sw['workers']} worker process(es); sum of per-run times {sw['cpu_seconds']:.1f} s.",
        "",
        "Convergence per k (cap-limited):",
        "",
    ]
    for k, iv in sw["intervals"].items():
        lines.append(
            f"- k = {k}: {iv['n_converged']}/{iv['n_total']} converged, η range "
            f"{iv['eta_min']}–{iv['eta_max']}, longest interval {iv['longest_interval']}; "
            f"statuses {iv['statuses']}"
        )
    lines += ["", "Iterations of the second part (bold: not converged, with iterations done "
              "and the final error):", "", sweep_table(points), ""]  # fmt: skip
    if extra_points:
        ex = data["sweep_part1_eta0.6"]
        lines += [
            "### Variant: first part always at η = 0.6",
            "",
            f"Same sweep with the first part at the paper's η = 0.6 (so the second part starts "
            f"from the same point for each k); wall time {ex['wall_seconds']:.1f} s.",
            "",
        ]
        for k, iv in ex["intervals"].items():
            lines.append(f"- k = {k}: {iv['n_converged']}/{iv['n_total']} converged, η range "
                         f"{iv['eta_min']}–{iv['eta_max']}; statuses {iv['statuses']}")  # fmt: skip
        lines += ["", sweep_table(extra_points), ""]
    if "laws" in data:
        lines += law_lines(data["laws"], data["laws"]["n_etas"])
    lines += [
        "## Notes",
        "",
        "- Statuses: `max_iterations` = cap reached; `diverged` = the error did not reach a new "
        "minimum for 8 iterations or exceeded 10× the initial error; `singular` = a circle "
        "would reach |ϑ| or |ϕ| = π/2; `not_run` = the first part failed.",
        "- k = 0 is the paper's hypothetical kinematic case (2k − 1 < 0 reverses the heading "
        "circles).",
        "",
    ]
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="out/reproduction", help="output folder")
    ap.add_argument("--quick", action="store_true", help="reduced sweep (for tests)")
    ap.add_argument("--workers", type=int, default=2, help="sweep worker processes (1 = serial)")
    return ap.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the experiments and write the report; returns the exit code."""
    args = parse_args(argv)
    wall = time.perf_counter()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    runs = {
        "paper_k2.5_eta0.6": rp.run_example(rp.PAPER_K, rp.PAPER_ETA),
        "k10_eta0.5": rp.run_example(10.0, 0.5),
        "k10_eta0.6": rp.run_example(10.0, 0.6),
    }
    analysis = rp.heading_eta_analysis(QUICK_SCAN if args.quick else None)
    scaling = rp.input_scaling()
    gamma = rp.gamma_conditioning()
    ks = QUICK_KS if args.quick else rp.FIG8_KS
    etas = QUICK_ETAS if args.quick else rp.FIG8_ETAS
    # One local Dask cluster (the batch engine's) for every sweep of the run.
    with contextlib.ExitStack() as cluster:
        client = None
        if args.workers > 1:
            client = cluster.enter_context(dask_client(None, args.workers, dashboard=False))
        points, sweep_wall = rp.fig8_sweep(ks, etas, workers=args.workers, client=client)
        extra, extra_wall = rp.fig8_sweep(ks, etas, part1_eta=rp.PAPER_ETA, workers=args.workers,
                                          client=client)  # fmt: skip
        claims = rp.build_claims(runs["paper_k2.5_eta0.6"], runs["k10_eta0.5"], runs["k10_eta0.6"],
                                 analysis, points, extra, scaling, gamma)  # fmt: skip

        def sweep_info(pts: Sequence[rp.SweepPoint], w: float, part1: float | None) -> dict:
            return {
                "ks": list(ks), "etas": list(etas), "cap": rp.FIG8_CAP, "part1_cap": rp.FIG8_PART1_CAP,
                "part1_eta": part1, "workers": args.workers, "wall_seconds": w,
                "cpu_seconds": float(sum(p.seconds for p in pts)),
                "intervals": {f"{k:g}": v for k, v in rp.convergence_intervals(pts).items()},
                "points": [asdict(p) for p in pts],
            }  # fmt: skip

        data: dict = {
            "paper": {
                "start": list(rp.PAPER_START),
                "goal": list(rp.PAPER_GOAL),
                "k": rp.PAPER_K,
                "eta": rp.PAPER_ETA,
                "dT": rp.PAPER_DT,
                "tol": rp.PAPER_TOL,
                "heading_iterations": rp.PAPER_HEADING_ITERATIONS,
                "position_iterations": rp.PAPER_POSITION_ITERATIONS,
                "part1_end_xy": list(rp.PAPER_PART1_END_XY),
                "k10_eta": rp.PAPER_K10_ETA,
            },
            "settings": {"quick": bool(args.quick), "workers": args.workers},
            "examples": {key: run.to_dict() for key, run in runs.items()},
            "heading_eta_analysis": analysis,
            "input_scaling": scaling,
            "gamma_conditioning": gamma,
            "sweep": sweep_info(points, sweep_wall, None),
            "claims": [asdict(c) for c in claims],
        }
        if extra:
            data["sweep_part1_eta0.6"] = sweep_info(extra, extra_wall, rp.PAPER_ETA)
        t_laws = time.perf_counter()
        law_pts = rp.law_comparison(
            QUICK_LAW_KS if args.quick else rp.LAW_KS,
            QUICK_LAW_DISTANCES if args.quick else rp.LAW_DISTANCES,
            QUICK_LAW_DISTANCE_KS if args.quick else rp.LAW_DISTANCE_KS,
            etas, workers=args.workers, client=client,
        )  # fmt: skip
    data["laws"] = {
        "k": rp.law_summary(law_pts["k"]),
        "distance": rp.law_summary(law_pts["distance"]),
        "n_etas": len(etas),
        "wall_seconds": time.perf_counter() - t_laws,
    }

    save_figure(
        fig_time_histories(
            runs["paper_k2.5_eta0.6"], "heading", "Fig. 4: first part (k = 2.5, η = 0.6)"
        ),
        out / "fig4.png",
    )
    save_figure(
        fig_time_histories(
            runs["paper_k2.5_eta0.6"], "position", "Fig. 5: second part (k = 2.5, η = 0.6)"
        ),
        out / "fig5.png",
    )
    save_figure(
        fig_contact_paths(runs["paper_k2.5_eta0.6"], "Fig. 6: k = 2.5, η = 0.6"), out / "fig6.png"
    )
    save_figure(fig_contact_paths(runs["k10_eta0.5"], "Fig. 7: k = 10, η = 0.5"), out / "fig7.png")
    save_figure(
        fig_sweep(points, rp.FIG8_CAP, "Fig. 8: second part, same η in both parts"),
        out / "fig8.png",
    )
    if extra:
        save_figure(
            fig_sweep(extra, rp.FIG8_CAP, "Fig. 8 variant: first part at η = 0.6"),
            out / "fig8_part1_eta0.6.png",
        )
    save_figure(fig_eta_scan(analysis), out / "fig_eta_scan.png")
    save_figure(fig_laws(data["laws"]), out / "fig_laws.png")

    refined = refinement_runs()
    save_figure(fig_refined_paths(refined), out / "fig_refined.png")
    data["refinement"] = {k: asdict(q) for k, (_, q, _, _) in refined.items()}

    data["wall_seconds"] = time.perf_counter() - wall
    data["_runs"] = runs
    report = build_report(data, claims, points, extra) + "\n".join(refinement_lines(refined))
    del data["_runs"]
    write_text(out / "data.json", json_text(data, indent=1))
    write_text(out / "sweep.csv", sweep_csv(points + extra))
    write_text(out / "report.md", report)
    n_agree = sum(c.agree for c in claims)
    print(f"{n_agree}/{len(claims)} claims agree; sweep {len(points)} runs in {sweep_wall:.1f} s")
    print(f"report: {(out / 'report.md').resolve()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
