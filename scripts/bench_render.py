"""Rendering cost of the scenario script's video path against a bare ``mujoco.Renderer`` loop.

Usage::

    MUJOCO_GL=egl .venv/bin/python scripts/bench_render.py [--scenario paper_k2.5] [--frames 300]
        [--rounds 3] [--no-e2e] [--no-fail]

1. Renders the same frames (the video's frame indices of the scenario's MuJoCo run, evenly
   thinned to ``--frames``) with the same size, flags (shadows and reflections off) and camera,
   once through :class:`sphere_rotors.app.video.TraceRenderer` (trail included) and once through a
   bare loop (set qpos, ``mj_forward``, ``update_scene``, ``render``). Rounds alternate and the
   fastest of each is kept (the machine may be shared). PASS when the ratio is at most 1.2.
2. Runs the scenario script end to end (:func:`sphere_rotors.app.play.play_scenario`, in this
   process) twice: with the video settings before the two-process renderer (one rendering
   process, 30 fps at 4x time-lapse, no overlay, x264 preset medium) and with today's
   defaults (two rendering processes, 20 fps at 6x, overlay, preset veryfast), alternating
   ``--e2e-rounds`` times, and prints the stage breakdown of each, the wall-time ratio and
   the CPU seconds (this process and its children: the rendering workers and ffmpeg). Start-up (interpreter and imports, timed in a fresh
   process) is added to both. On a shared machine the wall ratio understates what a second core
   gives; the CPU seconds show the work saved.

Exit code 1 on FAIL (0 with ``--no-fail``).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from sphere_rotors.app.video import TraceRenderer, VideoOptions, frame_indices, render_workers
from sphere_rotors.io.scenario_files import load_scenario
from sphere_rotors.planning.planner import plan_motion
from sphere_rotors.simulation.pipeline import robot_for
from sphere_rotors.simulation.playback import play_plan
from sphere_rotors.simulation.robot import SimRobot
from sphere_rotors.simulation.trace import Trace

MAX_RATIO = 1.2


def bare_loop(robot: SimRobot, trace: Trace, idx: np.ndarray, opts: VideoOptions) -> float:
    """Seconds for a plain Renderer loop over the frames ``idx`` (same size, flags, camera)."""
    model = robot.model
    data = mujoco.MjData(model)
    free, rotors = robot.free_qpos, robot.rotor_qpos
    with mujoco.Renderer(model, height=opts.height, width=opts.width) as r:
        r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.distance, cam.azimuth, cam.elevation = 6.0, opts.azimuth, opts.elevation
        t0 = time.perf_counter()
        for i in idx:
            data.qpos[free : free + 3] = trace.pos[i]
            data.qpos[free + 3 : free + 7] = trace.quat[i]
            for j, adrs in enumerate(rotors):
                data.qpos[adrs] = trace.rotor_angle[i, j]
            mujoco.mj_forward(model, data)
            cam.lookat[:] = trace.pos[i]
            r.update_scene(data, camera=cam)
            r.render()
        return time.perf_counter() - t0


def ours(robot: SimRobot, trace: Trace, idx: np.ndarray, opts: VideoOptions) -> float:
    """Seconds for the scenario script's renderer over the same frames."""
    with TraceRenderer(robot, trace, opts) as r:
        t0 = time.perf_counter()
        for i in idx:
            r.frame(int(i))
        return time.perf_counter() - t0


#: The video settings of ``make demo`` before the two-process renderer (the baseline).
BASELINE_VIDEO = VideoOptions(fps=30.0, timelapse=4.0, overlay=False, workers=1, preset="medium")


def _cpu_seconds() -> float:
    """User + system CPU seconds of this process and of its waited-for children."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def startup_seconds() -> float:
    """Wall time of a fresh interpreter importing the scenario script (what ``make demo`` pays
    before any work)."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import sphere_rotors.app.play, sphere_rotors.app.video"],
                   check=True)  # fmt: skip
    return time.perf_counter() - t0


def end_to_end(scenario: str, rounds: int) -> dict[str, float]:
    """Wall seconds (best of ``rounds``, alternating) of the scenario script with the baseline
    and the default video settings; prints the breakdowns."""
    from sphere_rotors.app.play import PlayOptions, play_scenario

    sc = load_scenario(scenario)
    configs = {"baseline": BASELINE_VIDEO, "default": VideoOptions()}
    best: dict[str, tuple[float, float, dict, int]] = {}
    for _ in range(rounds):
        for name, video in configs.items():
            with tempfile.TemporaryDirectory(prefix="bench_render_") as tmp:
                c0, t0 = _cpu_seconds(), time.perf_counter()
                res = play_scenario(sc, Path(tmp) / scenario,
                                    PlayOptions(video_options=video, progress=False),
                                    log=lambda m: None)  # fmt: skip
                wall, cpu = time.perf_counter() - t0, _cpu_seconds() - c0
            if name not in best or wall < best[name][0]:
                best[name] = (wall, cpu, dict(res.timings), res.video.frames if res.video else 0)
    start = startup_seconds()
    out = {}
    for name, (wall, cpu, t, frames) in best.items():
        v = configs[name]
        print(f"end to end, {name}: {frames} frames at {v.fps:g} fps, {v.timelapse:g}x, "
              f"{render_workers(v, frames)} rendering process(es), overlay {v.overlay}: "
              f"{wall + start:.1f} s wall ({start:.1f} s start-up + {wall:.1f} s), "
              f"{cpu:.1f} CPU s")  # fmt: skip
        for k, val in t.items():
            if k != "total":
                print(f"  {k:<18} {val:7.2f} s  {100 * val / t['total']:5.1f} %")
        out[name] = wall + start
    print(f"  ratio default / baseline: {out['default'] / out['baseline']:.3f} (wall), "
          f"{best['default'][1] / best['baseline'][1]:.3f} (CPU seconds)")  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="paper_k2.5")
    p.add_argument("--frames", type=int, default=300, help="frames per measurement")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--no-e2e", action="store_true", help="skip the end-to-end timing")
    p.add_argument("--e2e-rounds", type=int, default=1, help="end-to-end rounds per setting")
    p.add_argument("--no-fail", action="store_true", help="exit 0 even on FAIL")
    args = p.parse_args(argv)

    sc = load_scenario(args.scenario)
    model = robot_for(sc)
    res = plan_motion(sc.start, sc.goal, model.planner_params, sc.planner)
    trace = play_plan(res.plan, model, time_scale=sc.simulation.time_scale).trace
    opts = VideoOptions(overlay=False, workers=1)  # the renderer alone, as the bare loop
    idx = frame_indices(trace.t, fps=opts.fps, timelapse=opts.timelapse)
    if args.frames < len(idx):
        idx = idx[np.linspace(0, len(idx) - 1, args.frames).round().astype(int)]
    ours(model, trace, idx[:5], opts)  # warm up both paths (EGL context, shaders)
    bare_loop(model, trace, idx[:5], opts)
    t_ours, t_bare = [], []
    for _ in range(args.rounds):
        t_bare.append(bare_loop(model, trace, idx, opts))
        t_ours.append(ours(model, trace, idx, opts))
    b, o = min(t_bare), min(t_ours)
    ratio = o / b
    verdict = "PASS" if ratio <= MAX_RATIO else "FAIL"
    print(f"render {args.scenario}: {len(idx)} frames {opts.width}x{opts.height}, shadows and "
          f"reflections off, best of {args.rounds}")  # fmt: skip
    print(f"  bare mujoco.Renderer loop  {b:7.2f} s  {len(idx) / b:6.1f} frames/s")
    print(f"  scenario script renderer   {o:7.2f} s  {len(idx) / o:6.1f} frames/s (with trail)")
    print(f"  ratio {ratio:.3f} (limit {MAX_RATIO}): {verdict}")
    if not args.no_e2e:
        end_to_end(args.scenario, args.e2e_rounds)
    return 0 if verdict == "PASS" or args.no_fail else 1


if __name__ == "__main__":
    sys.exit(main())
