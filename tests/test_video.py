"""The MuJoCo video: decodes, has the stated frame count and size, frames are not blank, the sphere
moves, and the file is written atomically."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import dataclasses

import numpy as np
import pytest

from sphere_rotors.planner import plan_motion
from sphere_rotors.robot import robot_for
from sphere_rotors.scenario import load_scenario
from sphere_rotors.video import (
    TraceRenderer,
    VideoOptions,
    frame_count,
    frame_indices,
    set_ffmpeg,
    write_video,
)

from .support import trace_from_plan

#: A short, small video: 6 s of the plan at 4x, 10 fps, 160x120.
OPTIONS = VideoOptions(fps=10.0, width=160, height=120, timelapse=4.0)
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
