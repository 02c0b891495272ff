"""Plan a scenario, play it in MuJoCo, check it, and write data, Rerun recording and video.

Usage::

    MUJOCO_GL=egl .venv/bin/python scripts/run_scenario.py paper_k2.5 [--out out/paper_k2.5]
        [--no-video] [--timelapse 4] [--fps 30] [--size 640x480] [--spawn | --serve]

A thin wrapper of ``sphere-rotors play`` (see :mod:`sphere_rotors.play`); headless by default.
Bad input prints ``error: ...`` and exits with code 2.
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

from sphere_rotors.cli import main

if __name__ == "__main__":
    sys.exit(main(["play", *sys.argv[1:]]))
