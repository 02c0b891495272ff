"""``sphere-rotors demo`` (``make demo``): the paper's example beside the minimum-time motion.

The example of Section III-C (``paper_k2.5``: from (0, 0, 3π/4, 2, 2) to the origin, k = 2.5,
planned with the paper's steering strategy of Fig. 3) and the same start and goal planned with
the default minimum-time planner, each planned, played in MuJoCo and checked. One folder
(``--out``, default ``out/demo``), written all or nothing, receives::

    steering/        the run folder of the paper's plan, as ``play`` writes it
    minimum_time/    the run folder of the minimum-time motion, as ``play`` writes it
    summary.md       per planner: planned and executed time, rolling distance, verdict
    summary.json     the same as JSON (reproducible: no wall-clock time)
    comparison.png   both contact paths on the plane, and ϑ, ψ over the executed motion

The steering run's video is a faster time-lapse than ``play``'s default (its 41 s of motion in
5 s of video), which keeps the demo's wall time within 45 s on two cores.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ..extras import require
from ..planning.planner import PLANNER_LABELS
from ..planning.planner_options import PlannerOptions
from ..planning.state import STATE_NAMES
from ..planning.timing.time_plan import motion_seconds
from .arguments import EXIT_FAILED, UsageError, path_arg
from .jsonio import json_text
from .markdown import table
from .outputs import OutputError, OutputFolder
from .paths_figure import (
    FIGURE_COLOURS,
    SINGULAR_COLOUR,
    coloured_path,
    png_bytes,
    sample_pieces,
    style_plane,
)
from .play import PlayOptions, PlayOutputs, play_scenario
from .scenario_files import Scenario, load_scenario
from .video import VideoOptions

DEFAULT_OUT = Path("out/demo")
#: The paper's example (a shipped scenario).
PAPER_SCENARIO = "paper_k2.5"
#: Simulated seconds per video second of the steering run (its 41 s in 5 s of video: 100 frames
#: at 20 fps, as many as the minimum-time run's); play's default 6 would render 137.
STEERING_TIMELAPSE = 10.0
#: The curves of the two runs in comparison.png, and their paths' widths on the plane.
RUN_COLOURS = {"steering": "tab:blue", "minimum_time": "tab:orange"}
RUN_WIDTHS = {"steering": 1.0, "minimum_time": 2.5}


def demo_scenarios() -> dict[str, Scenario]:
    """The two runs of the demo, by planner: the paper's example as shipped (steering), and the
    same start, goal and robot with the default planner options (the minimum-time motion)."""
    paper = load_scenario(PAPER_SCENARIO)
    fastest = replace(
        paper, name=f"{paper.name}_minimum_time", planner=PlannerOptions(), path=None,
        description=f"The start, goal and robot of {paper.name} (Section III-C) with the default "
                    "planner: the minimum-time motion through the singular line.",
    )  # fmt: skip
    return {"steering": paper, "minimum_time": fastest}


def path_length(states: Any) -> float:
    """Length of the contact path on the plane of states (N, 5) [m]: Σ |Δ(x, y)|."""
    s = np.asarray(states, dtype=float)
    return float(np.hypot(np.diff(s[:, 3]), np.diff(s[:, 4])).sum()) if len(s) > 1 else 0.0


def run_summary(name: str, res: PlayOutputs) -> dict[str, Any]:
    """One run's entry of summary.json."""
    run = res.run
    return {
        "folder": name, "scenario": run.scenario.name, "planner": run.plan.planner,
        "planner_label": PLANNER_LABELS[run.plan.planner],
        "plan_status": run.plan.status.value, "planned_seconds": run.plan.duration,
        "executed_seconds": run.motion_duration,
        "rolling_distance": run.plan.quality().rolling_distance,
        "rolling_distance_mujoco": path_length(run.playback.trace.state),
        "verdict": run.verdict.value, "cause": run.cause,
        "final_error_to_plan": max(run.checks.final_error),
    }  # fmt: skip


def summary_markdown(runs: list[dict[str, Any]]) -> str:
    """summary.md: one row per run, and how the two compare."""
    rows = [(r["folder"] + "/", r["planner_label"], f"{r['planned_seconds']:.2f}",
             motion_seconds(r["executed_seconds"]), f"{r['rolling_distance']:.3f}",
             f"{r['rolling_distance_mujoco']:.3f}", f"{r['final_error_to_plan']:.1e}",
             r["verdict"] + (f": {r['cause']}" if r["cause"] else ""))
            for r in runs]  # fmt: skip
    lines = ["# The paper's example beside the minimum-time motion", "",
             f"From (0, 0, 3π/4, 2, 2) to the origin, k = 2.5 (`{PAPER_SCENARIO}`): each plan "
             "played in MuJoCo and checked. Planned: the plan's own duration; executed: the "
             "motion MuJoCo played (the time-optimal timing of the planned path within the "
             "robot's limits); rolling distance: the contact path's length on the plane.", "",
             *table(("run", "planner", "planned [s]", "executed [s]", "rolling, plan [m]",
                     "rolling, MuJoCo [m]", "final error to plan", "verdict"), rows,
                    "llrrrrrl")]  # fmt: skip
    by = {r["planner"]: r for r in runs}
    if {"steering", "minimum_time"} <= set(by):
        s, m = by["steering"], by["minimum_time"]
        if m["executed_seconds"] > 0 and m["rolling_distance"] > 0:
            lines += ["", f"The minimum-time motion executes {s['executed_seconds'] / m['executed_seconds']:.1f}× "
                      f"faster and rolls {s['rolling_distance'] / m['rolling_distance']:.1f}× "
                      "less than the paper's steering plan."]  # fmt: skip
    lines += ["", "Figures: `comparison.png` (both runs), `<run>/paths.png` (each run's contact "
              "path on the plane and on the sphere, as Fig. 6); each run folder holds the plan, "
              "the MuJoCo trace, `report.md`, `recording.rrd` (`sphere-rotors view <run>`) and "
              "`video.mp4`."]  # fmt: skip
    return "\n".join(lines) + "\n"


def comparison_png(results: dict[str, PlayOutputs]) -> bytes:
    """comparison.png: both planned contact paths on the plane (coloured by manoeuvre part),
    and MuJoCo's ϑ and ψ over each executed motion (time as a share of it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b, c) = plt.subplots(1, 3, figsize=(15, 4.8), layout="constrained",
                                  width_ratios=(1.2, 1, 1))  # fmt: skip
    for name, res in results.items():
        run = res.run
        s = sample_pieces(run.plan.plan)
        x = s["state"]
        lw = RUN_WIDTHS[name]
        coloured_path(a, x[:, 3], x[:, 4], s["kind"], lw=lw)
        label = (f"{PLANNER_LABELS[run.plan.planner]}: {motion_seconds(run.motion_duration)} s, "
                 f"rolls {run.plan.quality().rolling_distance:.2f} m")  # fmt: skip
        a.plot([], [], color="k", lw=lw, label=label)
        tr = run.playback.trace
        step = max(1, len(tr) // 3000)
        t = np.asarray(tr.t)[::step]
        st = np.asarray(tr.state)[::step]
        share = t / run.motion_duration if run.motion_duration > 0 else t
        for ax, j in ((b, STATE_NAMES.index("theta")), (c, STATE_NAMES.index("psi"))):
            ax.plot(share, st[:, j], color=RUN_COLOURS[name], lw=1.2,
                    label=f"{name.replace('_', ' ')} (T = {motion_seconds(run.motion_duration)} s)")  # fmt: skip
    start = next(iter(results.values())).run.scenario.start
    a.plot([start[3]], [start[4]], "ko", ms=4)
    a.plot([0.0], [0.0], "k*", ms=9)
    for kind, label in (("heading", "heading"), ("position_a", "position circle a"),
                        ("position_b", "position circle b"), ("launch", "launch"),
                        ("landing", "landing")):  # fmt: skip
        a.plot([], [], color=FIGURE_COLOURS[kind], lw=1, label=f"  part: {label}")
    style_plane(a, "planned contact paths on the plane, by manoeuvre part", fontsize=7,
                loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2)  # fmt: skip
    for sign in (-1, 1):
        b.axhline(sign * math.pi / 2, color=SINGULAR_COLOUR, ls="--", lw=0.8)
    for ax in (b, c):
        ax.set_xlabel("t / T (T: the run's executed motion)")
        ax.grid(alpha=0.3)
    b.set(ylabel="ϑ [rad]", title="ϑ in MuJoCo (dashed: the singular line ϑ = ±π/2)")
    c.set(ylabel="ψ [rad]", title="heading ψ in MuJoCo")
    b.legend(fontsize=8, loc="best")
    return png_bytes(fig)


def run_demo(
    out: str | Path = DEFAULT_OUT,
    *,
    video: bool = True,
    progress: bool = True,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Plan, play and check both runs and write the demo folder ``out``, all or nothing.

    Returns the summary (summary.json's content).

    Raises
    ------
    OutputError
        Before any work, when ``out`` cannot receive the demo.
    """
    results: dict[str, PlayOutputs] = {}
    with OutputFolder(out) as folder:
        for name, scenario in demo_scenarios().items():
            log(f"---       {name}/: {scenario.name} with {PLANNER_LABELS[name]}")
            opts = PlayOptions(video=video, progress=progress,
                               video_options=VideoOptions(timelapse=STEERING_TIMELAPSE)
                               if name == "steering" else VideoOptions())  # fmt: skip
            results[name] = play_scenario(scenario, folder.folder(name), opts, log=log)
            log(f"verdict   {results[name].run.verdict.value}")
        runs = [run_summary(name, res) for name, res in results.items()]
        summary = {"passed": all(r["verdict"] == "passed" for r in runs), "runs": runs}
        folder.write("summary.json", json_text(summary))
        folder.write("summary.md", summary_markdown(runs))
        folder.write("comparison.png", comparison_png(results))
        folder.commit()
    return summary


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``demo``."""
    p.add_argument("--out", type=path_arg, default=DEFAULT_OUT,
                   help=f"output folder (default {DEFAULT_OUT})")  # fmt: skip
    p.add_argument("--no-video", action="store_true", help="skip the two video.mp4")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    """Run ``demo``: exit 0 when both runs passed, 1 when one failed (the folder is written
    either way); bad input raises (exit 2)."""
    if not args.no_video:
        require("video", "video.mp4 (or demo --no-video)")
    wall = time.perf_counter()
    try:
        summary = run_demo(args.out, video=not args.no_video, progress=not args.no_progress)
    except OutputError as e:
        raise UsageError(str(e)) from None
    print(f"\n{summary_markdown(summary['runs'])}")
    print(f"wrote     {args.out}/ (steering/, minimum_time/, summary.md, summary.json, "
          f"comparison.png) in {time.perf_counter() - wall:.1f} s")  # fmt: skip
    return 0 if summary["passed"] else EXIT_FAILED
