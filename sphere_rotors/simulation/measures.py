"""What a MuJoCo run is measured by, from MuJoCo's own bodies and contacts: the angular momentum
about the contact point, the per-sample realisability series (error to plan, slip, momentum drift,
realisability residual) and the friction demand of the floor contact.

The checks and gates of a run (:mod:`sphere_rotors.simulation.checks`) judge these measures.
State order (ϑ, ϕ, ψ, x, y); errors in ϑ and ψ are taken modulo 2π.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import mujoco
import numpy as np
from numpy.typing import NDArray
from scipy.integrate import cumulative_trapezoid

from ..planning.gravity_model import GravityModel
from ..planning.orientation import matrix_from_quaternion
from ..planning.params import RobotParams
from ..planning.state import wrapped_difference
from .playback import Playback
from .reports import RealisabilitySeries
from .robot import SimRobot

#: Samples of the angular momentum check (evenly spaced over the run, end included).
MOMENTUM_SAMPLES = 1500
#: |Jω| below this fraction of its maximum is not used to normalise the realisability residual.
RESIDUAL_FLOOR = 1e-2


def _subtree_states(
    robot: SimRobot, qpos: NDArray[np.float64], qvel: NDArray[np.float64]
) -> Iterator[tuple[int, mujoco.MjData]]:
    """(sample, data) with ``data`` at each sample's ``qpos``/``qvel`` and MuJoCo's subtree
    quantities computed (``mj_kinematics``, ``mj_comPos``, ``mj_comVel``, ``mj_subtreeVel``):
    the shell subtree's centre of mass, linear velocity and angular momentum."""
    model = robot.model
    data = mujoco.MjData(model)
    for i in range(qpos.shape[0]):
        data.qpos[:] = qpos[i]
        data.qvel[:] = qvel[i]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_comVel(model, data)
        mujoco.mj_subtreeVel(model, data)
        yield i, data


def momentum_about_contact(
    robot: SimRobot, qpos: NDArray[np.float64], qvel: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Total angular momentum (M, 3) of the shell subtree about the contact point on the floor,
    from ``mj_subtreeVel`` (``subtree_angmom`` about the subtree centre of mass, plus
    ``M (com − p) × v_com``). p is the centre's projection onto the floor plane z = 0."""
    shell = robot.shell_body
    mass = float(robot.model.body_subtreemass[shell])
    out, arm, linvel = (np.empty((qpos.shape[0], 3)) for _ in range(3))
    for i, data in _subtree_states(robot, qpos, qvel):
        p = data.xpos[shell].copy()
        p[2] = 0.0
        arm[i] = data.subtree_com[shell] - p
        linvel[i] = data.subtree_linvel[shell]
        out[i] = data.subtree_angmom[shell]
    # One cross product over the samples (the same per-row operations; per sample it took 0.1 ms).
    return out + mass * np.cross(arm, linvel)


def error_and_slip(
    playback: Playback, robot: SimRobot
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Measures (a) and (c) per sample: |MuJoCo − plan| (N, 5) (ϑ, ψ modulo 2π) and the
    horizontal speed of the contact point (N,) [m/s], ``v_c − ω × (ρ e_z)``. What the gates
    read; the momentum and the residual (:func:`realisability_series`) cost the most and are
    only checks."""
    return _error_and_slip(playback, *_shell_motion(playback, robot))


def _shell_motion(playback: Playback, robot: SimRobot) -> tuple[NDArray[np.float64], ...]:
    """The shell's rotation matrices (N, 3, 3), angular velocity in world axes (N, 3) and
    centre velocity (N, 3) at every sample, from MuJoCo's state."""
    v = robot.free_dof
    rot = matrix_from_quaternion(playback.trace.quat)
    w = np.einsum("nij,nj->ni", rot, playback.qvel[:, v + 3 : v + 6])
    return rot, w, playback.qvel[:, v : v + 3]


def _error_and_slip(
    playback: Playback, rot: NDArray[np.float64], w: NDArray[np.float64], vc: NDArray[np.float64]
) -> tuple[NDArray[np.float64], ...]:
    """:func:`error_and_slip` on the shell motion of :func:`_shell_motion`."""
    tr = playback.trace
    err = np.abs(wrapped_difference(tr.state, tr.planned))
    rho = tr.pos[:, 2]
    return err, np.hypot(vc[:, 0] - rho * w[:, 1], vc[:, 1] + rho * w[:, 0])


def realisability_series(
    playback: Playback,
    robot: SimRobot,
    *,
    params: RobotParams | None = None,
    momentum_samples: int = MOMENTUM_SAMPLES,
    gravity: GravityModel | None = None,
) -> RealisabilitySeries:
    """Per-sample measures (a), (c), (d), (e) of a playback with at least two samples.

    (d) is the change of the angular momentum L about the contact point, which is conserved on
    a balanced plant. On an unbalanced one, ``gravity`` (the gravity model at the plant's offset)
    gives its rate ``L̇ = m g e3 × r − m v_P × v_G`` on MuJoCo's own poses, shell rates and centre
    velocities (:meth:`~sphere_rotors.planning.gravity_model.GravityModel.momentum_rate`), and
    (d) is the change of L less that rate's impulse (trapezoidal over every sample).

    (e) is ``n3 · Jω / |Jω|``, ``J = diag(Jxx, Jxx, Jzz)``: with ``L = Jω + Jr h = 0`` and the
    rotors' ``h ⊥ n3``, the driftless model needs ``n3 · Jω = 0``. On an unbalanced plant the
    gravity model's momentum is not zero but ``L(t) = I_P ω + Jr h``, so its constraint is
    ``n3 · (I_P ω + Jr h − L(t)) = 0`` (the rotors cannot supply an n3 momentum either), with
    L(t) = L(0) + ∫ L̇ dt as in (d): MuJoCo's L(0), the same impulse. (e) is that n3 component,
    the model's momentum on MuJoCo's poses, shell rates and rotor speeds less its prediction,
    over ``|I_P ω|``. It is the balanced formula at d = 0 and L = 0 (``I_P = J``), and it reads
    the model's inertia ``I_P`` where (d) reads MuJoCo's bodies. Checking ``ω = I_P⁻¹ (L − Jr h)``
    instead would compare all three components, which is check (b)'s work.
    """
    tr = playback.trace
    p = robot.params if params is None else params
    n = len(tr)
    rot, w_world, vc = _shell_motion(playback, robot)  # computed once for (a), (c)-(e)
    err, slip = _error_and_slip(playback, rot, w_world, vc)

    # (d) angular momentum about the contact point, from MuJoCo's own bodies.
    idx = np.unique(np.linspace(0, n - 1, min(n, momentum_samples)).round().astype(int))
    L = momentum_about_contact(robot, playback.qpos[idx], playback.qvel[idx])
    h = tr.rotor_speed[:, 0, None] * rot[:, :, 0] + tr.rotor_speed[:, 1, None] * rot[:, :, 1]
    scale = float(robot.physical.Jr * np.linalg.norm(h, axis=1).max())
    change = L - L[0]
    if gravity is not None:  # less the impulse of the model's torque on MuJoCo's states
        vp = vc * np.array([1.0, 1.0, 0.0])  # P, the centre's projection, moves horizontally
        rate = gravity.momentum_rate(rot, w_world, contact_velocity=vp)
        impulse = cumulative_trapezoid(rate, np.asarray(tr.t), axis=0, initial=0.0)
        change = change - impulse[idx]
    drift = np.linalg.norm(change, axis=1) / scale if scale > 0 else np.zeros(idx.size)

    # (e) realisability n3 · Jω / |Jω| with J = diag(Jxx, Jxx, Jzz) about the contact point.
    if gravity is None:
        jw = w_world * np.array([1.0, 1.0, 1.0 / p.k if p.k else 0.0])
        n3_part = np.einsum("ni,ni->n", rot[:, :, 2], jw)
    else:  # n3 · (I_P ω + Jr h − L(0) − ∫ L̇ dt) / |I_P ω|, all over Jxx (the docstring)
        jw = np.einsum("nij,nj->ni", gravity.inertia(rot), w_world) / gravity.Jxx
        unmet = gravity.momentum(rot, w_world, tr.rotor_speed) - L[0] - impulse
        n3_part = np.einsum("ni,ni->n", rot[:, :, 2], unmet) / gravity.Jxx
    norm = np.linalg.norm(jw, axis=1)
    mask = norm > RESIDUAL_FLOOR * norm.max() if norm.max() > 0 else np.zeros(n, bool)
    resid = np.abs(n3_part)[mask] / norm[mask]
    return RealisabilitySeries(
        t=np.asarray(tr.t), error_to_plan=err, slip_speed=slip, momentum_t=np.asarray(tr.t)[idx],
        momentum_drift=drift, momentum_scale=scale, residual_t=np.asarray(tr.t)[mask],
        residual=resid,
    )  # fmt: skip


def measured_friction_demand(
    playback: Playback, robot: SimRobot
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Horizontal over normal contact force on the shell, measured from MuJoCo's motion (f).

    The external forces on the shell subtree are the floor contact, gravity and a push's
    horizontal force ``P`` (``playback.push_force``), so the contact force over a step is
    ``M (Δv_com / Δt − g) − P``; with ``g`` vertical the ratio is
    ``|Δv_h − P Δt / M| / (|g| Δt + Δv_z)`` (without a push, mass-free). ``v_com`` is the
    shell's free-joint velocity when the subtree's centre of mass is the shell's origin
    (``com_offset`` 0), else from ``mj_subtreeVel``. With MuJoCo's RK4 the velocity change over
    a step is the step's mean acceleration, so this is the mean contact force of each step.
    Cross-checked against ``mj_contactForce`` in the tests.

    Returns the step start times (N − 1,) and the ratios (N − 1,).
    """
    tr = playback.trace
    if len(tr) < 2:
        return np.zeros(0), np.zeros(0)
    model, mp = robot.model, robot.physical
    v = robot.free_dof
    if mp.com_offset <= 1e-12 * mp.R:
        vel = playback.qvel[:, v : v + 3]
    else:
        shell = robot.shell_body
        vel = np.empty((len(tr), 3))
        for i, data in _subtree_states(robot, playback.qpos[: len(tr)], playback.qvel):
            vel[i] = data.subtree_linvel[shell]
    dv = np.diff(vel, axis=0)
    dt = np.diff(np.asarray(tr.t))
    push = np.asarray(playback.push_force)
    if push.size:  # the push's share of the momentum change is not the floor's
        mass = float(model.body_subtreemass[robot.shell_body])
        m = min(len(push), len(dv))
        dv[:m, :2] -= push[:m] * dt[:m, None] / mass
    normal = robot.gravity * dt + dv[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(normal > 0, np.hypot(dv[:, 0], dv[:, 1]) / normal, np.inf)
    return np.asarray(tr.t)[:-1], ratio


def contact_friction_ratio(robot: SimRobot, data: mujoco.MjData) -> float:
    """Horizontal over normal force of the shell-floor contacts at ``data``'s current solve
    (``mj_contactForce``, after ``mj_forward`` or ``mj_step``); NaN without contact."""
    model = robot.model
    shell = robot.shell_geom
    total = np.zeros(3)
    f6 = np.zeros(6)
    for i in range(data.ncon):
        con = data.contact[i]
        if shell not in (con.geom1, con.geom2):
            continue
        mujoco.mj_contactForce(model, data, i, f6)
        frame = np.asarray(con.frame).reshape(3, 3)  # rows: normal, tangents (world)
        world = frame.T @ f6[:3]
        total += world if con.geom2 == shell else -world  # the force on the shell
    return float(np.hypot(total[0], total[1]) / total[2]) if total[2] > 0 else math.nan
