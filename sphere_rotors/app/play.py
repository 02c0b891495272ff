"""``sphere-rotors play SCENARIO``: the scenario script — run the pipeline and write one folder.

The folder (``--out``, default ``out/<scenario name>``) receives::

    plan.json        PlanResult.to_dict() (+ scenario, time scale); no wall-clock times
    plan.csv         the plan sampled on a uniform grid of plan time (also plan.npz)
    plan_exact.json  the plan's exact controls, to replay it (docs/replay.md)
    commands.csv     the executed (time-planned) rotor commands at every control step
    trace.npz        the MuJoCo trace (Trace.save); trace_closed_loop.npz for closed-loop scenarios
    report.json      the verdict and the realisability checks (also report.md)
    binding.png      the limit that binds the time plan over the motion
    paths.png        the contact path on the plane and on the sphere by manoeuvre part (Fig. 6)
    recording.rrd    Rerun recording with its blueprint
    video.mp4        off-screen MuJoCo video (unless --no-video)
    run.json         wall-clock timings, versions and the command line (not reproducible)

The folder is written all or nothing (:class:`~sphere_rotors.io.outputs.OutputFolder`): a failed or
interrupted run leaves the previous complete result in place. Same scenario → same data
(run.json aside).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import platform
import shutil
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ..extras import require
from ..io.arguments import (
    EXIT_FAILED,
    UsageError,
    add_option_flags,
    bounded_arg,
    option_values,
    path_arg,
    seconds_arg,
    size_arg,
)
from ..io.atomic import atomic_path
from ..io.jsonio import json_text
from ..io.outputs import (
    PLAN_UNITS,
    OutputError,
    OutputFolder,
    commands_table,
    csv_text,
    npz_bytes,
    plan_table,
)
from ..io.progress import progress_bar
from ..io.scenario_files import Scenario, folder_name, load_scenario
from ..planning.feedback import FeedbackOptions
from ..planning.params import ParameterError
from ..planning.planner import PLANNER_LABELS
from ..planning.replay import replay_export
from ..planning.schema import option_named
from ..planning.timing.time_plan import motion_seconds
from ..simulation.attribution import Attribution, AttributionError, attribute, check_attributable
from ..simulation.faults import Faults
from ..simulation.pipeline import PipelineResult, run_pipeline
from ..simulation.settings import SimulationSettings
from .paths_figure import write_paths_png
from .recording import write_recording
from .report import plot_binding, report_markdown
from .video import VideoInfo, VideoOptions, write_video
from .view import add_serve_arguments, serve_recording
from .viewer import LiveViewer, check_serve_ports, rerun_executable

#: Largest video frame rate accepted [frames/s].
MAX_FPS = 240.0


@dataclass(frozen=True)
class PlayOptions:
    """Options of :func:`play_scenario`.

    Attributes
    ----------
    video : bool
        Render video.mp4.
    video_options : VideoOptions, optional
        Frame rate, size, time-lapse factor (default :class:`~sphere_rotors.app.video.VideoOptions`).
    progress : bool
        tqdm progress bars (rendering; playback when it is long).
    time_scale : float, optional
        Uniform playback time scale (None: the scenario's ``time_scale``, else its time law,
        :func:`~sphere_rotors.planning.timing.time_plan`).
    animation_rate, plot_rate : float
        Rates of the Rerun 3-D animation and time series [Hz]; paths are always complete.
    connect_url : str, optional
        Also stream the recording to a running viewer at this gRPC URL (``""``: the default).
    attribute : bool
        A failed run is run again without each of its faults
        (:func:`~sphere_rotors.simulation.attribution.attribute`); the record's ``attribution``.
    """

    video: bool = True
    video_options: VideoOptions | None = None
    progress: bool = True
    time_scale: float | None = None
    animation_rate: float = 30.0
    plot_rate: float | None = 100.0
    connect_url: str | None = None
    attribute: bool = False


@dataclass(frozen=True)
class PlayOutputs:
    """What :func:`play_scenario` produced."""

    out: Path
    files: dict[str, Path]
    timings: dict[str, float]
    run: PipelineResult = field(repr=False)
    video: VideoInfo | None = None
    attribution: Attribution | None = None


# ----------------------------------------------------------------------------------------------
# The files of one run


def plan_json(run: PipelineResult) -> dict:
    """``plan.json``: the planner's summary (no wall-clock time: that is in run.json) with the
    scenario and the playback's time scale."""
    out = run.plan.to_dict()
    out.pop("plan_seconds", None)
    for clock in ("plan_seconds", "solver_seconds"):  # the optimiser's own wall clock
        (out.get("optimal") or {}).pop(clock, None)
    out.update(scenario=run.scenario.name, time_scale=run.playback.time_scale,
               playback_status=run.playback.status.value)  # fmt: skip
    return out


def paths_title(run: PipelineResult) -> str:
    """The title of ``paths.png``: the scenario, its planner and the planned and executed
    motion times."""
    return (f"{run.scenario.name}: {PLANNER_LABELS[run.plan.planner]}, planned "
            f"{run.plan.duration:.2f} s, executed {motion_seconds(run.motion_duration)} s in MuJoCo")  # fmt: skip


def write_run_data(folder: OutputFolder, run: PipelineResult,
                   attribution: Attribution | None = None) -> dict[str, Any]:  # fmt: skip
    """Write the data files of a run into ``folder``: plan.json, plan.csv, plan.npz (units in
    the CSV header and the ``units`` entry), plan_exact.json (the exact controls,
    :func:`~sphere_rotors.planning.replay.replay_export`), commands.csv, trace.npz (and
    trace_closed_loop.npz), report.json (the run's record, ``PipelineResult.to_dict()``),
    report.md, binding.png (the limit that binds the time plan over time) and paths.png (the
    contact path on the plane and on the sphere, coloured by manoeuvre part, as Fig. 6); an
    ``attribution`` goes into report.json and report.md. Returns the plan summary and the
    report (for the recording)."""
    summary = plan_json(run)
    folder.write("plan.json", json_text(summary))
    table = plan_table(run.plan.plan)
    folder.write("plan.csv", csv_text(table, PLAN_UNITS))
    folder.write("plan.npz", npz_bytes(table, PLAN_UNITS))
    folder.write("plan_exact.json", json_text(replay_export(run.plan)))  # docs/replay.md
    folder.write("commands.csv", csv_text(*commands_table(run.playback)))
    with folder.writing("trace.npz") as p:
        run.playback.trace.save(p)
    if run.closed_loop is not None:
        with folder.writing("trace_closed_loop.npz") as p:
            run.closed_loop.trace.save(p)
    report = run.to_dict()
    if attribution is not None:  # its CPU seconds go to run.json
        report["attribution"] = attribution.to_dict(clock=False)
    if run.playback.time_plan is not None:
        with folder.writing("binding.png") as p:
            plot_binding(run.playback.time_plan, p)
    with folder.writing("paths.png") as p:
        write_paths_png(run.plan.plan, p, paths_title(run),
                        goal=run.scenario.goal, simulated=run.playback.trace.state)  # fmt: skip
    folder.write("report.json", json_text(report))
    folder.write("report.md", report_markdown(report, run.scenario.name))
    return {"plan": summary, "report": report}


@contextlib.contextmanager
def _step_bar(*, enabled: bool) -> Iterator[Callable[[str, int, int], None] | None]:
    """A progress bar (:func:`~sphere_rotors.io.progress.progress_bar`: plain lines when
    stderr is not a terminal) fed by ``progress(stage, done, total)`` callbacks (None when
    disabled)."""
    if not enabled:
        yield None
        return
    with progress_bar(desc="playback", unit="step", unit_scale=True, leave=False) as bar:

        def progress(stage: str, done: int, total: int) -> None:
            bar.set_description(stage)
            bar.total = total
            bar.update(done - bar.n)

        yield progress


def _versions() -> dict[str, str]:
    from importlib import metadata

    out = {}
    for pkg in ("sphere_rotors", "mujoco", "rerun-sdk", "numpy", "scipy", "mediapy"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "missing"
    return out


def play_scenario(
    scenario: Scenario,
    out: str | Path,
    options: PlayOptions | None = None,
    *,
    log: Callable[[str], None] = print,
) -> PlayOutputs:
    """Run the pipeline on ``scenario`` and write its output folder ``out``, all or nothing.

    Raises
    ------
    OutputError
        Before any work, when ``out`` cannot receive the run.
    """
    opts = options or PlayOptions()
    wall = time.perf_counter()
    with OutputFolder(out) as folder:
        with _step_bar(enabled=opts.progress) as progress:
            run = run_pipeline(scenario, time_scale=opts.time_scale, progress=progress, log=log)
        timings = dict(run.timings)
        attribution = None
        if opts.attribute and run.passed:
            log("attribute the run passed: there is no failure to attribute")
        elif opts.attribute:
            t0 = time.perf_counter()
            attribution = attribute(scenario, run, time_scale=opts.time_scale, log=log)
            timings["attribution"] = time.perf_counter() - t0
            log(f"attribute {attribution.line()} ({attribution.cpu_seconds:.1f} s CPU)")
        t0 = time.perf_counter()
        written = write_run_data(folder, run, attribution)
        timings["writing data"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        write_recording(
            folder.path("recording.rrd"), run.playback.trace, name=scenario.name,
            geometry=run.robot.geometry, scenario=scenario, plan_summary=written["plan"],
            goal=scenario.goal, report=written["report"],
            measures=None if run.checks.series is None else run.checks.series.measures(),
            animation_rate=opts.animation_rate, plot_rate=opts.plot_rate,
            connect_url=opts.connect_url,
            closed_loop=None if run.closed_loop is None else run.closed_loop.trace,
        )  # fmt: skip
        timings["recording"] = time.perf_counter() - t0

        video = None
        if opts.video:
            t0 = time.perf_counter()
            video = write_video(folder.path("video.mp4"), run.robot, run.playback.trace,
                                opts.video_options or VideoOptions(), progress=opts.progress,
                                goal=scenario.goal)  # fmt: skip
            timings["video"] = time.perf_counter() - t0
            timings["video: rendering"] = video.render_seconds
            log(f"video     {video.frames} frames {video.width}x{video.height} "
                f"@ {video.fps:g} fps ({video.timelapse:.2g}x speed) in "
                f"{video.total_seconds:.1f} s")  # fmt: skip
        timings["total"] = time.perf_counter() - wall
        folder.write("run.json", json_text({
            "scenario": scenario.name, "timings_seconds": timings,
            "plan_seconds": run.plan.plan_seconds,
            "playback_wall_seconds": run.playback.wall_seconds,
            **({} if attribution is None else {"attribution_cpu_seconds": attribution.cpu_seconds}),
            "python": platform.python_version(), "platform": platform.platform(),
            "versions": _versions(), "argv": sys.argv,
        }))  # fmt: skip
        files = folder.commit()
        for path in folder.leftovers:
            log(
                f"warning   could not remove {path} (an earlier run's files); the new run is complete"
            )
    return PlayOutputs(out=Path(out), files=files, timings=timings, run=run, video=video,
                       attribution=attribution)  # fmt: skip


# ----------------------------------------------------------------------------------------------
# Command line


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``play`` (and of ``scripts/run_scenario.py``)."""
    p.add_argument("scenario", help="scenario file or shipped scenario name (e.g. paper_k2.5)")
    p.add_argument("--out", type=path_arg, help="output folder (default out/<scenario name>)")
    v = p.add_argument_group("video")
    v.add_argument("--no-video", action="store_true", help="skip video.mp4")
    v.add_argument("--timelapse", type=bounded_arg(1e-2, 1e3), default=VideoOptions.timelapse,
                   help=f"simulated seconds per video second (default {VideoOptions.timelapse:g})")  # fmt: skip
    v.add_argument("--min-video-seconds", type=seconds_arg(600.0),
                   default=VideoOptions.min_seconds,
                   help="shortest video: a shorter motion is shown slower than --timelapse "
                        f"(default {VideoOptions.min_seconds:g}; 0: always --timelapse)")  # fmt: skip
    v.add_argument("--fps", type=bounded_arg(1.0, MAX_FPS), default=VideoOptions.fps,
                   help=f"video frame rate (default {VideoOptions.fps:g})")  # fmt: skip
    v.add_argument("--size", type=size_arg, default=(640, 480), help="video WxH (default 640x480)")
    scale = option_named(SimulationSettings, "time_scale").bounds
    p.add_argument("--time-scale", type=bounded_arg(*scale),
                   help="playback time scale (default: the smallest that fits the model's limits)")  # fmt: skip
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object (the verdict, its cause, the figures and the "
                        "files) on stdout; messages go to stderr")  # fmt: skip
    p.add_argument("--attribute", action="store_true",
                   help="a failed run: run it again without each of its faults, one at a time, "
                        "and say which removals make it pass (the record's attribution)")  # fmt: skip
    add_option_flags(p.add_argument_group("faults (override the scenario's [faults])"), Faults)
    add_option_flags(p.add_argument_group("feedback (override the scenario's [feedback]; used "
                                          "with [simulation] closed_loop = true)"),
                     FeedbackOptions)  # fmt: skip
    g = p.add_argument_group(
        "Rerun viewer (the recording is always saved to <out>/recording.rrd; headless by default)"
    )
    g.add_argument("--headless", action="store_true", help="no viewer (the default)")
    g.add_argument("--spawn", action="store_true",
                   help="open the native Rerun viewer first (on 127.0.0.1) and stream the recording into it")  # fmt: skip
    g.add_argument("--serve", action="store_true",
                   help="serve the web viewer on 127.0.0.1 only, until Ctrl-C (or --serve-seconds)")  # fmt: skip
    add_serve_arguments(g)
    g.add_argument("--connect", action="store_true",
                   help="also stream the recording to a running viewer (default local one)")  # fmt: skip
    g.add_argument("--url", help="--connect: the viewer's gRPC URL")
    g.add_argument("--save", type=path_arg, help="also copy the recording to this .rrd path")
    g.add_argument("--stdout", action="store_true",
                   help="also write the recording to standard output (pipe into `rerun -`)")  # fmt: skip


def with_flags(scenario: Scenario, args: argparse.Namespace) -> Scenario:
    """``scenario`` with the ``[faults]`` and ``[feedback]`` options given as flags."""
    changes = {}
    for section, cls in (("faults", Faults), ("feedback", FeedbackOptions)):
        given = option_values(args, cls)
        if given:
            try:
                changes[section] = replace(getattr(scenario, section), **given)
            except ParameterError as e:
                raise UsageError(f"[{section}] {e}") from None
    return replace(scenario, **changes) if changes else scenario


def _check_save_path(save: Path | None) -> None:
    if save is None:
        return
    if save.suffix != ".rrd":
        raise UsageError(f"--save must name an .rrd file, got {str(save)!r}")
    if save.is_dir():
        raise UsageError(f"--save {str(save)!r} is a folder, not an .rrd file")
    parent = save.parent
    if not parent.is_dir():
        raise UsageError(f"--save {str(save)!r}: the folder {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK):
        raise UsageError(f"--save {str(save)!r}: the folder {str(parent)!r} is not writable")


def play_summary(res: PlayOutputs) -> dict:
    """What ``play --json`` prints: the run's record (``report.json`` without the binding
    series: the verdict, its cause, the symptoms and the figures), the output folder and its
    files."""
    extra = {} if res.attribution is None else {"attribution": res.attribution.to_dict()}
    return {**res.run.to_dict(series_points=0), **extra, "out": str(res.out),
            "files": {name: str(path) for name, path in res.files.items()}}  # fmt: skip


def run(args: argparse.Namespace) -> int:
    """Run the ``play`` subcommand: exit 0 when the run passed its checks and gates, 1 when it
    failed them (its files are written either way); bad input raises (the CLI prints
    ``error: ...``, exit 2)."""
    scenario = load_scenario(args.scenario)  # ScenarioError -> exit 2, before anything is written
    scenario = with_flags(scenario, args)
    if args.attribute:  # before anything runs
        try:
            check_attributable(scenario)
        except AttributionError as e:
            raise UsageError(f"--attribute: {e}") from None
    out = args.out if args.out is not None else Path("out") / folder_name(scenario.name)
    if args.serve and args.spawn:
        raise UsageError("give either --serve or --spawn, not both")
    if args.json and args.stdout:
        raise UsageError("give either --json or --stdout, not both (both write to stdout)")
    _check_save_path(args.save)
    if not args.no_video:
        require("video", "video.mp4 (or play --no-video)")
    if (args.serve or args.spawn) and rerun_executable() is None:
        raise UsageError("--serve/--spawn need the Rerun viewer (the rerun-sdk wheel's `rerun`)")
    if args.serve:  # busy or equal ports are found before the run, not after it
        check_serve_ports(args.web_port, args.grpc_port)
    w, h = args.size
    video = VideoOptions(fps=args.fps, width=w, height=h, timelapse=args.timelapse,
                         min_seconds=args.min_video_seconds)  # fmt: skip
    # Human output goes to stderr when the recording or the JSON goes to stdout.
    stream = sys.stderr if args.stdout or args.json else sys.stdout

    def log(msg: str) -> None:
        print(msg, file=stream, flush=True)

    connect = (args.url or "") if (args.connect or args.url) else None
    # --spawn: the viewer starts before the run, so one that cannot start (no display) is
    # reported before any work (ViewerError -> exit 2); the recording streams into it.
    live = LiveViewer().start() if args.spawn else None
    if live is not None:
        log(f"viewer    native Rerun viewer listening on {live.url}")
        connect = live.url
    opts = PlayOptions(video=not args.no_video, video_options=video, progress=not args.no_progress,
                       time_scale=args.time_scale, connect_url=connect,
                       attribute=args.attribute)  # fmt: skip
    # SIGTERM arrives as KeyboardInterrupt (cli.main): staging and viewers are cleaned
    try:
        res = play_scenario(scenario, out, opts, log=log)
    except OutputError as e:
        raise UsageError(str(e)) from None
    rrd = res.files["recording.rrd"]
    t = res.timings
    parts = ", ".join(f"{k} {v:.1f} s" for k, v in t.items() if k != "total")
    log(f"wrote     {res.out}/ ({', '.join(res.files)}) in {t['total']:.1f} s: {parts}")
    verdict = res.run.verdict.value
    log(f"verdict   {verdict}" + (f": {res.run.cause}" if res.run.cause else ""))
    if args.save is not None:
        with atomic_path(args.save) as tmp:
            shutil.copyfile(rrd, tmp)
    if args.stdout:
        with open(rrd, "rb") as fh:
            shutil.copyfileobj(fh, sys.stdout.buffer)
        sys.stdout.buffer.flush()
    if live is not None:
        log(f"viewer    streamed to the native viewer (pid {live.proc.pid if live.proc else '-'}); "
            "it stays open")  # fmt: skip
    if args.json:
        print(json_text(play_summary(res), indent=None), flush=True)
    if args.serve:
        serve_recording(rrd, web_port=args.web_port, grpc_port=args.grpc_port,
                        seconds=args.serve_seconds, log=log)  # fmt: skip
    return 0 if res.run.passed else EXIT_FAILED
