"""``sphere-rotors play SCENARIO``: plan, play in MuJoCo, check, and write one output folder.

The folder (``--out``, default ``out/<scenario name>``) receives::

    plan.json        PlanResult.to_dict() (+ scenario, time scale); no wall-clock times
    plan.csv         the plan sampled on a uniform grid of plan time (also plan.npz)
    trace.npz        the MuJoCo trace (Trace.save); trace_closed_loop.npz for closed-loop scenarios
    report.json      the realisability checks (also report.md)
    recording.rrd    Rerun recording with its blueprint
    video.mp4        off-screen MuJoCo video (unless --no-video)
    run.json         wall-clock timings, versions and the command line (not reproducible)

Everything is written into a staging folder next to ``--out`` and moved in with ``os.replace`` at
the end, so a failed run leaves no half-written files. Same scenario → same data (run.json aside).
"""

from __future__ import annotations

import os

if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"

import argparse
import contextlib
import csv
import io
import json
import math
import platform
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import umask
from .cli import UsageError, register_command
from .orientation import orientation_matrix, quaternion_from_matrix
from .plan import Plan
from .scenario import Scenario, load_scenario
from .trace import Trace

#: Plan sampling step of plan.csv / plan.npz [s of plan time].
PLAN_SAMPLE_STEP = 0.01
#: Show a progress bar for playback when the run has more steps than this.
PLAYBACK_PROGRESS_STEPS = 20_000
OUTPUT_FILES = ("plan.json", "plan.csv", "plan.npz", "trace.npz", "trace_closed_loop.npz",
                "report.json", "report.md", "recording.rrd", "video.mp4", "run.json")  # fmt: skip


# ----------------------------------------------------------------------------------------------
# Pieces of a run


def trace_from_plan(plan: Plan, *, dt: float = 0.01, R: float | None = None) -> Trace:
    """A synthetic trace that follows the plan exactly (the reduced model's kinematics).

    Used in tests and as a reference: ``state = planned``, the shell pose from eqs. (1)-(3) at
    height R, rotor angles the integral of the plan's rotor speeds (trapezoidal).
    """
    R = plan.params.R if R is None else R
    n = max(math.ceil(plan.duration / dt - 1e-9), 0) + 1
    t = np.minimum(np.arange(n) * dt, plan.duration)
    s = plan.sample(t)
    rot = orientation_matrix(s.state[:, 0], s.state[:, 1], s.state[:, 2])
    quat = quaternion_from_matrix(rot)
    pos = np.column_stack([s.state[:, 3], s.state[:, 4], np.full(n, R)])
    q = s.rotor_speeds
    angle = np.zeros((n, 2))
    if n > 1:
        angle[1:] = np.cumsum(0.5 * (q[1:] + q[:-1]) * np.diff(t)[:, None], axis=0)
    parts = np.array([seg.part for seg in plan.segments], dtype=np.str_)
    iters = np.array([seg.iteration for seg in plan.segments], dtype=np.intp)
    return Trace(
        t=t, state=s.state.copy(), planned=s.state.copy(), quat=quat, pos=pos,
        rotor_angle=angle, rotor_speed=q.copy(), command=q.copy(),
        segment=s.segment.astype(np.intp), piece=s.piece.astype(np.intp),
        segment_part=parts, segment_iteration=iters,
    )  # fmt: skip


def plan_table(plan: Plan, step: float = PLAN_SAMPLE_STEP) -> dict[str, np.ndarray]:
    """The plan sampled every ``step`` seconds of plan time, as named columns."""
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
    for j, name in enumerate(("theta", "phi", "psi", "x", "y")):
        cols[name] = s.state[:, j]
    cols["u1"], cols["u2"] = s.inputs[:, 0], s.inputs[:, 1]
    cols["qdot1"], cols["qdot2"] = s.rotor_speeds[:, 0], s.rotor_speeds[:, 1]
    cols["segment"] = s.segment.astype(np.int64)
    cols["piece"] = s.piece.astype(np.int64)
    cols["part"] = np.array([parts[g] if parts else "none" for g in s.segment], dtype=np.str_)
    cols["kind"] = np.array(kinds, dtype=np.str_)
    return cols


def _csv_text(cols: dict[str, np.ndarray]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    names = list(cols)
    w.writerow(names)
    for i in range(len(cols["t"])):
        w.writerow([repr(float(cols[k][i])) if cols[k].dtype.kind == "f" else str(cols[k][i])
                    for k in names])  # fmt: skip
    return buf.getvalue()


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    if hasattr(o, "value"):  # enums
        return o.value
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _json_text(obj: Any) -> str:
    return json.dumps(obj, indent=2, default=_json_default, allow_nan=True) + "\n"


@contextlib.contextmanager
def _phase(timings: dict[str, float], name: str) -> Iterator[None]:
    t0 = time.perf_counter()
    try:
        yield
    finally:
        timings[name] = timings.get(name, 0.0) + time.perf_counter() - t0


@contextlib.contextmanager
def _step_bar(*, enabled: bool, desc: str) -> Iterator[Callable[[int, int], None] | None]:
    """A tqdm bar fed by ``progress(done, total)`` callbacks (None when disabled)."""
    if not enabled:
        yield None
        return
    from tqdm import tqdm

    with tqdm(desc=desc, unit="step", unit_scale=True, leave=False, disable=None) as bar:

        def progress(done: int, total: int) -> None:
            bar.total = total
            bar.update(done - bar.n)

        yield progress


def _with_progress(fn: Callable[[], Any], *, enabled: bool, desc: str) -> Any:
    """Run ``fn`` in a worker thread (MuJoCo's rollout releases the GIL) under an elapsed-time
    progress bar; the result or the exception of ``fn`` is passed on."""
    if not enabled:
        return fn()
    from tqdm import tqdm

    box: dict[str, Any] = {}

    def work() -> None:
        try:
            box["value"] = fn()
        except BaseException as e:  # re-raised in the caller's thread
            box["error"] = e

    th = threading.Thread(target=work, name=desc, daemon=True)
    th.start()
    with tqdm(desc=desc, bar_format="{desc}: {elapsed} elapsed", leave=False,
              disable=None) as bar:  # fmt: skip
        while th.is_alive():
            th.join(0.2)
            bar.refresh()
    if "error" in box:
        raise box["error"]
    return box["value"]


def realisability_series(playback: Any, model: Any, params: Any = None) -> dict:
    """The per-sample realisability measures of :func:`sphere_rotors.checks.realisability_series`
    as ``{name: (t, values)}`` for the recording: error to plan (largest coordinate), slip speed,
    momentum drift and the realisability residual."""
    from .checks import realisability_series as series_of

    tr = playback.trace
    t = np.asarray(tr.t)
    from .planner import wrapped_difference

    if len(tr) < 2:
        err = np.abs(wrapped_difference(tr.state, tr.planned)).max(axis=1)
        return {"error_to_plan": (t, err)}
    s = series_of(playback, model, params=params)
    out = {
        "error_to_plan": (s.t, s.error_to_plan.max(axis=1)),
        "slip_speed": (s.t, s.slip_speed),
        "realisability_residual": (s.residual_t, s.residual),
    }
    if s.momentum_scale > 0:
        out["momentum_drift"] = (s.momentum_t, s.momentum_drift)
    return out


def _report_markdown(report: dict, name: str) -> str:
    lines = [f"# Realisability report: {name}", ""]
    names = ("ϑ", "ϕ", "ψ", "x", "y")
    for k, v in report.items():
        if isinstance(v, dict):
            lines.append(f"- **{k}**:")
            lines += [f"  - {kk}: {vv}" for kk, vv in v.items()]
        elif isinstance(v, list) and len(v) == 5 and all(isinstance(x, float) for x in v):
            lines.append(
                f"- **{k}**: " + ", ".join(f"{n} {x:.3e}" for n, x in zip(names, v, strict=True))
            )
        elif isinstance(v, list):
            lines.append(f"- **{k}**: " + ("; ".join(map(str, v)) if v else "none"))
        elif isinstance(v, float):
            lines.append(f"- **{k}**: {v:.4g}")
        else:
            lines.append(f"- **{k}**: {v}")
    return "\n".join(lines) + "\n"


def _checks(scenario: Scenario, playback: Any, model: Any) -> tuple[dict, dict]:
    """The checks' report (dict, with the playback's status) and the measures' time series."""
    from .checks import check_run

    sim = scenario.simulation
    rep = check_run(playback, model, tolerance=sim.tolerance,
                    fidelity_tolerance=sim.fidelity_tolerance).to_dict()  # fmt: skip
    rep = {"scenario": scenario.name, **rep, "playback": {
        "status": playback.status.value, "message": playback.message,
        "time_scale": playback.time_scale, "steps": len(playback.trace) - 1, "dt": playback.dt,
        "actuator": playback.actuator, "rest_height": playback.rest_height}}  # fmt: skip
    from .mjcf import params_from_model

    mp = params_from_model(model)
    rep["model"] = {
        "R": mp.R, "M": mp.M, "Jzz": mp.Jzz, "Jxx": mp.Jxx, "Jr": mp.Jr, "k": mp.k, "c": mp.c,
        "physically_possible": mp.physically_possible, "note": mp.note,
        "planner_k": scenario.planner_params().k,
    }  # fmt: skip
    return rep, realisability_series(playback, model)


# ----------------------------------------------------------------------------------------------
# The run


@dataclass(frozen=True)
class RunOptions:
    """Options of :func:`run_scenario`.

    Attributes
    ----------
    video : bool
        Render video.mp4.
    video_options : VideoOptions, optional
        Frame rate, size, time-lapse factor (default :class:`~sphere_rotors.video.VideoOptions`).
    progress : bool
        tqdm progress bars (rendering; playback when it is long).
    time_scale : float, optional
        Playback time scale (None: :func:`~sphere_rotors.playback.choose_time_scale`).
    animation_rate, plot_rate : float
        Rates of the Rerun 3-D animation and time series [Hz]; paths are always complete.
    """

    video: bool = True
    video_options: Any = None
    progress: bool = True
    time_scale: float | None = None
    animation_rate: float = 30.0
    plot_rate: float | None = 100.0
    connect_url: str | None = None


@dataclass(frozen=True)
class RunOutputs:
    """What :func:`run_scenario` produced."""

    out: Path
    files: dict[str, Path]
    timings: dict[str, float]
    plan_result: Any = field(repr=False)
    playback: Any = field(repr=False)
    report: dict = field(repr=False)
    video: Any = None


def run_scenario(
    scenario: Scenario,
    out: str | Path,
    options: RunOptions | None = None,
    *,
    log: Callable[[str], None] = print,
) -> RunOutputs:
    """Plan ``scenario``, play it in MuJoCo, check it and write the output folder ``out``.

    Files are staged in a temporary folder next to ``out`` and moved in at the end (os.replace):
    on any error nothing is left behind.
    """
    from .planner import plan_motion
    from .playback import play_plan
    from .recording import RobotGeometry, write_recording

    opts = options or RunOptions()
    out = Path(out)
    timings: dict[str, float] = {}
    wall = time.perf_counter()

    with _phase(timings, "planning"):
        model = scenario.mujoco_model()
        params = scenario.planner_params()
        result = plan_motion(scenario.start, scenario.goal, params, scenario.planner)
    log(f"plan      {result.status.value}: {result.message}; {result.duration:.2f} s of motion, "
        f"{len(result.plan.segments)} segments")  # fmt: skip

    sim = scenario.simulation
    time_scale = opts.time_scale if opts.time_scale is not None else sim.time_scale
    with _phase(timings, "playback"):
        show = (
            opts.progress
            and _expected_steps(result.plan, model, time_scale) > PLAYBACK_PROGRESS_STEPS
        )
        with _step_bar(enabled=show, desc="playback") as progress:
            playback = play_plan(result.plan, model, time_scale=time_scale, progress=progress)
    trace = playback.trace
    log(f"playback  {playback.status.value}: {playback.message}; {len(trace)} samples, "
        f"time scale {playback.time_scale:g}")  # fmt: skip

    with _phase(timings, "checks"):
        report, measures = _checks(scenario, playback, model)
    log(f"checks    {'passed' if report['passed'] else 'failed'}: final error to plan "
        f"{max(report['final_error']):.2e}, slip {report['slip_max']:.2e} m/s, momentum drift "
        f"{report['momentum_drift']:.2e}")  # fmt: skip

    closed = None
    if sim.closed_loop:
        from .closed_loop import steer_closed_loop

        with _phase(timings, "closed loop"):
            closed = _with_progress(
                lambda: steer_closed_loop(scenario.start, scenario.goal, model, params,
                                          scenario.planner, time_scale=playback.time_scale),
                enabled=opts.progress, desc="closed loop",
            )  # fmt: skip
        report["closed_loop"] = {
            "status": closed.status, "message": closed.message, "iterations": closed.iterations,
            "final_state": [float(v) for v in closed.final_state],
            "goal_error": [float(v) for v in closed.errors],
            "passed": bool(closed.converged and max(closed.errors) <= sim.tolerance),
        }  # fmt: skip
        log(f"closed    {closed.status}: {closed.message}")
    report_md = _report_markdown(report, scenario.name)

    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    files: dict[str, Path] = {}
    video_info = None
    try:
        with _phase(timings, "writing data"):
            plan_json = result.to_dict()
            plan_json.pop("plan_seconds", None)  # wall clock: in run.json
            plan_json.update(scenario=scenario.name, time_scale=playback.time_scale,
                             playback_status=playback.status.value)  # fmt: skip
            (stage / "plan.json").write_text(_json_text(plan_json), encoding="utf-8")
            table = plan_table(result.plan)
            (stage / "plan.csv").write_text(_csv_text(table), encoding="utf-8")
            with open(stage / "plan.npz", "wb") as fh:
                np.savez_compressed(fh, **table)
            trace.save(stage / "trace.npz")
            if closed is not None:
                closed.trace.save(stage / "trace_closed_loop.npz")
            (stage / "report.json").write_text(_json_text(report), encoding="utf-8")
            (stage / "report.md").write_text(report_md, encoding="utf-8")

        with _phase(timings, "recording"):
            write_recording(
                stage / "recording.rrd", trace, name=scenario.name, R=params.R,
                geometry=RobotGeometry.from_model(model), scenario=scenario,
                plan_summary=plan_json, goal=scenario.goal, report=report, measures=measures,
                animation_rate=opts.animation_rate, plot_rate=opts.plot_rate,
                connect_url=opts.connect_url,
                closed_loop=None if closed is None else closed.trace,
            )  # fmt: skip

        if opts.video:
            from .video import VideoOptions, write_video

            with _phase(timings, "video"):
                video_info = write_video(stage / "video.mp4", model, trace,
                                         opts.video_options or VideoOptions(),
                                         progress=opts.progress)  # fmt: skip
            timings["video: rendering"] = video_info.render_seconds
            log(f"video     {video_info.frames} frames {video_info.width}x{video_info.height} "
                f"@ {video_info.fps:g} fps in {video_info.total_seconds:.1f} s")  # fmt: skip

        timings["total"] = time.perf_counter() - wall
        run_info = {
            "scenario": scenario.name, "timings_seconds": timings,
            "plan_seconds": result.plan_seconds, "playback_wall_seconds": playback.wall_seconds,
            "python": platform.python_version(), "platform": platform.platform(),
            "versions": _versions(), "argv": sys.argv,
        }  # fmt: skip
        (stage / "run.json").write_text(_json_text(run_info), encoding="utf-8")

        out.mkdir(parents=True, exist_ok=True)
        mode = 0o666 & ~umask()
        for name in OUTPUT_FILES:
            src = stage / name
            if src.exists():
                os.chmod(src, mode)  # temporary files are created 0600
                os.replace(src, out / name)
                files[name] = out / name
        if not opts.video and (out / "video.mp4").exists():
            (out / "video.mp4").unlink()  # a stale video of an earlier run would mislead
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return RunOutputs(out=out, files=files, timings=timings, plan_result=result,
                      playback=playback, report=report, video=video_info)  # fmt: skip


def _expected_steps(plan: Plan, model: Any, time_scale: float | None) -> float:
    scale = time_scale or 5.0
    return plan.duration * scale / float(model.opt.timestep)


def _versions() -> dict[str, str]:
    from importlib import metadata

    out = {}
    for pkg in ("mujoco", "rerun-sdk", "numpy", "mediapy", "imageio-ffmpeg"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "missing"
    return out


# ----------------------------------------------------------------------------------------------
# Viewers


def rerun_executable() -> list[str] | None:
    """Command that runs the Rerun viewer CLI (the wheel's ``rerun`` next to this Python)."""
    cand = Path(sys.executable).with_name("rerun")
    if cand.is_file() and os.access(cand, os.X_OK):
        return [str(cand)]
    found = shutil.which("rerun")
    if found:
        return [found]
    try:
        import rerun_cli  # noqa: F401
    except ImportError:
        return None
    return [sys.executable, "-m", "rerun_cli"]


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free on ``host`` right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def _port_open(host: str, port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.settimeout(0.2)
        return s.connect_ex((host, port)) == 0


class WebViewer:
    """``rerun --serve-web FILE --bind 127.0.0.1`` as a child process, terminated on exit.

    The Python ``serve_grpc`` / ``serve_web_viewer`` functions listen on 0.0.0.0 and take no bind
    address, so the CLI is used instead.
    """

    def __init__(self, path: Path, *, web_port: int | None = None, grpc_port: int | None = None,
                 bind: str = "127.0.0.1") -> None:  # fmt: skip
        exe = rerun_executable()
        if exe is None:
            raise UsageError("--serve needs the Rerun viewer (the rerun-sdk wheel's `rerun`)")
        self.bind = bind
        self.web_port = web_port or free_port(bind)
        self.grpc_port = grpc_port or free_port(bind)
        self.cmd = [*exe, "--serve-web", str(path), "--bind", bind,
                    "--web-viewer-port", str(self.web_port), "--port", str(self.grpc_port)]  # fmt: skip
        self.proc: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        return f"http://{self.bind}:{self.web_port}"

    def start(self, timeout: float = 30.0) -> WebViewer:
        self.proc = subprocess.Popen(
            self.cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL, start_new_session=True,
        )  # fmt: skip
        deadline = time.monotonic() + timeout
        while not _port_open(self.bind, self.web_port):
            if self.proc.poll() is not None:
                raise RuntimeError(f"the Rerun web viewer exited with code {self.proc.returncode}")
            if time.monotonic() > deadline:
                self.stop()
                raise RuntimeError(
                    f"the Rerun web viewer did not listen on {self.url} in {timeout} s"
                )
            time.sleep(0.1)
        return self

    def stop(self) -> None:
        p, self.proc = self.proc, None
        if p is None or p.poll() is not None:
            return
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGTERM)  # its own session: the viewer and any children
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=5)

    def __enter__(self) -> WebViewer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def spawn_viewer(path: Path) -> None:
    """Open the native Rerun viewer on ``path`` (detached: it stays open after the script)."""
    exe = rerun_executable()
    if exe is None:
        raise UsageError("--spawn needs the Rerun viewer (the rerun-sdk wheel's `rerun`)")
    subprocess.Popen([*exe, str(path)], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                     stderr=subprocess.DEVNULL, start_new_session=True)  # fmt: skip


# ----------------------------------------------------------------------------------------------
# Command line


def _size_arg(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected WIDTHxHEIGHT such as 640x480, got {text!r}"
        ) from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096) or w % 2 or h % 2:
        raise argparse.ArgumentTypeError(
            f"size: even numbers of pixels in [16, 4096], got {text!r}"
        )
    return w, h


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Arguments of ``play`` (and of ``scripts/run_scenario.py``)."""
    import rerun as rr

    p.add_argument("scenario", help="scenario file or shipped scenario name (e.g. paper_k2.5)")
    p.add_argument("--out", type=Path, help="output folder (default out/<scenario name>)")
    v = p.add_argument_group("video")
    v.add_argument("--no-video", action="store_true", help="skip video.mp4")
    v.add_argument("--timelapse", type=_positive, default=4.0,
                   help="simulated seconds per video second (default 4)")  # fmt: skip
    v.add_argument("--fps", type=_positive, default=30.0, help="video frame rate (default 30)")
    v.add_argument("--size", type=_size_arg, default=(640, 480), help="video WxH (default 640x480)")
    p.add_argument("--time-scale", type=_positive,
                   help="playback time scale (default: the smallest that fits the model's limits)")  # fmt: skip
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    g = p.add_argument_group(
        "Rerun viewer (the recording is always saved to <out>/recording.rrd; headless by default)"
    )
    g.add_argument("--spawn", action="store_true", help="open the native Rerun viewer on it")
    g.add_argument("--web-port", type=int, help="--serve: web viewer port (default: a free one)")
    g.add_argument("--grpc-port", type=int, help="--serve: gRPC port (default: a free one)")
    g.add_argument("--serve-seconds", type=_positive,
                   help="--serve: stop serving after this long (default: until Ctrl-C)")  # fmt: skip
    rr.script_add_args(g)
    for action in g._group_actions:  # clarify the standard arguments in this context
        if action.dest == "serve":
            action.help = (
                "serve the web viewer on 127.0.0.1 only, until Ctrl-C (or --serve-seconds)"
            )
        elif action.dest == "save":
            action.help = "also copy the recording to this .rrd path"
        elif action.dest == "headless":
            action.help = "no viewer (the default)"
        elif action.dest == "stdout":
            action.help = "also write the recording to standard output (pipe into `rerun -`)"


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """While serving, SIGTERM stops the script like Ctrl-C, so the viewer is shut down too."""

    def handler(signum, frame):
        raise KeyboardInterrupt

    try:
        old = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def run(args: argparse.Namespace) -> int:
    """Run the ``play`` subcommand; bad input raises (the CLI prints ``error: ...``, exit 2)."""
    from .video import VideoOptions

    scenario = load_scenario(args.scenario)  # ScenarioError -> exit 2, before anything is written
    out = args.out if args.out is not None else Path("out") / scenario.name
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {str(out)!r} exists and is not a folder")
    for name in ("web_port", "grpc_port"):
        port = getattr(args, name)
        if port is not None and not 1 <= port <= 65535:
            raise UsageError(f"--{name.replace('_', '-')} must be a port in 1..65535, got {port}")
    if args.serve and args.spawn:
        raise UsageError("give either --serve or --spawn, not both")
    if args.save is not None and not str(args.save).endswith(".rrd"):
        raise UsageError(f"--save must name an .rrd file, got {args.save!r}")
    if (args.serve or args.spawn) and rerun_executable() is None:
        raise UsageError("--serve/--spawn need the Rerun viewer (the rerun-sdk wheel's `rerun`)")
    w, h = args.size
    video = VideoOptions(fps=args.fps, width=w, height=h, timelapse=args.timelapse)
    # Human output goes to stderr when the recording itself goes to stdout.
    stream = sys.stderr if args.stdout else sys.stdout

    def log(msg: str) -> None:
        print(msg, file=stream, flush=True)

    connect = (args.url or "") if (args.connect or args.url) else None
    opts = RunOptions(video=not args.no_video, video_options=video, progress=not args.no_progress,
                      time_scale=args.time_scale, connect_url=connect)  # fmt: skip
    res = run_scenario(scenario, out, opts, log=log)
    rrd = res.files["recording.rrd"]
    t = res.timings
    parts = ", ".join(f"{k} {v:.1f} s" for k, v in t.items() if k != "total")
    log(f"wrote     {res.out}/ ({', '.join(res.files)}) in {t['total']:.1f} s: {parts}")
    if args.save is not None:
        Path(args.save).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(rrd, args.save)
    if args.stdout:
        with open(rrd, "rb") as fh:
            shutil.copyfileobj(fh, sys.stdout.buffer)
        sys.stdout.buffer.flush()
    if args.spawn:
        spawn_viewer(rrd)
    if args.serve:
        with (
            _sigterm_as_interrupt(),
            WebViewer(rrd, web_port=args.web_port, grpc_port=args.grpc_port) as viewer,
        ):
            log(f"serving   {viewer.url} (bound to {viewer.bind} only); Ctrl-C to stop")
            try:
                deadline = (
                    None if args.serve_seconds is None else time.monotonic() + args.serve_seconds
                )
                while deadline is None or time.monotonic() < deadline:
                    if viewer.proc is None or viewer.proc.poll() is not None:
                        log("the web viewer exited")
                        break
                    time.sleep(0.2)
            except KeyboardInterrupt:
                log("stopping the web viewer")
        log("web viewer stopped")
    return 0


register_command("play", "plan, play in MuJoCo, check, and write data, recording and video",
                 add_arguments, run)  # fmt: skip
