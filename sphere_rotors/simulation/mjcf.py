"""The MuJoCo model of the robot: load it, vary k, c, R, friction μ and actuator, read parameters."""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

from ..planning.params import THIN_SHELL_K, RobotParams
from .actuators import ACTUATOR_TYPES

#: Folder of the model (``<robot>.xml`` plus ``scene.xml``), shipped inside the package: the
#: repository's top-level ``models/`` is linked into it as ``sphere_rotors/models``, and wheels
#: carry a copy (package data), so it is found the same way in a checkout and in an install.
MODEL_DIR: Path = Path(
    str(resources.files("sphere_rotors.simulation") / "models" / "sphere_rotors")
)
#: The robot alone.
ROBOT_XML: Path = MODEL_DIR / "sphere_rotors.xml"
#: The robot on a floor, with light, camera and an offscreen buffer of 1280x720.
SCENE_XML: Path = MODEL_DIR / "scene.xml"

SHELL_BODY = "shell"
SHELL_GEOM = "shell_collision"
FLOOR_GEOM = "floor"
FREE_JOINT = "root"
#: Rotor bodies (and their hinge joints, which carry the same names) per pair; ``a`` is the one
#: that represents the pair in :func:`rotor_qpos_adr` and :func:`rotor_dof_adr`.
ROTOR_BODIES: dict[str, tuple[str, str]] = {
    "x": ("rotor_x_a", "rotor_x_b"),
    "y": ("rotor_y_a", "rotor_y_b"),
}
ACTUATORS: tuple[str, str] = ("rotor_x_motor", "rotor_y_motor")

#: Servo bandwidth [rad/s] and damping ratio of the rotor actuators (model README step 8).
DEFAULT_BANDWIDTH = 300.0
DEFAULT_DAMPING_RATIO = 0.7
#: Actuator force limit as a fraction of the no-slip torque mu g Jxx / R (model README step 8).
FORCE_FRACTION = 0.5
#: The friction coefficient the actuators are sized for (the shipped model's μ = 1): the force
#: range is a property of the motors, so a variant's floor friction does not change it.
ACTUATOR_MU = 1.0
#: Integrated set-point range of ``intvelocity`` [rad]: 1e5 rad is 500 s at 200 rad/s.
ACT_RANGE = 1.0e5

_TOL = 1e-9
#: Smallest principal moment of a solved shell inertia, relative to J0.
_MIN_SHELL_INERTIA = 1e-3
#: Smallest rotor mass kept when rotor mass must move to the shell (large k).
_MIN_ROTOR_MASS_FRACTION = 1e-3
_SOURCES: weakref.WeakKeyDictionary[mujoco.MjSpec, str] = weakref.WeakKeyDictionary()


class ModelError(ValueError):
    """A model file does not load or compile, or a requested variant cannot be built."""


def load_spec(path: str | Path = SCENE_XML) -> mujoco.MjSpec:
    """Parse an MJCF file into an editable :class:`mujoco.MjSpec`.

    Raises
    ------
    ModelError
        If the file is missing or does not parse; the message names the file.
    """
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"model file not found: {path}")
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except Exception as exc:
        raise ModelError(f"cannot parse model file {path}: {exc}") from exc
    _SOURCES[spec] = str(path)
    return spec


def compile_model(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """Compile ``spec``; MuJoCo's errors are re-raised as :class:`ModelError` naming the file."""
    source = _SOURCES.get(spec, f"spec {spec.modelname!r}")
    try:
        return spec.compile()
    except Exception as exc:
        raise ModelError(f"cannot compile model {source}: {exc}") from exc


# ----------------------------------------------------------------------------------------------
# Parameters from a compiled model
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ModelParams:
    """Reduced-model quantities of a compiled model (SI units).

    Attributes
    ----------
    R : float
        Radius of the collision sphere [m] (geometric; the contact penetration is below 1e-6 m).
    M : float
        Total mass of the shell subtree [kg].
    Jzz : float
        Composite inertia about the centre with the rotors locked, ``trace / 3`` [kg m^2].
    Jxx : float
        ``Jzz + M R^2``, the same about a horizontal axis through the contact point.
    Jr : float
        Axial inertia of one rotor pair (both rotors added), about the hinge axes [kg m^2].
    k, c : float
        ``Jxx / Jzz`` and ``Jr / Jxx``, eqs. (9)-(10) of the paper.
    inertia_anisotropy : float
        ``max |J - Jzz 1| / Jzz`` over all entries of the composite inertia (shell frame).
    com_offset : float
        Distance of the subtree centre of mass from the sphere centre [m].
    physically_possible : bool
        True when every body's mass distribution can lie inside the sphere (see ``note``) and
        ``k >= 2.5``.
    note : str
        Why not, when ``physically_possible`` is False; otherwise ``"ok"``.
    """

    R: float
    M: float
    Jzz: float
    Jxx: float
    Jr: float
    k: float
    c: float
    inertia_anisotropy: float
    com_offset: float
    physically_possible: bool
    note: str

    def to_robot_params(self, lever: float | None = None) -> RobotParams:
        """The planner's parameters, with the physical quantities attached.

        Parameters
        ----------
        lever : float, optional
            Distance from the centre to the point where the simulator applies the rolling
            constraint [m]. MuJoCo's soft contact puts it half the penetration inside the sphere,
            so the shell rolls on that radius and its inertia about the contact point is
            ``Jzz + M lever^2``; R, Jxx, k and c are then taken about it. By default the
            geometric radius.
        """
        R = self.R if lever is None else lever
        Jxx = self.Jzz + self.M * R * R  # as in params_from_model: the same bits for lever=None
        source = (
            "mujoco model" if lever is None else "mujoco model, about its contact point at rest"
        )
        return RobotParams(
            R=R,
            k=Jxx / self.Jzz,
            c=self.Jr / Jxx,
            M=self.M,
            Jzz=self.Jzz,
            Jxx=Jxx,
            Jr=self.Jr,
            source=source,
        )


def _subtree(model: mujoco.MjModel, root: int) -> list[int]:
    bodies = []
    for b in range(model.nbody):
        a = b
        while a > 0 and a != root:
            a = int(model.body_parentid[a])
        if a == root:
            bodies.append(b)
    return bodies


def _world_inertia(model: mujoco.MjModel, data: mujoco.MjData, b: int) -> np.ndarray:
    rot = data.ximat[b].reshape(3, 3)
    return rot @ np.diag(model.body_inertia[b]) @ rot.T


def _composite(
    model: mujoco.MjModel, data: mujoco.MjData, bodies: list[int], centre: np.ndarray
) -> np.ndarray:
    """Inertia of ``bodies`` about ``centre`` in world axes (each body locked)."""
    total = np.zeros((3, 3))
    for b in bodies:
        r = data.xipos[b] - centre
        total += _world_inertia(model, data, b)
        total += model.body_mass[b] * (r @ r * np.eye(3) - np.outer(r, r))
    return total


def _realisability(
    model: mujoco.MjModel, data: mujoco.MjData, bodies: list[int], centre: np.ndarray, R: float
) -> list[str]:
    """Reasons why some body's mass cannot lie inside the ball of radius ``R``.

    A body of mass m with inertia I about its centre of mass p has the second moment
    S = tr(I)/2 1 - I + m p p^T about the centre; mass inside the ball needs S >= 0 (the triangle
    inequality of I) and tr S <= m R^2.
    """
    reasons = []
    for b in bodies:
        m = float(model.body_mass[b])
        inertia = model.body_inertia[b]
        name = model.body(b).name
        if np.any(inertia.sum() / 2 - inertia < -_TOL * max(inertia.sum(), 1.0)):
            reasons.append(f"{name}: inertia {inertia} violates the triangle inequality")
        r = data.xipos[b] - centre
        second = inertia.sum() / 2 + m * (r @ r)
        if second > m * R * R * (1 + _TOL):
            reasons.append(
                f"{name}: second moment {second:.6g} kg m^2 exceeds m R^2 = {m * R * R:.6g}"
                " (its mass would lie outside the sphere)"
            )
    return reasons


def params_from_model(model: mujoco.MjModel) -> ModelParams:
    """Compute the reduced-model parameters from a compiled model at ``qpos0``.

    The composite inertia is the sum over the shell subtree of each body's inertia rotated to the
    shell frame plus its parallel-axis term about the centre of the collision sphere. ``Jr`` is
    the axial inertia of each rotor about its hinge line (plus the joint armature), summed over
    a pair and averaged over the two pairs.
    """
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    shell = model.body(SHELL_BODY).id
    geom = model.geom(SHELL_GEOM).id
    R = float(model.geom_size[geom][0])
    centre = data.geom_xpos[geom].copy()
    bodies = _subtree(model, shell)
    M = float(sum(model.body_mass[b] for b in bodies))
    com = sum(model.body_mass[b] * data.xipos[b] for b in bodies) / M
    rot = data.xmat[shell].reshape(3, 3)
    J = rot.T @ _composite(model, data, bodies, centre) @ rot
    Jzz = float(np.trace(J) / 3)
    anisotropy = float(np.abs(J - Jzz * np.eye(3)).max() / Jzz)

    pair_inertia = []
    for names in ROTOR_BODIES.values():
        total = 0.0
        for name in names:
            b = model.body(name).id
            j = model.joint(name).id
            axis = data.xaxis[j]
            r = data.xipos[b] - data.xanchor[j]
            r_perp = r - (r @ axis) * axis
            total += float(axis @ _world_inertia(model, data, b) @ axis)
            total += float(model.body_mass[b] * (r_perp @ r_perp))
            total += float(model.dof_armature[model.jnt_dofadr[j]])
        pair_inertia.append(total)
    Jr = float(np.mean(pair_inertia))
    Jxx = Jzz + M * R * R
    k = Jxx / Jzz

    reasons = _realisability(model, data, bodies, centre, R)
    if k < THIN_SHELL_K - _TOL:
        reasons.append(f"k = {k:.6g} < {THIN_SHELL_K} (thin-shell limit)")
    if abs(pair_inertia[0] - pair_inertia[1]) > _TOL * Jr:
        reasons.append(f"rotor pairs differ: Jr = {pair_inertia[0]:.6g}, {pair_inertia[1]:.6g}")
    return ModelParams(
        R=R,
        M=M,
        Jzz=Jzz,
        Jxx=Jxx,
        Jr=Jr,
        k=k,
        c=Jr / Jxx,
        inertia_anisotropy=anisotropy,
        com_offset=float(np.linalg.norm(com - centre)),
        physically_possible=not reasons,
        note="; ".join(reasons) if reasons else "ok",
    )


# ----------------------------------------------------------------------------------------------
# Variants built in code
# ----------------------------------------------------------------------------------------------


def _check_positive(name: str, value: float | None) -> float | None:
    if value is None:
        return None
    v = float(value)
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return v


def _shell_subtree_spec(spec: mujoco.MjSpec) -> list[mujoco.MjsBody]:
    shell = spec.body(SHELL_BODY)
    return [shell, *shell.find_all(mujoco.mjtObj.mjOBJ_BODY)]


def full_inertia(inertia: np.ndarray) -> list[float]:
    """A symmetric 3×3 inertia as MjSpec's ``fullinertia`` (Ixx, Iyy, Izz, Ixy, Ixz, Iyz)."""
    i = inertia
    return [i[0, 0], i[1, 1], i[2, 2], i[0, 1], i[0, 2], i[1, 2]]


def body_inertia_matrix(model: mujoco.MjModel, b: int) -> np.ndarray:
    """Inertia of body ``b`` about its centre of mass, in its body frame."""
    flat = np.zeros(9)
    mujoco.mju_quat2Mat(flat, model.body_iquat[b])
    rot = flat.reshape(3, 3)
    return rot @ np.diag(model.body_inertia[b]) @ rot.T


def _scale(spec: mujoco.MjSpec, s: float) -> None:
    """Scale the robot's geometry by ``s`` at constant masses (inertias by ``s^2``)."""
    for body in _shell_subtree_spec(spec):
        body.explicitinertial = True
        full = np.asarray(body.fullinertia)
        if not np.isnan(full[0]):
            body.fullinertia = list(full * s * s)
        else:
            body.inertia = list(np.asarray(body.inertia) * s * s)
        body.ipos = list(np.asarray(body.ipos) * s)
        if body.name != SHELL_BODY:
            body.pos = list(np.asarray(body.pos) * s)
        for geom in body.geoms:
            geom.pos = list(np.asarray(geom.pos) * s)
            geom.size = list(np.asarray(geom.size) * s)
        for site in body.sites:
            site.pos = list(np.asarray(site.pos) * s)
    shell = spec.body(SHELL_BODY)
    shell.pos = [shell.pos[0], shell.pos[1], shell.pos[2] * s]
    for key in spec.keys:
        qpos = np.asarray(key.qpos)
        if qpos.size:
            qpos[2] *= s
            key.qpos = list(qpos)


@dataclass(frozen=True)
class _Rotor:
    """One rotor of the compiled base model: what the inertia solve needs (model README step 14)."""

    name: str
    xmat: np.ndarray  # body frame in world axes
    xipos: np.ndarray  # centre of mass, world
    mass: float
    inertia: np.ndarray  # about the COM, body frame
    axis: np.ndarray  # hinge axis, body frame (unit)
    armature: float


def _rotors(model: mujoco.MjModel, data: mujoco.MjData) -> list[_Rotor]:
    out = []
    for names in ROTOR_BODIES.values():
        for name in names:
            b, j = model.body(name).id, model.joint(name).id
            out.append(
                _Rotor(
                    name=name, xmat=data.xmat[b].reshape(3, 3).copy(), xipos=data.xipos[b].copy(),
                    mass=float(model.body_mass[b]), inertia=body_inertia_matrix(model, b),
                    axis=model.jnt_axis[j] / np.linalg.norm(model.jnt_axis[j]),
                    armature=float(model.dof_armature[model.jnt_dofadr[j]]),
                )
            )  # fmt: skip
    return out


def _rotor_inertias(
    rotors: list[_Rotor], axial: float | None, fraction: float
) -> list[tuple[float, np.ndarray]]:
    """Mass and inertia (COM, body frame) of every rotor with axial inertia ``axial`` (or kept)
    and mass ``fraction`` of the model's. A rotor's inertia is split as axial A plus transverse
    ``A/2 + e``; ``e`` (the rim's width term) scales with the mass."""
    out = []
    for r in rotors:
        proj = np.outer(r.axis, r.axis)
        a_old = float(r.axis @ r.inertia @ r.axis)
        transverse = float(np.trace(r.inertia) - a_old) / 2.0
        a_new = a_old if axial is None else axial
        width = (transverse - a_old / 2.0) * fraction
        out.append((r.mass * fraction, a_new * proj + (a_new / 2.0 + width) * (np.eye(3) - proj)))
    return out


def _shell_solution(
    shell: tuple[np.ndarray, np.ndarray, float],
    rotors: list[_Rotor],
    new: list[tuple[float, np.ndarray]],
    J0: float,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Shell inertia (about its COM, shell frame), COM and mass that make the composite
    ``J0 1`` with the COM at the centre, given the rotors' new masses and inertias."""
    centre, rot, shell_mass = shell
    m_shell = shell_mass + sum(r.mass - m for r, (m, _) in zip(rotors, new, strict=True))
    first, rotor_part = np.zeros(3), np.zeros((3, 3))
    for r, (m, inertia) in zip(rotors, new, strict=True):
        d = r.xipos - centre
        first += m * d
        rotor_part += r.xmat @ inertia @ r.xmat.T + m * (d @ d * np.eye(3) - np.outer(d, d))
    ipos = rot.T @ (-first / m_shell)
    rotor_part = rot.T @ rotor_part @ rot
    # J0 1 - rotors - m_shell (|p|^2 1 - p p^T): the shell's own inertia about its COM p.
    inertia = (
        J0 * np.eye(3) - rotor_part - m_shell * (ipos @ ipos * np.eye(3) - np.outer(ipos, ipos))
    )
    return inertia, ipos, m_shell


def _valid_inertia(inertia: np.ndarray, scale: float) -> bool:
    eig = np.linalg.eigvalsh(inertia)
    return bool(eig[0] > _MIN_SHELL_INERTIA * scale and eig[0] + eig[1] >= eig[2] * (1 + 1e-9))


def _set_inertias(
    spec: mujoco.MjSpec, base: mujoco.MjModel, k: float | None, c: float | None
) -> tuple[float, float]:
    """Solve the shell and rotor inertias for the requested k and/or c (model README step 14).

    Total mass, rotor positions and the rotors' width term are kept; with ``c`` the rotors' axial
    inertia is set. The shell's inertia and COM absorb the rest, so the composite stays isotropic
    with the COM at the centre. When the rotors alone exceed the requested ``J0`` (large k), rotor
    mass (not axial inertia) is moved to the shell's centre, as little as needed. Everything is
    solved in closed form from the compiled ``base`` (no further compile).

    Returns
    -------
    (Jxx, Jr) : tuple of float
        The variant's inertia about a horizontal axis through the contact point and the axial
        inertia of one rotor pair, for the actuator gains.
    """
    current = params_from_model(base)
    R, M = current.R, current.M
    J0 = current.Jzz if k is None else M * R * R / (k - 1.0)
    axial = None if c is None else c * (J0 + M * R * R) / 2.0
    data = mujoco.MjData(base)
    mujoco.mj_forward(base, data)
    sb = base.body(SHELL_BODY).id
    shell = (data.xpos[sb].copy(), data.xmat[sb].reshape(3, 3).copy(), float(base.body_mass[sb]))
    rotors = _rotors(base, data)

    def attempt(fraction: float) -> tuple[list, tuple, bool]:
        new = _rotor_inertias(rotors, axial, fraction)
        solution = _shell_solution(shell, rotors, new, J0)
        return new, solution, _valid_inertia(solution[0], J0)

    fraction = 1.0
    if not attempt(fraction)[2]:
        lo, hi = _MIN_ROTOR_MASS_FRACTION, 1.0
        if not attempt(lo)[2]:
            raise ModelError(
                f"k = {k}, c = {c}: even massless rotors leave no valid shell inertia"
                f" (J0 = {J0:.6g} kg m^2 is below the rotors' axial inertia terms)"
            )
        for _ in range(30):  # 1e-9 of the rotor mass
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if attempt(mid)[2] else (lo, mid)
        fraction = lo
    new, (inertia, ipos, m_shell), _ = attempt(fraction)
    for r, (mass, rotor_inertia) in zip(rotors, new, strict=True):
        body = spec.body(r.name)
        body.explicitinertial = True
        body.mass = mass
        body.iquat = [1.0, 0.0, 0.0, 0.0]
        body.inertia = [0.0, 0.0, 0.0]
        body.fullinertia = full_inertia(rotor_inertia)
    body = spec.body(SHELL_BODY)
    body.explicitinertial = True
    body.mass = m_shell
    body.ipos = list(ipos)
    body.iquat = [1.0, 0.0, 0.0, 0.0]
    body.inertia = [0.0, 0.0, 0.0]
    body.fullinertia = full_inertia(inertia)
    # Jr of a pair: both rotors' axial inertias (their COMs lie on the hinge line) and armatures.
    axial_of = [
        float(r.axis @ ri @ r.axis) + r.armature for r, (_, ri) in zip(rotors, new, strict=True)
    ]
    pairs = [sum(axial_of[i : i + 2]) for i in range(0, len(axial_of), 2)]
    return J0 + M * R * R, float(np.mean(pairs))


def _set_actuators(
    spec: mujoco.MjSpec,
    actuator: str,
    inertia: tuple[float, float, float],
    mu: float,
    bandwidth: float,
    damping_ratio: float,
) -> None:
    """Rotor servo gains and the torque limit (model README step 8) from ``(Jxx, Jr, R)`` and the
    friction coefficient the motors are sized for."""
    Jxx, Jr, R = inertia
    gravity = float(np.linalg.norm(spec.option.gravity))
    limit = FORCE_FRACTION * mu * gravity * Jxx / R
    for name in ACTUATORS:
        act = spec.actuator(name)
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-limit, limit]
        if actuator == "intvelocity":
            act.set_to_intvelocity(kp=Jr * bandwidth**2, kv=2.0 * damping_ratio * bandwidth * Jr)
            act.actlimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.actrange = [-ACT_RANGE, ACT_RANGE]
        else:
            act.set_to_velocity(kv=Jr * bandwidth)
            act.actlimited = mujoco.mjtLimited.mjLIMITED_FALSE
            act.actrange = [0.0, 0.0]
    na = len(ACTUATORS) if actuator == "intvelocity" else 0
    for key in spec.keys:
        key.act = [0.0] * na


def robot_spec(
    *,
    k: float | None = None,
    c: float | None = None,
    R: float | None = None,
    mu: float | None = None,
    actuator: str = "intvelocity",
    bandwidth: float = DEFAULT_BANDWIDTH,
    damping_ratio: float = DEFAULT_DAMPING_RATIO,
    path: str | Path = SCENE_XML,
) -> mujoco.MjSpec:
    """The scene with the robot, edited in code to the requested parameters.

    Parameters
    ----------
    k : float, optional
        Inertia ratio ``Jxx / Jzz``; must exceed 1. Below the realisable bound the model still
        builds, and :func:`params_from_model` reports ``physically_possible=False``.
    c : float, optional
        Rotor ratio ``Jr / Jxx`` (after ``k`` is applied).
    R : float, optional
        Sphere radius [m]; the geometry scales at constant masses, so k and c are kept.
    mu : float, optional
        Sliding friction coefficient μ of the shell-floor contact (the floor's only: the actuators'
        force range stays the one of the μ = 1 model, :data:`ACTUATOR_MU`).
    actuator : {"intvelocity", "velocity"}
        ``intvelocity``: ``kp = Jr w^2``, ``kv = 2 zeta w Jr`` on the integrated command;
        ``velocity``: ``kv = Jr w``. ``ctrl`` is the pair speed relative to the shell [rad/s].
    bandwidth, damping_ratio : float
        ``w`` [rad/s] and ``zeta`` of the gains above.
    path : path-like
        The scene file to start from.
    """
    k = _check_positive("k", k)
    c = _check_positive("c", c)
    R = _check_positive("R", R)
    mu = _check_positive("mu", mu)
    bandwidth = float(_check_positive("bandwidth", bandwidth) or 0.0)
    damping_ratio = float(_check_positive("damping_ratio", damping_ratio) or 0.0)
    if k is not None and k <= 1.0:
        raise ValueError(f"k must be greater than 1, got {k}")
    if actuator not in ACTUATOR_TYPES:
        raise ValueError(f"actuator must be one of {ACTUATOR_TYPES}, got {actuator!r}")
    spec = load_spec(path)
    if R is not None:
        current = float(spec.geom(SHELL_GEOM).size[0])
        _scale(spec, R / current)
    if mu is not None:
        for name in (SHELL_GEOM, FLOOR_GEOM):
            geom = spec.geom(name)
            if geom is not None:
                geom.friction = [mu, geom.friction[1], geom.friction[2]]
    # The one compile of the editing: inertias and gains are solved from it in closed form.
    base = compile_model(spec)
    radius = float(spec.geom(SHELL_GEOM).size[0])
    if k is not None or c is not None:
        Jxx, Jr = _set_inertias(spec, base, k, c)
    else:
        base_params = params_from_model(base)
        Jxx, Jr = base_params.Jxx, base_params.Jr
    _set_actuators(spec, actuator, (Jxx, Jr, radius), ACTUATOR_MU, bandwidth, damping_ratio)
    return spec
