"""Off-screen MP4 of a MuJoCo run: a camera following the shell and the contact trail on the floor.

Frames are rendered from the trace's states (shell free-joint pose and rotor angles set in
``qpos``, then forward kinematics), so a video never re-simulates. The trail is drawn as user
geoms (GL lines via ``mjv_connector``) coloured by manoeuvre piece as in Fig. 6; the geoms are
written into the scene once and shown by raising ``scene.ngeom`` frame by frame, which keeps
the per-frame cost at that of a bare ``mujoco.Renderer`` loop.

Headless rendering needs ``MUJOCO_GL=egl`` (or ``osmesa``) before :mod:`mujoco` is first
imported; the command line chooses it where the user has not (see :func:`sphere_rotors.cli.main`).
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..extras import require
from ..io.atomic import atomic_path
from ..io.progress import progress_bar
from ..simulation.robot import SimRobot
from ..simulation.trace import Trace
from .overlay import GOAL_RGBA, draw_legend, draw_overlay, legend_entries, overlay_lines
from .views import PART_COLOURS, piece_kinds

#: Largest number of trail segments (the simulated path is resampled by arc length to at most
#: this many); the planned path gets half as many. Each is one GL line: software rendering pays
#: per geom, so the counts are what keeps a frame within 1.2x of a bare one.
MAX_TRAIL = 600
#: Line widths [px] of the simulated trail and of the planned path.
TRAIL_WIDTH_PX = 3.0
PLAN_WIDTH_PX = 1.5
#: The goal marker (:data:`~sphere_rotors.app.overlay.GOAL_RGBA`): a flat disc on the floor
#: and a pole above it.
GOAL_DISC_RADIUS = 0.25  # [R]
GOAL_POLE_HEIGHT = 1.5  # [R]
N_GOAL_GEOMS = 2


@dataclass(frozen=True)
class VideoOptions:
    """How the video looks.

    Attributes
    ----------
    fps : float
        Frames per second of the video (20: with ``timelapse`` 6, the paper's example is 441
        frames, a 22 s video; rendering is most of ``make demo``).
    width, height : int
        Frame size [px].
    timelapse : float
        Simulated seconds per video second (1: real time), for motions long enough to give
        ``min_seconds`` of video at it (:func:`effective_timelapse`).
    min_seconds : float
        Shortest video [s]: a shorter motion is shown slower than ``timelapse`` so that it
        lasts this long (a 5 s motion at time-lapse 6 would be a 17-frame, 0.85 s clip). 0 keeps
        ``timelapse`` always. The overlay says the speed of every video.
    shadows, reflections : bool
        MuJoCo's shadow and reflection passes (off: about 8× faster software rendering).
    trail, planned_path : bool
        Draw the simulated contact trail up to the current time / the whole planned path (faint).
    distance : float, optional
        Camera distance from the shell centre [m] (default 6 R).
    azimuth, elevation : float
        Camera angles [deg].
    crf : int
        H.264 constant rate factor (lower is better quality).
    preset : str
        x264 speed preset: ``veryfast`` encodes with about 40 % of the CPU time of ffmpeg's
        default ``medium`` (the encoder runs beside the renderers) at a similar file size.
    multisamples : int, optional
        Anti-aliasing samples of the offscreen buffer (None: the model's ``offsamples``, 4 in
        the shipped scene). 0 renders about twice as fast in software, with jagged edges.
    overlay : bool
        Draw the simulated time, the manoeuvre part and the steering iteration into every frame
        (:func:`overlay_lines`).
    workers : int
        Rendering processes (each with its own EGL context, frames interleaved, one encoder);
        1 renders in this process. The frames are the same either way. 0: one per CPU, at most 2.
    """

    fps: float = 20.0
    width: int = 640
    height: int = 480
    timelapse: float = 6.0
    min_seconds: float = 5.0
    shadows: bool = False
    reflections: bool = False
    trail: bool = True
    planned_path: bool = True
    distance: float | None = None
    azimuth: float = 120.0
    elevation: float = -30.0
    crf: int = 23
    preset: str = "veryfast"
    multisamples: int | None = None
    overlay: bool = True
    workers: int = 0

    def __post_init__(self) -> None:
        for name, hi in (("fps", 240.0), ("timelapse", 1e3)):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and 0 < v <= hi):
                raise ValueError(f"{name} must be a positive number up to {hi:g}, got {v!r}")
        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, int) or not 16 <= v <= 4096 or v % 2:
                raise ValueError(
                    f"{name} must be an even number of pixels in [16, 4096], got {v!r}"
                )
        if not (math.isfinite(self.min_seconds) and 0 <= self.min_seconds <= 600):
            raise ValueError(f"min_seconds must be in [0, 600], got {self.min_seconds!r}")
        if not isinstance(self.workers, int) or self.workers < 0:
            raise ValueError(f"workers must be a whole number >= 0, got {self.workers!r}")
        if self.distance is not None and not self.distance > 0:
            raise ValueError(f"distance must be positive, got {self.distance!r}")


@dataclass(frozen=True)
class VideoInfo:
    """What :func:`write_video` wrote and how long it took."""

    path: Path
    frames: int
    fps: float
    timelapse: float
    width: int
    height: int
    render_seconds: float
    total_seconds: float


def frame_indices(t: NDArray[np.float64], *, fps: float, timelapse: float) -> NDArray[np.intp]:
    """Trace sample shown in every video frame: frame k shows sim time t0 + k·timelapse/fps
    (the nearest sample at or after it), from the first to the last sample."""
    t = np.asarray(t, dtype=float)
    if t.shape[0] == 0:
        return np.zeros(0, dtype=np.intp)
    n = math.floor((t[-1] - t[0]) * fps / timelapse + 1e-9) + 1
    want = t[0] + np.arange(n) * (timelapse / fps)
    return np.searchsorted(t, want - 1e-12, side="left").clip(0, t.shape[0] - 1)


def frame_count(duration: float, *, fps: float, timelapse: float) -> int:
    """Number of frames of a run of ``duration`` seconds."""
    return math.floor(duration * fps / timelapse + 1e-9) + 1


def video_frame_indices(trace: Trace, options: VideoOptions) -> NDArray[np.intp]:
    """:func:`frame_indices` of ``trace`` at its :func:`effective_timelapse`."""
    t = np.asarray(trace.t, dtype=float)
    duration = float(t[-1] - t[0]) if t.size else 0.0
    lapse = effective_timelapse(duration, options)
    return frame_indices(t, fps=options.fps, timelapse=lapse)


def effective_timelapse(duration: float, options: VideoOptions) -> float:
    """The time-lapse a video of a ``duration`` s motion is rendered at: ``options.timelapse``,
    or slower where that would give less than ``options.min_seconds`` of video."""
    if options.min_seconds <= 0 or duration <= 0:
        return options.timelapse
    return min(options.timelapse, duration / options.min_seconds)


class TraceRenderer:
    """Renders frames of a trace: ``with TraceRenderer(robot, trace, opts) as r: r.frame(i)``."""

    def __init__(
        self,
        robot: SimRobot,
        trace: Trace,
        options: VideoOptions | None = None,
        goal: ArrayLike | None = None,
    ) -> None:
        self.options = opts = options or VideoOptions()
        # A copy: the frame buffer settings below must not change the robot's model.
        model = copy.copy(robot.model)
        self.model, self.trace = model, trace
        vis = model.vis.global_
        vis.offwidth, vis.offheight = max(vis.offwidth, opts.width), max(vis.offheight, opts.height)
        if opts.multisamples is not None:  # read when the rendering context is made
            model.vis.quality.offsamples = int(opts.multisamples)
        self.data = mujoco.MjData(model)
        mujoco.mj_forward(model, self.data)
        self._free = robot.free_qpos
        self._rotors = robot.rotor_qpos
        self.R = robot.R
        # The goal's (x, y): the scenario's, or where the plan ends.
        end = np.asarray(trace.planned)[-1] if len(trace) else np.zeros(5)
        self.goal = np.asarray(goal if goal is not None else end, dtype=float)[3:5]
        n_trail = min(len(trace), MAX_TRAIL) if opts.trail else 0
        n_plan = min(len(trace), MAX_TRAIL // 2) if opts.planned_path else 0
        self.renderer = mujoco.Renderer(
            model,
            height=opts.height,
            width=opts.width,
            max_geom=2 * model.ngeom + n_trail + n_plan + N_GOAL_GEOMS + 64,
        )
        flags = self.renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = opts.shadows
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = opts.reflections
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.distance = opts.distance if opts.distance is not None else 6.0 * self.R
        self.camera.azimuth, self.camera.elevation = opts.azimuth, opts.elevation
        self._prepare_trail(n_trail, n_plan)
        self.legend = legend_entries(trace)
        self._base = -1  # scene.ngeom of the model's own geoms; -1: user geoms not written yet

    # -- trail ------------------------------------------------------------------------------

    def _prepare_trail(self, n_trail: int, n_plan: int) -> None:
        tr, R = self.trace, self.R
        kinds = piece_kinds(tr)
        z = 0.012 * R  # above the floor (lines z-fight with it lower down)

        def polyline(xy: NDArray[np.float64], n: int) -> NDArray[np.intp]:
            if n == 0 or xy.shape[0] < 2:
                return np.zeros(0, dtype=np.intp)
            # Resample by arc length, keeping the piece boundaries (colour changes).
            s = np.r_[0.0, np.cumsum(np.hypot(*np.diff(xy, axis=0).T))]
            grid = np.linspace(0.0, s[-1], n)
            idx = np.searchsorted(s, grid).clip(0, xy.shape[0] - 1)
            change = np.flatnonzero(kinds[1:] != kinds[:-1]) + 1
            return np.unique(np.r_[idx, change, 0, xy.shape[0] - 1])

        sim_xy = np.asarray(tr.state)[:, 3:5]
        plan_xy = np.asarray(tr.planned)[:, 3:5]
        self._trail_idx = polyline(sim_xy, n_trail)
        self._plan_idx = polyline(plan_xy, n_plan)
        self._trail_pts = np.column_stack(
            [sim_xy[self._trail_idx], np.full(len(self._trail_idx), z)]
        )
        self._plan_pts = np.column_stack(
            [plan_xy[self._plan_idx], np.full(len(self._plan_idx), z * 0.5)]
        )
        colour = {k: np.array([*v, 255], dtype=float) / 255.0 for k, v in PART_COLOURS.items()}
        self._trail_rgba = [colour.get(str(kinds[i]), np.ones(4)) for i in self._trail_idx[:-1]]
        self._plan_rgba = [  # opaque (transparent geoms cost a sorted second pass), lighter
            np.r_[0.55 + 0.45 * colour.get(str(kinds[i]), np.ones(4))[:3], 1.0]
            for i in self._plan_idx[:-1]
        ]
        self._kind_rgba = [colour.get(str(k), np.ones(4)) for k in kinds]
        self._trail_width = TRAIL_WIDTH_PX
        self._plan_width = PLAN_WIDTH_PX

    def _connector(self, slot: int, p0, p1, width: float, rgba) -> None:
        g = self.renderer.scene.geoms[slot]
        mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3),
                            np.zeros(9), np.asarray(rgba, dtype=np.float32))  # fmt: skip
        mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_LINE, width, p0, p1)

    def _goal_geoms(self, slot: int) -> int:
        """The goal marker in ``slot`` and the next: a disc on the floor and a pole on it."""
        scene, R = self.renderer.scene, self.R
        x, y = self.goal
        rgba = np.asarray(GOAL_RGBA, dtype=np.float32)
        h = 0.5 * GOAL_POLE_HEIGHT * R
        for g, size, z in (
            (scene.geoms[slot], [GOAL_DISC_RADIUS * R, 0.004 * R, 0.0], 0.004 * R),
            (scene.geoms[slot + 1], [0.02 * R, h, 0.0], h),
        ):  # fmt: skip
            mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_CYLINDER, np.asarray(size, float),
                                np.array([x, y, z]), np.eye(3).ravel(), rgba)  # fmt: skip
        return slot + N_GOAL_GEOMS

    def _write_static_geoms(self, base: int) -> None:
        """Slots: ``base`` the growing tip of the trail, then the planned path, the goal marker,
        then the trail."""
        z = np.zeros(3)
        self._connector(base, z, z, 1e-6, (0.0, 0.0, 0.0, 0.0))  # invisible until the trail starts
        slot = base + 1
        for j in range(len(self._plan_idx) - 1):
            self._connector(slot, self._plan_pts[j], self._plan_pts[j + 1], self._plan_width,
                            self._plan_rgba[j])  # fmt: skip
            slot += 1
        slot = self._goal_geoms(slot)
        for j in range(len(self._trail_idx) - 1):
            self._connector(slot, self._trail_pts[j], self._trail_pts[j + 1], self._trail_width,
                            self._trail_rgba[j])  # fmt: skip
            slot += 1
        self._base = base

    # -- frames -----------------------------------------------------------------------------

    def set_state(self, i: int) -> None:
        """Pose the model as in trace sample ``i`` (free joint and all rotor joints)."""
        tr, d = self.trace, self.data
        a = self._free
        d.qpos[a : a + 3] = tr.pos[i]
        d.qpos[a + 3 : a + 7] = tr.quat[i]
        for j, adrs in enumerate(self._rotors):
            for adr in adrs:
                d.qpos[adr] = tr.rotor_angle[i, j]
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_camlight(self.model, d)

    def frame(self, i: int) -> NDArray[np.uint8]:
        """Render trace sample ``i`` as an (H, W, 3) uint8 image."""
        self.set_state(i)
        self.camera.lookat[:] = self.trace.pos[i]
        scene = self.renderer.scene
        # The camera first: mjv_updateScene places an infinite plane (the floor) from the
        # scene's camera *before* it updates that camera, so without this a frame would depend
        # on the previous one (a 1-level shift in a few pixels; parallel and serial renders
        # would differ).
        mujoco.mjv_updateCamera(self.model, self.data, self.camera, scene)
        self.renderer.update_scene(self.data, camera=self.camera)
        base = scene.ngeom
        if base != self._base:
            self._write_static_geoms(base)
        ngeom = base + 1 + max(len(self._plan_idx) - 1, 0) + N_GOAL_GEOMS
        if len(self._trail_idx):
            done = int(np.searchsorted(self._trail_idx, i, side="right")) - 1  # last point <= i
            ngeom += max(done, 0)
            # The tip: from the last trail point to the current contact point.
            p = np.array([*self.trace.state[i, 3:5], self._trail_pts[0, 2]])
            self._connector(base, self._trail_pts[max(done, 0)], p, self._trail_width,
                            self._kind_rgba[i])  # fmt: skip
        scene.ngeom = ngeom
        return self.renderer.render()

    def close(self) -> None:
        self.renderer.close()

    def __enter__(self) -> TraceRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# -- frames, in this process or in worker processes --------------------------------------------


def render_workers(opts: VideoOptions, n_frames: int) -> int:
    """Rendering processes for ``n_frames`` frames: ``opts.workers`` (0: one per CPU, at most
    2), and 1 for clips under 120 frames (a worker costs a process start and an EGL context)."""
    import os

    if opts.workers:
        w = opts.workers
    else:
        cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
        w = min(2, cpus or 1)
    # A worker costs a process start and an EGL context (~1-2 s): not for short clips.
    return max(1, min(w, n_frames // 60))  # 1 below 120 frames


def _frame_at(r: TraceRenderer, i: int) -> NDArray[np.uint8]:
    frame = r.frame(i)
    if r.options.overlay:
        lapse = effective_timelapse(float(r.trace.t[-1] - r.trace.t[0]), r.options)
        frame = draw_overlay(frame, overlay_lines(r.trace, i, lapse))
        frame = draw_legend(frame, r.legend)
    return frame


def _render_worker(conn, robot, trace, opts, indices, goal) -> None:
    """Worker process: render the frames ``indices`` in order and send their bytes."""
    try:
        with TraceRenderer(robot, trace, opts, goal) as r:
            for i in indices:
                conn.send_bytes(np.ascontiguousarray(_frame_at(r, int(i))).tobytes())
    except BaseException as e:  # reported to the parent (not a frame: its length differs)
        conn.send_bytes(repr(e).encode()[:1000])
    finally:
        conn.close()


def _parallel_frames(robot, trace, opts, idx, workers, goal=None) -> Iterator[NDArray[np.uint8]]:
    """Frames ``idx`` rendered by ``workers`` processes, frame k by worker k mod ``workers``,
    collected in order."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")  # no GL or thread state inherited from this process
    shape = (opts.height, opts.width, 3)
    size = int(np.prod(shape))
    procs, conns = [], []
    try:
        for w in range(workers):
            parent, child = ctx.Pipe(duplex=False)
            p = ctx.Process(target=_render_worker, args=(child, robot, trace, opts, idx[w::workers], goal),
                            daemon=True)  # fmt: skip
            p.start()
            child.close()
            procs.append(p)
            conns.append(parent)
        for k in range(len(idx)):
            data = conns[k % workers].recv_bytes()
            if len(data) != size:
                raise RuntimeError(f"video worker failed: {data.decode(errors='replace')}")
            yield np.frombuffer(data, dtype=np.uint8).reshape(shape)
    finally:
        for c in conns:
            c.close()
        for p in procs:
            p.join(timeout=5)
            if p.is_alive():
                p.terminate()
                p.join()


def render_frames(
    robot: SimRobot,
    trace: Trace,
    options: VideoOptions | None = None,
    *,
    progress: bool = False,
    goal: ArrayLike | None = None,
) -> Iterator[NDArray[np.uint8]]:
    """Yield the video's frames, (H, W, 3) uint8, one per :func:`video_frame_indices` entry,
    with the overlay and the legend when ``options.overlay``; rendered by ``options.workers``
    processes."""
    opts = options or VideoOptions()
    idx = video_frame_indices(trace, opts)
    workers = render_workers(opts, len(idx))
    if workers > 1:
        yield from _progress(_parallel_frames(robot, trace, opts, idx, workers, goal), progress,
                             "rendering", total=len(idx))  # fmt: skip
        return
    with TraceRenderer(robot, trace, opts, goal) as r:
        for i in _progress(idx, progress, "rendering"):
            yield _frame_at(r, int(i))


def _progress(it, enabled: bool, desc: str, total: int | None = None):
    if not enabled:
        return it
    # Plain lines now and then when stderr is not a terminal (logs, CI).
    return progress_bar(it, desc=desc, unit="frame", leave=False, dynamic_ncols=True,
                        total=total)  # fmt: skip


def set_ffmpeg() -> None:
    """Point mediapy at imageio-ffmpeg's bundled ffmpeg binary (no system ffmpeg needed)."""
    require("video", "video.mp4")
    import imageio_ffmpeg
    import mediapy

    mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())


def write_video(
    path: str | Path,
    robot: SimRobot,
    trace: Trace,
    options: VideoOptions | None = None,
    *,
    progress: bool = False,
    goal: ArrayLike | None = None,
) -> VideoInfo:
    """Render ``trace`` to an H.264 MP4 at ``path`` (atomically: a temporary file is renamed).

    Parameters
    ----------
    robot : SimRobot
        The robot the trace was played on (its shell free joint and rotor joints are posed).
    trace : Trace
    options : VideoOptions, optional
    progress : bool
        Show a tqdm progress bar.
    goal : array_like, optional
        The scenario's goal state (its x, y get the goal marker; default: where the plan ends).
    """
    require("video", "video.mp4")
    import mediapy

    opts = options or VideoOptions()
    if len(trace) == 0:
        raise ValueError("trace is empty: nothing to render")
    set_ffmpeg()
    path = Path(path)
    wall = time.perf_counter()
    render = 0.0
    n = 0
    with atomic_path(path) as tmp:
        with mediapy.VideoWriter(tmp, shape=(opts.height, opts.width), fps=opts.fps, crf=opts.crf,
                                 ffmpeg_args=["-preset", opts.preset]) as writer:  # fmt: skip
            frames = render_frames(robot, trace, opts, progress=progress, goal=goal)
            while True:
                t0 = time.perf_counter()
                frame = next(frames, None)
                render += time.perf_counter() - t0
                if frame is None:
                    break
                writer.add_image(frame)
                n += 1
    lapse = effective_timelapse(float(trace.t[-1] - trace.t[0]), opts)
    return VideoInfo(path=path, frames=n, fps=opts.fps, timelapse=lapse, width=opts.width,
                     height=opts.height, render_seconds=render,
                     total_seconds=time.perf_counter() - wall)  # fmt: skip
