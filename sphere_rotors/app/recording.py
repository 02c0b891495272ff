"""Rerun recording of one run: the robot in the world, the contact path on the plane and on the
sphere (Fig. 6), and the time histories of the state, the rotor speeds and the checks (Figs. 4-5).

Entity tree (nouns, one concept per path)::

    description                              TextDocument: scenario, parameters, results
    world/floor, world/floor/grid            static floor
    world/shell                              Transform3D (MuJoCo pose, animated at ~30 Hz)
    world/shell/body, world/shell/markers    translucent sphere and its pole markers (static)
    world/shell/axles                        the rotor axles along body x and y (static)
    world/shell/rotor_x, world/shell/rotor_y Transform3D about the axle (rotor angle, animated)
    world/shell/rotor_{x,y}/wheels, /marks   the rotor pair: two rims and two marks (static)
    world/plane/path/{planned,simulated}     contact path on the plane, coloured by manoeuvre part
    world/plane/contact, world/plane/{start,goal}
    sphere/shell, sphere/axes                the shell frame (Fig. 6 bottom)
    sphere/singular_circle                   shell equator z = 0, the singular great circle ϑ = ±π/2
    sphere/path/{planned,simulated}, sphere/contact
    plots/state/{theta,phi,psi,x,y}/{planned,simulated}
    plots/rotor_speed/{x,y}/{commanded,measured}
    plots/realisability/<measure>            log₁₀ of a check's series, when given
    plots/realisability/<measure>/gate       log₁₀ of its gate (from the report)
    plots/convergence/{heading,position}     log₁₀ of the planner's error after each iteration
                                             (the plots/ entities: sphere_rotors.app.plots)

Timelines: ``sim_time`` (duration) and ``iteration`` (sequence: index of the plan segment, i.e.
trivial roll or steering iteration, counted over the whole plan). Colours follow Fig. 6: trivial
rolls grey, heading iterations green, the first position circle (43)-(44) red, the second
(45)-(46) blue. Quaternions are MuJoCo's (w, x, y, z) in the trace and Rerun's (x, y, z, w) here.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import uuid
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import ArrayLike, NDArray

from ..io.atomic import names_file
from ..planning.orientation import contact_point_on_sphere
from ..planning.state import state_labels
from ..simulation.robot import RobotGeometry
from ..simulation.trace import Trace
from .plots import (
    ROTOR_NAMES,
    decimation_indices,
    log_convergence,
    log_series,
    log_series_styles,
)
from .views import PART_COLOURS, blueprint, description_markdown, piece_kinds

APP_ID = "sphere_rotors"
#: Namespace of the deterministic recording ids (uuid5 of the scenario name).
_RECORDING_NAMESPACE = uuid.UUID("5d1c2a4e-8f43-4b1e-9a55-3c0f6f0e9b21")

STATE_LABELS = state_labels()
#: Default rate of the 3-D animation [Hz]; the paths are always logged complete.
ANIMATION_RATE = 30.0
#: Default rate of the time series [Hz] (None: every trace sample).
PLOT_RATE: float | None = 100.0


def recording_id_for(name: str) -> str:
    """Deterministic recording id of a scenario (uuid5 of its name): reruns replace, not add."""
    return str(uuid.uuid5(_RECORDING_NAMESPACE, name))


# ----------------------------------------------------------------------------------------------
# Pure helpers (tested)


def runs(labels: ArrayLike) -> list[tuple[int, int]]:
    """Half-open index ranges ``[i0, i1)`` of the runs of equal consecutive labels."""
    lab = np.asarray(labels)
    if lab.shape[0] == 0:
        return []
    cut = np.flatnonzero(lab[1:] != lab[:-1]) + 1
    edges = np.concatenate([[0], cut, [lab.shape[0]]])
    return [(int(a), int(b)) for a, b in itertools.pairwise(edges)]


def coloured_strips(
    points: NDArray[np.float64], kinds: NDArray[np.str_], keys: ArrayLike | None = None
) -> tuple[list[NDArray[np.float64]], list[tuple[int, int, int]], list[str]]:
    """Split a path into line strips of one manoeuvre piece each, coloured by its kind.

    Each strip ends at the first point of the next one, so the path has no gaps; dropping the
    first point of every strip but the first gives back ``points`` exactly.

    Parameters
    ----------
    points : (N, 3)
    kinds : (N,)
        Piece kind of every point.
    keys : (N,), optional
        Finer labels to split on (e.g. segment × piece), so every iteration is its own strip.
    """
    keys = kinds if keys is None else keys
    strips, colours, labels = [], [], []
    for a, b in runs(keys):
        end = min(b + 1, points.shape[0])
        strips.append(points[a:end])
        kind = str(kinds[a])
        colours.append(PART_COLOURS.get(kind, (200, 200, 200)))
        labels.append(kind)
    return strips, colours, labels


def join_strips(strips: Sequence[ArrayLike]) -> NDArray[np.float64]:
    """Inverse of :func:`coloured_strips`: the path the strips were cut from."""
    if not strips:
        return np.zeros((0, 3))
    parts = [np.asarray(strips[0])] + [np.asarray(s)[1:] for s in strips[1:]]
    return np.concatenate(parts, axis=0)


def plane_path(state: NDArray[np.float64]) -> NDArray[np.float64]:
    """Contact points on the plane (x, y, 0) from states (ϑ, ϕ, ψ, x, y)."""
    return np.column_stack([state[:, 3], state[:, 4], np.zeros(state.shape[0])])


def sphere_path(state: NDArray[np.float64], R: float) -> NDArray[np.float64]:
    """Contact points on the sphere in the shell frame, c(ϑ, ϕ)."""
    return contact_point_on_sphere(state[:, 0], state[:, 1], R)


def xyzw_from_wxyz(quat: NDArray[np.float64]) -> NDArray[np.float64]:
    """MuJoCo (w, x, y, z) to Rerun (x, y, z, w)."""
    return np.asarray(quat)[:, [1, 2, 3, 0]]


def axis_quaternions(axis: int, angle: NDArray[np.float64]) -> NDArray[np.float64]:
    """Quaternions (x, y, z, w) of rotations by ``angle`` about body axis ``axis`` (0, 1, 2)."""
    q = np.zeros((angle.shape[0], 4))
    q[:, axis] = np.sin(0.5 * angle)
    q[:, 3] = np.cos(0.5 * angle)
    return q


# ----------------------------------------------------------------------------------------------
# Logging


def _lighter(c: tuple[int, int, int], f: float = 0.45) -> tuple[int, int, int]:
    return tuple(round(v + (255 - v) * f) for v in c)  # type: ignore[return-value]


def great_circle(R: float, axis: int, n: int = 181) -> NDArray[np.float64]:
    """The great circle of radius R perpendicular to shell axis ``axis`` (0, 1, 2), n points."""
    a = np.linspace(0.0, 2.0 * math.pi, n)
    u, v = [i for i in range(3) if i != axis]
    p = np.zeros((n, 3))
    p[:, u], p[:, v] = R * np.cos(a), R * np.sin(a)
    return p


def _log_static(rec: rr.RecordingStream, geo: RobotGeometry, extent: NDArray[np.float64]) -> None:
    """What does not move: the floor, the shell and its rotors, the sphere view, the styles."""
    _log_floor(rec, geo.R, extent)
    _log_shell(rec, geo)
    _log_sphere_view(rec, geo.R)
    log_series_styles(rec)


def _log_floor(rec: rr.RecordingStream, R: float, extent: NDArray[np.float64]) -> None:
    """A thin translucent slab under the paths (``extent``, [[x, y] min, max]) and a 0.5 R grid."""
    lo, hi = extent
    half = np.maximum((hi - lo) / 2.0 + 2.0 * R, 2.0 * R)
    centre = (hi + lo) / 2.0
    rec.log("world/floor", rr.Boxes3D(
        centers=[[centre[0], centre[1], -0.005 * R]], half_sizes=[[half[0], half[1], 0.005 * R]],
        colors=[(70, 90, 110, 90)], fill_mode="solid"), static=True)  # fmt: skip
    step = 0.5 * R
    xs = np.arange(
        math.floor((centre[0] - half[0]) / step), math.ceil((centre[0] + half[0]) / step) + 1
    )
    ys = np.arange(
        math.floor((centre[1] - half[1]) / step), math.ceil((centre[1] + half[1]) / step) + 1
    )
    x0, x1, y0, y1 = xs[0] * step, xs[-1] * step, ys[0] * step, ys[-1] * step
    grid = [[[x * step, y0, 0.0], [x * step, y1, 0.0]] for x in xs]
    grid += [[[x0, y * step, 0.0], [x1, y * step, 0.0]] for y in ys]
    rec.log("world/floor/grid", rr.LineStrips3D(grid, radii=0.004 * R, colors=(150, 170, 190, 140)),
            static=True)  # fmt: skip


def _log_shell(rec: rr.RecordingStream, geo: RobotGeometry) -> None:
    """The shell and its internals in the shell frame: body, pole markers, axles, rotor pairs."""
    R = geo.R
    rec.log(
        "world/shell/body",
        rr.Ellipsoids3D(half_sizes=[[R, R, R]], colors=[(150, 190, 230, 60)], fill_mode="solid"),
        static=True,
    )
    rec.log(
        "world/shell/markers",
        rr.Points3D(
            [[0, 0, 0.98 * R], [0.98 * R, 0, 0], [0, 0, -0.98 * R]],
            radii=0.04 * R,
            colors=[(230, 50, 50), (50, 200, 50), (50, 50, 230)],
            labels=["north (+z)", "east (+x)", "south (−z)"],
            show_labels=False,
        ),
        static=True,
    )
    rec.log("world/shell/axles", rr.LineStrips3D(
        [[[-0.7 * R, 0, 0], [0.7 * R, 0, 0]], [[0, -0.7 * R, 0], [0, 0.7 * R, 0]],
         [[0, 0, -0.35 * R], [0, 0, 0.35 * R]]],
        radii=0.012 * R, colors=(80, 80, 80)), static=True)  # fmt: skip
    to_axis = {
        "x": [0.0, math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4)],  # z -> x
        "y": [-math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4)],
    }  # z -> y
    rim_colour = {"x": (220, 115, 25, 200), "y": (25, 130, 220, 200)}
    for pair in ROTOR_NAMES:
        base = f"world/shell/rotor_{pair}"
        rec.log(
            f"{base}/wheels",
            rr.Cylinders3D(
                lengths=[2 * geo.rotor_half_width] * 2,
                radii=[geo.rotor_radius] * 2,
                centers=geo.rotor_centres[pair],
                quaternions=[to_axis[pair]] * 2,
                colors=[rim_colour[pair]] * 2,
                fill_mode="solid",
            ),
            static=True,
        )
        rec.log(
            f"{base}/marks",
            rr.Boxes3D(
                centers=geo.mark_centres[pair],
                half_sizes=[[geo.mark_half_size] * 3] * 2,
                colors=[(20, 20, 20)] * 2,
                fill_mode="solid",
            ),
            static=True,
        )


def _log_sphere_view(rec: rr.RecordingStream, R: float) -> None:
    """The sphere view (shell frame): the shell, its grid, the singular great circle, the axes
    and the south pole."""
    rec.log(
        "sphere/shell",
        rr.Ellipsoids3D(half_sizes=[[R, R, R]], colors=[(150, 170, 200, 50)], fill_mode="solid"),
        static=True,
    )
    rec.log(
        "sphere/grid",
        rr.LineStrips3D(
            [great_circle(R, 0), great_circle(R, 1)], radii=0.003 * R, colors=(160, 170, 190, 120)
        ),
        static=True,
    )
    rec.log(
        "sphere/singular_circle",
        rr.LineStrips3D(
            [great_circle(R, 2)],
            radii=0.01 * R,
            colors=(200, 0, 200),
            labels=["singular great circle ϑ = ±π/2 (shell equator)"],
            show_labels=False,
        ),
        static=True,
    )
    # Arrows without labels (a label sits at an arrow's middle, where the three overlap near the
    # centre); the labels go on points past the tips, and the singular circle's on one point of it.
    rec.log(
        "sphere/axes",
        rr.Arrows3D(
            vectors=[[1.25 * R, 0, 0], [0, 1.25 * R, 0], [0, 0, 1.25 * R]],
            colors=[(220, 60, 60), (60, 180, 60), (60, 60, 220)],
        ),
        static=True,
    )
    rec.log(
        "sphere/axes/labels",
        rr.Points3D(
            [[1.4 * R, 0, 0], [0, 1.4 * R, 0], [0, 0, 1.4 * R]],
            radii=0.001 * R,
            colors=[(220, 60, 60), (60, 180, 60), (60, 60, 220)],
            labels=["x: rotor pair x", "y: rotor pair y", "z"],
            show_labels=True,
        ),
        static=True,
    )
    a = -3 * math.pi / 4  # the front of the equator as the sphere view's camera sees it
    rec.log(
        "sphere/singular_circle/label",
        rr.Points3D(
            [[R * math.cos(a), R * math.sin(a), 0.0]],
            radii=0.001 * R,
            colors=(200, 0, 200),
            labels=["singular circle ϑ = ±π/2"],
            show_labels=True,
        ),
        static=True,
    )
    # The south pole's label would sit on the paths around it: shown on hover only.
    rec.log(
        "sphere/south_pole",
        rr.Points3D([[0, 0, -R]], radii=0.03 * R, colors=(0, 0, 0),
                    labels=["south pole ϑ = ϕ = 0"], show_labels=False),
        static=True,
    )  # fmt: skip


def _log_path(rec, path: str, points, kinds, keys, radius: float, colour_fn=None, label=None):
    strips, colours, labels = coloured_strips(points, kinds, keys)
    if colour_fn is not None:
        colours = [colour_fn(c) for c in colours]
    rec.log(path, rr.LineStrips3D(strips, radii=radius, colors=colours, labels=labels,
                                  show_labels=False), static=True)  # fmt: skip


def _log_paths(
    rec: rr.RecordingStream, trace: Trace, R: float, goal: ArrayLike | None,
    closed_loop: Trace | None,
) -> None:  # fmt: skip
    """The complete contact paths on the plane and on the sphere (static), coloured by piece."""
    state, planned = np.asarray(trace.state), np.asarray(trace.planned)
    kinds = piece_kinds(trace)
    keys = np.asarray(trace.segment) * 8 + np.asarray(trace.piece)
    plane_sim, plane_plan = plane_path(state), plane_path(planned)
    _log_path(rec, "world/plane/path/planned", plane_plan, kinds, keys, 0.008 * R, _lighter)
    _log_path(rec, "world/plane/path/simulated", plane_sim, kinds, keys, 0.016 * R)
    _log_path(rec, "sphere/path/planned", sphere_path(planned, R), kinds, keys, 0.006 * R, _lighter)
    _log_path(rec, "sphere/path/simulated", sphere_path(state, R), kinds, keys, 0.012 * R)
    if closed_loop is not None and len(closed_loop):
        ck = piece_kinds(closed_loop)
        ckeys = np.asarray(closed_loop.segment) * 8 + np.asarray(closed_loop.piece)
        _log_path(rec, "world/plane/path/closed_loop", plane_path(closed_loop.state), ck, ckeys,
                  0.012 * R, lambda c: (*c, 170))  # fmt: skip
        _log_path(rec, "sphere/path/closed_loop", sphere_path(closed_loop.state, R), ck, ckeys,
                  0.009 * R, lambda c: (*c, 170))  # fmt: skip
    ends = [("start", planned[0])]
    if goal is not None:
        ends.append(("goal", np.asarray(goal, dtype=float)))
    for name, s in ends:
        rec.log(
            f"world/plane/{name}",
            rr.Points3D([[s[3], s[4], 0.0]], radii=0.05 * R, colors=(0, 0, 0), labels=[name]),
            static=True,
        )


def _log_animation(rec: rr.RecordingStream, trace: Trace, R: float, rate: float) -> None:
    """The shell's pose, the rotors' angles and the contact points, decimated to ``rate``."""
    t = np.asarray(trace.t, dtype=float)
    ia = decimation_indices(t, rate)
    index = [
        rr.TimeColumn("sim_time", duration=t[ia]),
        rr.TimeColumn("iteration", sequence=np.asarray(trace.segment)[ia]),
    ]
    rec.send_columns(
        "world/shell",
        indexes=index,
        columns=rr.Transform3D.columns(
            translation=np.asarray(trace.pos)[ia], quaternion=xyzw_from_wxyz(trace.quat[ia])
        ),
    )
    for j, pair in enumerate(ROTOR_NAMES):
        rec.send_columns(
            f"world/shell/rotor_{pair}",
            indexes=index,
            columns=rr.Transform3D.columns(
                quaternion=axis_quaternions(j, np.asarray(trace.rotor_angle)[ia, j])
            ),
        )
    kinds = piece_kinds(trace)[ia]
    colours = np.array([PART_COLOURS.get(str(k), (200, 200, 200)) for k in kinds], np.uint8)
    state = np.asarray(trace.state)[ia]
    radii = np.full(ia.shape[0], 0.04 * R)
    for entity, points in (("world/plane/contact", plane_path(state)),
                           ("sphere/contact", sphere_path(state, R))):  # fmt: skip
        rec.send_columns(
            entity, indexes=index,
            columns=rr.Points3D.columns(positions=points, colors=colours, radii=radii),
        )  # fmt: skip


def log_run(
    rec: rr.RecordingStream,
    trace: Trace,
    *,
    geometry: RobotGeometry,
    scenario: Any = None,
    plan_summary: Mapping[str, Any] | None = None,
    goal: ArrayLike | None = None,
    report: Mapping[str, Any] | None = None,
    measures: Mapping[str, tuple[ArrayLike, ArrayLike]] | None = None,
    animation_rate: float = ANIMATION_RATE,
    plot_rate: float | None = PLOT_RATE,
    extra: Mapping[str, Any] | None = None,
    closed_loop: Trace | None = None,
) -> None:
    """Log one run into ``rec`` (see the module docstring for the entity tree).

    Parameters
    ----------
    trace : Trace
        The MuJoCo run (or a synthetic one); its ``planned`` column is the plan at the same times.
    geometry : RobotGeometry
        What to draw (the robot's, or :meth:`RobotGeometry.default` for a synthetic trace).
    measures : mapping name -> (t, values), optional
        Time series of realisability measures (error to plan, slip speed, momentum drift, ...),
        logged under ``plots/realisability/<name>``.
    animation_rate, plot_rate : float
        Rates [Hz] of the 3-D animation and of the time series; paths are logged complete.
    closed_loop : Trace, optional
        A closed-loop run of the same scenario: its contact paths go to
        ``world/plane/path/closed_loop`` and ``sphere/path/closed_loop``.
    """
    R = geometry.R
    both = np.vstack([plane_path(np.asarray(trace.state)), plane_path(np.asarray(trace.planned))])
    _log_static(rec, geometry, np.array([both.min(axis=0)[:2], both.max(axis=0)[:2]]))
    text = description_markdown(
        scenario=scenario, plan_summary=plan_summary, report=report, extra=extra
    )
    rec.log("description", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)
    _log_paths(rec, trace, R, goal, closed_loop)
    _log_animation(rec, trace, R, animation_rate)
    log_series(rec, trace, measures, plot_rate, report)
    log_convergence(rec, trace, plan_summary)


def path_extent(trace: Trace) -> NDArray[np.float64]:
    """``[[x_min, y_min], [x_max, y_max]]`` of the planned and simulated contact paths."""
    both = np.vstack([np.asarray(trace.state)[:, 3:5], np.asarray(trace.planned)[:, 3:5]])
    return np.array([both.min(axis=0), both.max(axis=0)])


def blueprint_for(trace: Trace, R: float = 1.0, *, active_tab: int = 0) -> rrb.Blueprint:
    """:func:`blueprint` of a run: the whole of its ``sim_time``, the camera on its paths."""
    t = np.asarray(trace.t, dtype=float)
    duration = float(t[-1]) if t.size else None
    return blueprint(duration, path_extent(trace) if t.size else None, R, active_tab=active_tab)


def write_recording(
    path: str | Path,
    trace: Trace,
    *,
    name: str,
    geometry: RobotGeometry,
    connect_url: str | None = None,
    **kwargs: Any,
) -> Path:
    """Write ``trace`` as a Rerun recording to ``path`` (headless), with :func:`blueprint`.

    The recording id is derived from ``name`` (:func:`recording_id_for`). ``connect_url``: also
    stream to a running viewer at this gRPC URL (``""``: the default local viewer). Other keyword
    arguments go to :func:`log_run`.
    """
    path = Path(path)
    rec = rr.RecordingStream(APP_ID, recording_id=recording_id_for(name), send_properties=False)
    bp = blueprint_for(trace, geometry.R)
    grpc = [] if connect_url is None else [rr.GrpcSink(connect_url or None)]
    with recording_file(rec, path, default_blueprint=bp, also=grpc):
        rec.send_recording_name(name)
        log_run(rec, trace, geometry=geometry, **kwargs)
    return path


@contextlib.contextmanager
def recording_file(
    rec: rr.RecordingStream,
    path: str | Path,
    *,
    default_blueprint: rrb.Blueprint,
    also: Sequence[rr.GrpcSink] = (),
) -> Iterator[None]:
    """What ``rec`` logs in the block is written to ``path`` when the block ends (and streamed
    to the sinks ``also`` as it is logged). The recording goes to memory and this process
    writes the file: Rerun's file sink reports a full disk or a file over the size limit only
    as a log line, and the run would pass with a truncated recording; here the OSError names
    ``path`` (:func:`~.atomic.names_file`)."""
    stream = rr.binary_stream(recording=rec)
    rec.set_sinks(stream, *also)
    # The memory stream opens with the recording's header, before any blueprint: a viewer that
    # reads it builds its own blueprint first and keeps it active over a merely default one
    # (the web viewer showed its heuristic grid), so ours is sent as the active one too.
    rec.send_blueprint(default_blueprint, make_active=True, make_default=True)
    try:
        yield
        rec.flush()
        data = stream.read(flush=True) or b""
    finally:
        rec.disconnect()
    with names_file(path):
        Path(path).write_bytes(data)
