"""A displaced centre of mass built into the MJCF robot (``[robot] com_offset``, issue 34).

The robot's centre of mass is moved by moving the shell body's: the shell's inertia *about the
sphere's centre* is kept (its inertia about its own centre of mass takes the parallel-axis
difference), so the composite inertia about the centre, and with it the reduced model's k and c
(eqs. (9)-(10)), stay those the spec was built for. The physics of the offset (rest set, hold
time) is :mod:`sphere_rotors.planning.gravity`.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from .mjcf import (
    SHELL_BODY,
    SHELL_GEOM,
    ModelError,
    body_inertia_matrix,
    compile_model,
    full_inertia,
)


def move_com(spec: mujoco.MjSpec, offset: ArrayLike) -> None:
    """Edit ``spec`` so that the robot's centre of mass lies at ``offset`` from the sphere's
    centre (shell frame) [m]; a zero offset leaves it untouched (the same model, bit for bit).

    Raises
    ------
    ModelError
        For an offset that is not 3 finite numbers, lies outside the shell (``|d| ≥ R``), or
        needs a shell inertia no mass distribution has.
    """
    d = np.asarray(offset, dtype=float)
    if d.shape != (3,) or not np.isfinite(d).all():
        raise ModelError(f"com_offset must be 3 finite numbers, got {offset!r}")
    if not d.any():
        return
    model = compile_model(spec)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    shell, geom = model.body(SHELL_BODY).id, model.geom(SHELL_GEOM).id
    radius = float(model.geom_size[geom][0])
    if np.linalg.norm(d) >= radius:
        raise ModelError(f"com_offset: |d| = {np.linalg.norm(d):g} m puts the centre of mass "
                         f"outside the shell (R = {radius:g} m); it must be < R")  # fmt: skip
    total, com = _robot_com(model, data)
    centre, rot = data.geom_xpos[geom], data.xmat[shell].reshape(3, 3)
    m = float(model.body_mass[shell])
    old = rot.T @ (data.xipos[shell] - centre)  # the shell body's centre of mass
    new = old + (d - com) * total / m
    par = lambda p: m * (p @ p * np.eye(3) - np.outer(p, p))  # noqa: E731
    inertia = body_inertia_matrix(model, shell) + par(old) - par(new)
    eig = np.linalg.eigvalsh(inertia)
    if eig[0] <= 0 or eig[0] + eig[1] < eig[2] * (1 - 1e-12):
        raise ModelError(f"com_offset = {d.tolist()} m: the shell's mass cannot be moved so far "
                         "with its inertia about the centre kept (no valid shell inertia)")  # fmt: skip
    body = spec.body(SHELL_BODY)
    body.explicitinertial = True
    body.ipos = list(new + rot.T @ (centre - data.xpos[shell]))  # from the body's origin
    body.iquat = [1.0, 0.0, 0.0, 0.0]
    body.inertia = [0.0, 0.0, 0.0]
    body.fullinertia = full_inertia(inertia)


def _robot_com(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[float, np.ndarray]:
    """The robot's mass and its centre of mass relative to the sphere's centre, shell frame [m]
    (``data`` after ``mj_forward``)."""
    shell, geom = model.body(SHELL_BODY).id, model.geom(SHELL_GEOM).id
    bodies = [b for b in range(1, model.nbody) if model.body_rootid[b] == model.body_rootid[shell]]
    total = float(sum(model.body_mass[b] for b in bodies))
    centre, rot = data.geom_xpos[geom], data.xmat[shell].reshape(3, 3)
    com = rot.T @ (sum(model.body_mass[b] * data.xipos[b] for b in bodies) / total - centre)
    return total, com


def com_offset_of(model: mujoco.MjModel) -> np.ndarray:
    """Where the robot's centre of mass of ``model`` lies from the sphere's centre, in the shell
    frame [m], read from MuJoCo's bodies (the truth an offset estimate is compared with)."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return _robot_com(model, data)[1]
