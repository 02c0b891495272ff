"""Rendering cost of the scenario script's video path against a bare ``mujoco.Renderer`` loop.

Usage::

    MUJOCO_GL=egl .venv/bin/python scripts/bench_render.py [--scenario paper_k2.5] [--frames 300]
        [--rounds 3] [--no-e2e] [--no-fail]

1. Renders the same frames (the video's frame indices of the scenario's MuJoCo run, evenly
   thinned to ``--frames``) with the same size, flags (shadows and reflections off) and camera,
   once through :class:`sphere_rotors.video.TraceRenderer` (trail included) and once through a
   bare loop (set qpos, ``mj_forward``, ``update_scene``, ``render``). Rounds alternate and the
   fastest of each is kept (the machine may be shared). PASS when the ratio is at most 1.2.
2. Times ``scripts/run_scenario.py SCENARIO`` end to end and prints where the time goes
   (planning, playback, checks, recording, video), from the run's ``run.json``.

Exit code 1 on FAIL (0 with ``--no-fail``).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from sphere_rotors.planner import plan_motion
from sphere_rotors.playback import play_plan
from sphere_rotors.robot import SimRobot, robot_for
from sphere_rotors.scenario import load_scenario
from sphere_rotors.trace import Trace
from sphere_rotors.video import TraceRenderer, VideoOptions, frame_indices

MAX_RATIO = 1.2
SCRIPT = Path(__file__).resolve().parent / "run_scenario.py"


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


def end_to_end(scenario: str) -> None:
    with tempfile.TemporaryDirectory(prefix="bench_render_") as tmp:
        out = Path(tmp) / scenario
        t0 = time.perf_counter()
        res = subprocess.run([sys.executable, str(SCRIPT), scenario, "--out", str(out),
                              "--no-progress"], capture_output=True, text=True)  # fmt: skip
        wall = time.perf_counter() - t0
        if res.returncode != 0:
            print(
                f"end to end: run_scenario.py {scenario} failed ({res.returncode}):\n{res.stderr}"
            )
            return
        info = json.loads((out / "run.json").read_text())
        t = info["timings_seconds"]
        print(f"end to end: run_scenario.py {scenario}: {wall:.1f} s wall "
              f"({t['total']:.1f} s inside, the rest is imports and start-up)")  # fmt: skip
        for k, v in t.items():
            if k != "total":
                print(f"  {k:<18} {v:7.2f} s  {100 * v / t['total']:5.1f} %")
        sizes = {p.name: p.stat().st_size for p in out.iterdir()}
        print("  files: " + ", ".join(f"{k} {v / 1e6:.2f} MB" for k, v in sorted(sizes.items())))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="paper_k2.5")
    p.add_argument("--frames", type=int, default=300, help="frames per measurement")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--no-e2e", action="store_true", help="skip the end-to-end timing")
    p.add_argument("--no-fail", action="store_true", help="exit 0 even on FAIL")
    args = p.parse_args(argv)

    sc = load_scenario(args.scenario)
    model = robot_for(sc)
    res = plan_motion(sc.start, sc.goal, model.planner_params, sc.planner)
    trace = play_plan(res.plan, model, time_scale=sc.simulation.time_scale).trace
    opts = VideoOptions()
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
        end_to_end(args.scenario)
    return 0 if verdict == "PASS" or args.no_fail else 1


if __name__ == "__main__":
    sys.exit(main())
