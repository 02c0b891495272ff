"""Plan a scenario, play it in MuJoCo, check it, and write data, Rerun recording and video.

Usage::

    .venv/bin/python scripts/run_scenario.py paper_k2.5 [--out out/paper_k2.5]
        [--no-video] [--timelapse 6] [--fps 20] [--size 640x480] [--spawn | --serve]

The same as ``sphere-rotors play`` (see :mod:`sphere_rotors.app.play`); headless by default. Bad
input prints ``error: ...`` and exits with code 2.
"""

from __future__ import annotations

import sys

from sphere_rotors.cli import main

if __name__ == "__main__":
    sys.exit(main(["play", *sys.argv[1:]]))
