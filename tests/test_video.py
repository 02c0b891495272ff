"""The MuJoCo video: decodes, has the stated frame count and size, frames are not blank, the sphere
moves, the file is written atomically, the overlay names the time and the part, and frames
rendered by two processes are those of a serial render."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import dataclasses

import numpy as np
import pytest

from sphere_rotors.app.video import (
    TraceRenderer,
    VideoOptions,
    _parallel_frames,
    draw_legend,
    draw_overlay,
    effective_timelapse,
    frame_count,
    frame_indices,
    legend_entries,
    overlay_lines,
    render_frames,
    set_ffmpeg,
    write_video,
)
from sphere_rotors.io.scenario_files import load_scenario
from sphere_rotors.planning.planner import plan_motion
from sphere_rotors.simulation.pipeline import robot_for

from .support import trace_from_plan

#: A short, small video: 6 s of the plan at 4x, 10 fps, 160x120 (no minimum length: the
#: stated time-lapse holds).
OPTIONS = VideoOptions(fps=10.0, width=160, height=120, timelapse=4.0, min_seconds=0.0)
CLIP_SECONDS = 6.0
#: A rendered frame has texture (floor checker, robot): its pixel std is well above this.
MIN_PIXEL_STD = 10.0
#: Mean absolute difference [0-255] between first and last frame when the sphere has moved.
MIN_MOTION = 2.0


@pytest.fixture(scope="module")
def setup():
    sc = load_scenario("paper_k2.5")
    model = robot_for(sc)  # the robot: what the video poses and renders
    plan = plan_motion(sc.start, sc.goal, model.planner_params, sc.planner).plan
    full = trace_from_plan(plan, dt=0.02)
    # Keep the first CLIP_SECONDS: trivial-free heading iterations then position circles.
    n = int(np.searchsorted(full.t, CLIP_SECONDS, side="right"))
    trace = dataclasses.replace(
        full, **{f: getattr(full, f)[:n] for f in
                 ("t", "state", "planned", "quat", "pos", "rotor_angle", "rotor_speed", "command",
                  "segment", "piece")}
    )  # fmt: skip
    return model, trace


@pytest.fixture(scope="module")
def video(setup, tmp_path_factory):
    import mediapy

    model, trace = setup
    path = tmp_path_factory.mktemp("video") / "clip.mp4"
    info = write_video(path, model, trace, OPTIONS)
    set_ffmpeg()
    return info, mediapy.read_video(path)


def test_video_decodes_with_the_stated_frames_and_size(video, setup):
    info, frames = video
    _, trace = setup
    expected = frame_count(trace.t[-1] - trace.t[0], fps=OPTIONS.fps, timelapse=OPTIONS.timelapse)
    assert info.frames == expected == len(frame_indices(trace.t, fps=10.0, timelapse=4.0))
    assert frames.shape == (expected, OPTIONS.height, OPTIONS.width, 3)
    assert frames.metadata.fps == pytest.approx(OPTIONS.fps)
    assert info.path.stat().st_size > 1000
    assert not [p for p in info.path.parent.iterdir() if p.name.endswith(".tmp.mp4")]


def test_frames_are_not_blank_and_the_sphere_moves(video):
    _, frames = video
    f = frames.astype(float)
    assert min(f[i].std() for i in (0, len(f) // 2, -1)) > MIN_PIXEL_STD
    assert np.abs(f[-1] - f[0]).mean() > MIN_MOTION


def test_trail_costs_little_and_shows(setup):
    """The trail is drawn (pixels change where it is) by raising scene.ngeom only."""
    model, trace = setup
    i = len(trace) - 1
    with TraceRenderer(model, trace, dataclasses.replace(OPTIONS, trail=False,
                                                         planned_path=False)) as bare:  # fmt: skip
        a = bare.frame(i).astype(float)
    with TraceRenderer(model, trace, OPTIONS) as r:
        r.frame(0)
        b = r.frame(i).astype(float)
        assert r.renderer.scene.ngeom > r._base + 1
    assert np.abs(a - b).max() > 50  # coloured trail pixels


def test_bad_options_are_rejected():
    with pytest.raises(ValueError, match="fps"):
        VideoOptions(fps=0)
    with pytest.raises(ValueError, match="width"):
        VideoOptions(width=641)
    with pytest.raises(ValueError, match="timelapse"):
        VideoOptions(timelapse=-1)


@pytest.mark.slow
def test_frames_of_two_rendering_processes_equal_a_serial_render(setup):
    model, trace = setup
    opts = dataclasses.replace(OPTIONS, workers=1)
    idx = frame_indices(trace.t, fps=opts.fps, timelapse=opts.timelapse)
    serial = list(render_frames(model, trace, opts))
    parallel = list(_parallel_frames(model, trace, opts, idx, 2))
    assert len(parallel) == len(serial) == len(idx)
    for k, (a, b) in enumerate(zip(serial, parallel, strict=True)):
        np.testing.assert_array_equal(a, b, err_msg=f"frame {k}")


def test_a_frame_does_not_depend_on_the_frame_before(setup):
    """Rendered in reverse order, every frame is the same (what makes the parallel render equal
    to the serial one)."""
    model, trace = setup
    idx = frame_indices(trace.t, fps=OPTIONS.fps, timelapse=OPTIONS.timelapse)[:6]
    with TraceRenderer(model, trace, OPTIONS) as r:
        forward = [r.frame(int(i)).copy() for i in idx]
    with TraceRenderer(model, trace, OPTIONS) as r:
        backward = [r.frame(int(i)).copy() for i in idx[::-1]][::-1]
    for a, b in zip(forward, backward, strict=True):
        np.testing.assert_array_equal(a, b)


def test_overlay_names_time_part_and_iteration(setup):
    _, trace = setup
    parts = trace.segment_part.astype(str)
    for i in (0, len(trace) // 2, len(trace) - 1):
        t_line, part_line = overlay_lines(trace, i)
        assert t_line == f"t = {trace.t[i]:.1f} s"
        assert overlay_lines(trace, i, 0.625)[0] == f"t = {trace.t[i]:.1f} s (0.62x speed)"
        seg = trace.segment[i]
        part = parts[seg]
        if part in ("heading", "position"):
            n = int((parts == part).sum())
            assert part_line.startswith(f"{part} iteration {trace.segment_iteration[seg] + 1}/{n}")
    # Drawn into the upper left corner only, as white text on a darker box.
    frame = np.full((120, 160, 3), 128, np.uint8)
    out = draw_overlay(frame, ("t = 1.0 s", "heading iteration 1/9"))
    changed = np.abs(out.astype(int) - frame).max(axis=2) > 0
    rows, cols = np.nonzero(changed)
    assert rows.max() < 60 and cols.max() < 150 and (out > 200).all(axis=2).sum() > 20
    assert not changed[70:].any()


def test_a_short_motion_is_shown_slower_to_last_the_minimum_length():
    opts = VideoOptions()  # 20 fps, time-lapse 6, at least 5 s
    # The case: a 5 s motion at time-lapse 6 was a clip of under a second.
    assert frame_count(5.0, fps=opts.fps, timelapse=opts.timelapse) == 17
    lapse = effective_timelapse(5.0, opts)
    assert lapse == pytest.approx(1.0)  # real time: 5 s of video
    assert frame_count(5.0, fps=opts.fps, timelapse=lapse) == 5 * 20 + 1
    assert effective_timelapse(2.0, opts) == pytest.approx(0.4)  # slow motion, 5 s of video
    # A long motion keeps the time-lapse (the demo's 41 s: 137 frames, 6.8 s of video).
    assert effective_timelapse(41.0, opts) == 6.0
    assert frame_count(41.0, fps=opts.fps, timelapse=6.0) == 137
    assert effective_timelapse(5.0, dataclasses.replace(opts, min_seconds=0.0)) == 6.0
    with pytest.raises(ValueError, match="min_seconds"):
        VideoOptions(min_seconds=-1.0)


def test_the_goal_marker_is_drawn_at_the_goal(setup):
    """A yellow disc and pole where the goal is: the frame differs from one with the goal out of
    view, in yellow pixels (red and green well above blue)."""
    model, trace = setup
    i = len(trace) // 2
    x, y = trace.pos[i][:2]
    near = np.array([0, 0, 0, x + 1.5, y])
    far = np.array([0, 0, 0, x + 100.0, y + 100.0])
    with TraceRenderer(model, trace, OPTIONS, goal=near) as r:
        shown = r.frame(i).astype(int)
    with TraceRenderer(model, trace, OPTIONS, goal=far) as r:
        hidden = r.frame(i).astype(int)
    changed = np.abs(shown - hidden).max(axis=2) > 50
    r_, g_, b_ = (shown[changed][:, j] for j in range(3))
    assert changed.sum() > 30
    assert np.median(np.minimum(r_, g_) - b_) > 80


def test_the_legend_names_the_path_colours_in_the_lower_left_corner(setup):
    model, clip = setup
    # The clip's first 6 s are heading iterations only: the legend lists what is shown.
    assert [label for label, _ in legend_entries(clip)] == [
        "heading iterations", "planned path: the lighter shade", "goal"]  # fmt: skip
    sc = load_scenario("paper_k2.5")
    whole = trace_from_plan(plan_motion(sc.start, sc.goal, model.planner_params, sc.planner).plan,
                            dt=0.1)  # fmt: skip
    entries = legend_entries(whole)
    labels = [label for label, _ in entries]
    assert labels[:3] == ["heading iterations", "position circle a, (43)-(44)",
                          "position circle b, (45)-(46)"]  # fmt: skip
    assert labels[-1] == "goal" and len(set(c for _, c in entries)) == len(entries)
    frame = np.full((480, 640, 3), 128, np.uint8)
    out = draw_legend(frame, entries)
    changed = np.abs(out.astype(int) - frame).max(axis=2) > 0
    rows, cols = np.nonzero(changed)
    assert rows.min() > 240 and cols.max() < 320
    for _, rgb in entries[:3]:  # each swatch in its colour
        assert (np.abs(out.astype(int) - rgb).max(axis=2) == 0).sum() > 10
