"""Test configuration: headless rendering must be chosen before anything imports mujoco."""

import os

# MuJoCo reads MUJOCO_GL at import time; without a display only EGL (or OSMesa) works.
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")
