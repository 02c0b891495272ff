"""Checks of one MuJoCo run: plan vs MuJoCo, reduced model vs MuJoCo, slip, momentum, realisability.

The reports they give, :class:`~sphere_rotors.simulation.reports.CheckReport` and
:class:`~sphere_rotors.simulation.reports.GateReport`, are declared in
:mod:`sphere_rotors.simulation.reports` (MuJoCo-free) and exported here too.

State order (ϑ, ϕ, ψ, x, y); errors in ϑ and ψ are taken modulo 2π.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from numpy.typing import NDArray

from ..planning.orientation import contact_angles_from_quaternion, matrix_from_quaternion
from ..planning.params import RobotParams
from ..planning.state import (
    STATE_SYMBOLS,
    error_scale,
    in_radii,
    unwrap_angles,
    wrapped_difference,
)
from .playback import Playback
from .reports import CheckReport, GateReport, RealisabilitySeries
from .robot import SimRobot
from .settings import GateOptions, SimulationSettings

#: Samples of the angular momentum check (evenly spaced over the run, end included).
MOMENTUM_SAMPLES = 1500
#: |Jω| below this fraction of its maximum is not used to normalise the realisability residual.
RESIDUAL_FLOOR = 1e-2
#: The bars of the checks and of the gates (:func:`gate_run`), declared with the settings:
#: |MuJoCo − plan| at the end and the reduced model's fidelity over the run, |MuJoCo − plan| at
#: every sample, the slip speed of the contact point [m/s] and the measured friction demand as a
#: fraction of μ (MuJoCo's contact force lies in its cone by construction, so a demand beyond μ
#: shows as the ratio pinned at μ and as slip: the gate sits below μ), and the measured rotor
#: actuator force as a fraction of forcerange (at 1 the actuator is clamped: saturated), and the
#: largest LQR correction of a tracked run [rad/s].
TOLERANCE = SimulationSettings.tolerance
FIDELITY_TOLERANCE = SimulationSettings.fidelity_tolerance
RUN_TOLERANCE = SimulationSettings.run_tolerance
SLIP_TOLERANCE = SimulationSettings.slip_tolerance
FRICTION_GATE = SimulationSettings.friction_gate
FORCE_GATE = SimulationSettings.force_gate
CORRECTION_GATE = SimulationSettings.correction_gate


# ----------------------------------------------------------------------------------------------
# (b) the reduced model driven by measured rotor increments


def _qmul_rotvec(rx: float, ry: float, rz: float, q: tuple) -> tuple:
    """exp(rotation vector r) ⊗ q for a (w, x, y, z) quaternion q (world-frame rotation)."""
    a = math.sqrt(rx * rx + ry * ry + rz * rz)
    if a < 1e-12:
        cw, s = 1.0, 0.5
    else:
        cw, s = math.cos(0.5 * a), math.sin(0.5 * a) / a
    bx, by, bz = s * rx, s * ry, s * rz
    w, x, y, z = q
    return (
        cw * w - bx * x - by * y - bz * z,
        cw * x + bx * w + by * z - bz * y,
        cw * y - bx * z + by * w + bz * x,
        cw * z + bx * y - by * x + bz * w,
    )


def integrate_reduced(
    quat0: NDArray[np.float64],
    xy0: NDArray[np.float64],
    dq: NDArray[np.float64],
    params: RobotParams,
    *,
    speeds: NDArray[np.float64] | None = None,
    dt: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    r"""Integrate the chart-free reduced model over rotor angle increments ``dq`` (N, 2).

    Without ``speeds``: explicit midpoint on the increments (second order),

    .. math:: R_{n+1} = \exp(Ω(φ_n)) R_n, \quad φ_n = −c\,\mathrm{diag}(1, 1, k)
              (Δq_1 n_1 + Δq_2 n_2)|_{R_{n+1/2}}, \quad Δ(x, y) = R (φ_y, −φ_x)

    with ``R_{n+1/2} = exp(Ω(φ_n^0 / 2)) R_n``. Its error grows with the rotation per step cubed
    times the number of steps (1e-2 m over a 100 m run at 6 m/s in 1 ms steps).

    With the rotor ``speeds`` (N + 1, 2) at the samples and the step lengths ``dt`` (N,): the rotor
    angles within a step are the cubic Hermite curve through the samples' angles and speeds (so
    its increment is ``dq`` exactly), and the model is integrated by classical Runge-Kutta
    (fourth order: ~1e-9 over the same run).

    Returns quaternions (N + 1, 4) in (w, x, y, z) order and centre positions (N + 1, 2).
    """
    c, k, radius = params.c, params.k, params.R
    n = dq.shape[0]
    quats = np.empty((n + 1, 4))
    xy = np.empty((n + 1, 2))
    q = tuple(float(v) for v in quat0 / np.linalg.norm(quat0))
    x, y = float(xy0[0]), float(xy0[1])
    quats[0], xy[0] = q, (x, y)
    d1s, d2s = dq[:, 0].tolist(), dq[:, 1].tolist()
    steps_ok = dt is not None and bool(np.all(np.asarray(dt) > 0) and np.all(np.isfinite(dt)))
    if speeds is not None and dt is not None and steps_ok:  # (a reset clock: the midpoint rule)
        v1s, v2s = speeds[:, 0].tolist(), speeds[:, 1].tolist()
        hs = np.asarray(dt, dtype=float).tolist()
        for i in range(n):
            h = hs[i]
            a1, a2, b1, b2 = v1s[i], v2s[i], v1s[i + 1], v2s[i + 1]
            # Hermite cubic: q̇ at the midpoint from the increment and the end speeds.
            m1 = 1.5 * d1s[i] / h - 0.25 * (a1 + b1)
            m2 = 1.5 * d2s[i] / h - 0.25 * (a2 + b2)
            q, dx, dy = _rk4_step(q, h, (a1, a2), (m1, m2), (b1, b2), c, k)
            x += radius * dx
            y += radius * dy
            quats[i + 1] = q
            xy[i + 1, 0], xy[i + 1, 1] = x, y
        return quats, xy
    for i in range(n):
        d1, d2 = d1s[i], d2s[i]
        phx, phy, phz = _phi(q, d1, d2, c, k)
        qm = _qmul_rotvec(0.5 * phx, 0.5 * phy, 0.5 * phz, q)
        phx, phy, phz = _phi(qm, d1, d2, c, k)
        q = _qmul_rotvec(phx, phy, phz, q)
        nq = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        q = (q[0] / nq, q[1] / nq, q[2] / nq, q[3] / nq)
        x += radius * phy
        y -= radius * phx
        quats[i + 1] = q
        xy[i + 1, 0], xy[i + 1, 1] = x, y
    return quats, xy


def _rate(
    w: float, x: float, y: float, z: float, d1: float, d2: float, c: float, k: float
) -> tuple[float, float, float, float, float, float]:
    """Quaternion derivative ½ (0, ω) q and (ω_y, −ω_x) for rotor speeds ``(d1, d2)`` at
    ``q = (w, x, y, z)`` (ω from the normalised q: a Runge-Kutta stage is off the unit sphere by
    O(h²), and the rotation's formula must not turn that into an error of the same order).
    Flat floats in and out: the checks take four of these per MuJoCo step."""
    nq = math.sqrt(w * w + x * x + y * y + z * z)
    wx, wy, wz = _phi((w / nq, x / nq, y / nq, z / nq), d1, d2, c, k)
    return (
        0.5 * (-wx * x - wy * y - wz * z),
        0.5 * (wx * w + wy * z - wz * y),
        0.5 * (-wx * z + wy * w + wz * x),
        0.5 * (wx * y - wy * x + wz * w),
        wy,
        -wx,
    )


def _rk4_step(q: tuple, h: float, v0: tuple, vm: tuple, v1: tuple, c: float, k: float) -> tuple:
    """One classical Runge-Kutta step of the quaternion and the centre (per unit radius)."""
    w, x, y, z = q
    hh = 0.5 * h
    a0, a1, a2, a3, x1, y1 = _rate(w, x, y, z, v0[0], v0[1], c, k)
    b0, b1, b2, b3, x2, y2 = _rate(w + hh * a0, x + hh * a1, y + hh * a2, z + hh * a3,
                                   vm[0], vm[1], c, k)  # fmt: skip
    e0, e1, e2, e3, x3, y3 = _rate(w + hh * b0, x + hh * b1, y + hh * b2, z + hh * b3,
                                   vm[0], vm[1], c, k)  # fmt: skip
    f0, f1, f2, f3, x4, y4 = _rate(w + h * e0, x + h * e1, y + h * e2, z + h * e3,
                                   v1[0], v1[1], c, k)  # fmt: skip
    h6 = h / 6
    n0 = w + h6 * (a0 + 2 * b0 + 2 * e0 + f0)
    n1 = x + h6 * (a1 + 2 * b1 + 2 * e1 + f1)
    n2 = y + h6 * (a2 + 2 * b2 + 2 * e2 + f2)
    n3 = z + h6 * (a3 + 2 * b3 + 2 * e3 + f3)
    nq = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3)
    return ((n0 / nq, n1 / nq, n2 / nq, n3 / nq), h6 * (x1 + 2 * x2 + 2 * x3 + x4),
            h6 * (y1 + 2 * y2 + 2 * y3 + y4))  # fmt: skip


def _phi(q: tuple, d1: float, d2: float, c: float, k: float) -> tuple[float, float, float]:
    w, x, y, z = q
    # n1 and n2: first two columns of the rotation matrix of q.
    hx = d1 * (1 - 2 * (y * y + z * z)) + d2 * 2 * (x * y - w * z)
    hy = d1 * 2 * (x * y + w * z) + d2 * (1 - 2 * (x * x + z * z))
    hz = d1 * 2 * (x * z - w * y) + d2 * 2 * (y * z + w * x)
    return -c * hx, -c * hy, -c * k * hz


# ----------------------------------------------------------------------------------------------
# (d) angular momentum about the contact point from MuJoCo's bodies


def momentum_about_contact(
    robot: SimRobot, qpos: NDArray[np.float64], qvel: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Total angular momentum (M, 3) of the shell subtree about the contact point on the floor,
    from ``mj_subtreeVel`` (``subtree_angmom`` about the subtree centre of mass, plus
    ``M (com − p) × v_com``). p is the centre's projection onto the floor plane z = 0."""
    model = robot.model
    data = mujoco.MjData(model)
    shell = robot.shell_body
    mass = float(model.body_subtreemass[shell])
    out, arm, linvel = (np.empty((qpos.shape[0], 3)) for _ in range(3))
    for i in range(qpos.shape[0]):
        data.qpos[:] = qpos[i]
        data.qvel[:] = qvel[i]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_comVel(model, data)
        mujoco.mj_subtreeVel(model, data)
        p = data.xpos[shell].copy()
        p[2] = 0.0
        arm[i] = data.subtree_com[shell] - p
        linvel[i] = data.subtree_linvel[shell]
        out[i] = data.subtree_angmom[shell]
    # One cross product over the samples (the same per-row operations; per sample it took 0.1 ms).
    return out + mass * np.cross(arm, linvel)


# ----------------------------------------------------------------------------------------------
# The report


def realisability_series(
    playback: Playback,
    robot: SimRobot,
    *,
    params: RobotParams | None = None,
    momentum_samples: int = MOMENTUM_SAMPLES,
) -> RealisabilitySeries:
    """Per-sample measures (a), (c), (d), (e) of a playback with at least two samples."""
    tr = playback.trace
    p = robot.params if params is None else params
    n = len(tr)
    err = np.abs(wrapped_difference(tr.state, tr.planned))

    # (c) slip of the contact point: v_c − ω × (ρ e_z), horizontal part.
    v = robot.free_dof
    rot = matrix_from_quaternion(tr.quat)
    w_world = np.einsum("nij,nj->ni", rot, playback.qvel[:, v + 3 : v + 6])
    vc = playback.qvel[:, v : v + 3]
    rho = tr.pos[:, 2]
    slip = np.hypot(vc[:, 0] - rho * w_world[:, 1], vc[:, 1] + rho * w_world[:, 0])

    # (d) angular momentum about the contact point, from MuJoCo's own bodies.
    idx = np.unique(np.linspace(0, n - 1, min(n, momentum_samples)).round().astype(int))
    L = momentum_about_contact(robot, playback.qpos[idx], playback.qvel[idx])
    h = tr.rotor_speed[:, 0, None] * rot[:, :, 0] + tr.rotor_speed[:, 1, None] * rot[:, :, 1]
    scale = float(robot.physical.Jr * np.linalg.norm(h, axis=1).max())
    drift = np.linalg.norm(L - L[0], axis=1) / scale if scale > 0 else np.zeros(idx.size)

    # (e) realisability n3 · Jω / |Jω| with J = diag(Jxx, Jxx, Jzz) about the contact point.
    jw = w_world * np.array([1.0, 1.0, 1.0 / p.k if p.k else 0.0])
    norm = np.linalg.norm(jw, axis=1)
    mask = norm > RESIDUAL_FLOOR * norm.max() if norm.max() > 0 else np.zeros(n, bool)
    resid = np.abs(np.einsum("ni,ni->n", rot[:, :, 2], jw))[mask] / norm[mask]
    return RealisabilitySeries(
        t=np.asarray(tr.t), error_to_plan=err, slip_speed=slip, momentum_t=np.asarray(tr.t)[idx],
        momentum_drift=drift, momentum_scale=scale, residual_t=np.asarray(tr.t)[mask],
        residual=resid,
    )  # fmt: skip


def check_run(
    playback: Playback,
    robot: SimRobot,
    gates: GateOptions | None = None,
    *,
    params: RobotParams | None = None,
    momentum_samples: int = MOMENTUM_SAMPLES,
) -> CheckReport:
    """Run checks (a)-(g) on a playback and its gates (:func:`gate_run`).

    Parameters
    ----------
    playback : Playback
    robot : SimRobot
        The robot that was simulated.
    gates : GateOptions, optional
        The bars: ``tolerance`` of (a) at the end of the run, ``fidelity_tolerance`` of (b) over
        the run, and those of :func:`gate_run` (default: the defaults; a scenario's are
        ``GateOptions.of(scenario.simulation)``).
    params : RobotParams, optional
        Reduced-model parameters for (b) and (e); by default the robot's own (``robot.params``).
    """
    bars = GateOptions() if gates is None else gates
    tolerance, fidelity_tolerance = bars.tolerance, bars.fidelity_tolerance
    tr = playback.trace
    p = robot.params if params is None else params
    reasons: list[str] = []
    if not playback.ok:
        reasons.append(f"playback {playback.status.value}: {playback.message}")
    n = len(tr)
    if n < 2:
        nan5 = (math.nan,) * 5
        return CheckReport(
            passed=False, reasons=tuple(reasons or ["no samples"]),
            brief=tuple(reasons or ["no samples"]), final_error=nan5,
            fidelity_error=nan5, slip_rms=math.nan, momentum_drift=math.nan,
            momentum_scale=math.nan, realisability_residual=math.nan, tolerance=tolerance,
            fidelity_tolerance=fidelity_tolerance, gates=gate_run(playback, robot, bars),
        )  # fmt: skip

    series = realisability_series(playback, robot, params=p, momentum_samples=momentum_samples)

    # (a) plan vs MuJoCo at the end (over the whole run: a gate).
    final_error = tuple(float(v) for v in series.error_to_plan[-1])

    # (b) reduced model driven by MuJoCo's rotor increments vs MuJoCo.
    dq = np.diff(tr.rotor_angle, axis=0)
    quats, xy = integrate_reduced(tr.quat[0], tr.pos[0, :2], dq, p, speeds=tr.rotor_speed,
                                  dt=np.diff(np.asarray(tr.t)))  # fmt: skip
    ang = unwrap_angles(contact_angles_from_quaternion(quats), reference=tr.state[0])
    red = np.concatenate([ang, xy], axis=1)
    fidelity_error = tuple(float(v) for v in np.abs(wrapped_difference(tr.state, red)).max(axis=0))

    drift = float(series.momentum_drift.max())
    scale = series.momentum_scale
    residual = float(series.residual.max()) if series.residual.size else 0.0

    names = STATE_SYMBOLS  # the tolerances are in radians and radii (state.error_scale)
    brief = list(reasons)
    failed = {}
    for label, errors, bar in (("final error to plan", final_error, tolerance),
                               ("model fidelity error", fidelity_error, fidelity_tolerance)):  # fmt: skip
        bad = [j for j, r in enumerate(in_radii(errors, p.R)) if not r <= bar]
        failed[label] = bool(bad)
        reasons += [f"{label} in {names[j]} {errors[j]:.3g} > {bar:g}" for j in bad]
        if bad:
            brief.append(f"{_worst(label, errors, bad)} > {bar:g}")
    gated = gate_run(playback, robot, bars, series=series)
    # Only the error to plan failed (at the end, during the run, or both): the run drifted off a
    # plan MuJoCo otherwise realises (a long straight roll is neutrally unstable).
    drift_only = (playback.ok and not failed["model fidelity error"]
                  and (gated.only_drifted or (gated.passed and failed["final error to plan"])))  # fmt: skip
    reasons.extend(gated.reasons)
    brief.extend(gated.brief)
    return CheckReport(
        passed=not reasons, reasons=tuple(reasons), brief=tuple(brief), final_error=final_error,
        fidelity_error=fidelity_error, slip_rms=float(np.sqrt(np.mean(series.slip_speed**2))),
        momentum_drift=drift, momentum_scale=scale, realisability_residual=residual,
        tolerance=tolerance, fidelity_tolerance=fidelity_tolerance, gates=gated, series=series,
        drift_only=drift_only,
    )  # fmt: skip


def _worst(label: str, errors: tuple[float, ...], bad: list[int]) -> str:
    """``"<label> <worst> in <coordinate>"``, with how many coordinates fail when several."""
    j = max(bad, key=lambda i: errors[i] if math.isfinite(errors[i]) else math.inf)
    more = f" (and {len(bad) - 1} more coordinates)" if len(bad) > 1 else ""
    return f"{label} {errors[j]:.3g} in {STATE_SYMBOLS[j]}{more}"


# ----------------------------------------------------------------------------------------------
# Gates: what a run must satisfy to pass, over the whole run.
#
# Momentum drift is not among them: the angular momentum about the contact point is conserved
# also while the shell slides (only the contact force acts there, and it passes through the
# contact point), so the drift checks MuJoCo's conservation law, not the rolling.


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
        data = mujoco.MjData(model)
        shell = robot.shell_body
        vel = np.empty((len(tr), 3))
        for i in range(len(tr)):
            data.qpos[:] = playback.qpos[i]
            data.qvel[:] = playback.qvel[i]
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            mujoco.mj_comVel(model, data)
            mujoco.mj_subtreeVel(model, data)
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


def gate_run(
    playback: Playback,
    robot: SimRobot,
    gates: GateOptions | None = None,
    *,
    series: RealisabilitySeries | None = None,
) -> GateReport:
    """A run passes only if, at every sample, the error to plan is within ``run_tolerance`` in
    every coordinate, the slip speed is below ``slip_tolerance`` [m/s], the friction demand
    measured in MuJoCo (:func:`measured_friction_demand`) is at most ``friction_gate · μ``, and
    the rotor actuators' force (MuJoCo's, every step: ``Playback.actuator_force``) is at most
    ``force_gate · forcerange`` (a saturated actuator does not apply what the plan needs). A
    tracked run (``Playback.correction``) also keeps its LQR correction within
    ``correction_gate`` [rad/s]: the feedback only takes out a drift, it does not make the
    plan. The bars are ``gates``' (:class:`~sphere_rotors.simulation.settings.GateOptions`,
    validated when made; default: the defaults); ``series``: the run's measures, if already
    computed (:func:`realisability_series`)."""
    bars = GateOptions() if gates is None else gates
    run_tolerance, slip_tolerance = bars.run_tolerance, bars.slip_tolerance
    friction_gate, force_gate = bars.friction_gate, bars.force_gate
    correction_gate = bars.correction_gate
    mu = robot.mu
    reasons: list[str] = []
    if len(playback.trace) < 2:
        nan5 = (math.nan,) * 5
        return GateReport(False, ("no samples",), nan5, math.nan, math.nan, math.nan, mu,
                          run_tolerance, slip_tolerance, friction_gate, force_gate,
                          brief=("no samples",), correction_gate=correction_gate)  # fmt: skip
    ser = realisability_series(playback, robot) if series is None else series
    err = ser.error_to_plan
    max_error = tuple(float(v) for v in err.max(axis=0))
    scale = error_scale(robot.params.R)  # run_tolerance is in radians and radii
    first: list[float] = []
    for j, name in enumerate(STATE_SYMBOLS):
        if not max_error[j] <= run_tolerance * scale[j]:
            i = int(np.argmax(~(err[:, j] <= run_tolerance * scale[j])))
            first.append(float(ser.t[i]))
            reasons.append(
                f"error to plan in {name} {max_error[j]:.3g} > run tolerance {run_tolerance:g}"
                f" during the run (first at t = {ser.t[i]:.3f} s)"
            )
    bad = [j for j in range(5) if not max_error[j] <= run_tolerance * scale[j]]
    brief = []
    if bad:
        brief.append(f"{_worst('error to plan during the run', max_error, bad)} > "
                     f"{run_tolerance:g}, from t = {min(first):.3f} s")  # fmt: skip
    slip = ser.slip_speed
    slip_max = float(slip.max())
    if not slip_max <= slip_tolerance:
        i = int(np.argmax(slip))
        reasons.append(
            f"slip {slip_max:.3g} m/s > {slip_tolerance:g} m/s (at t = {ser.t[i]:.3f} s)"
        )
    t, ratio = measured_friction_demand(playback, robot)
    i = int(np.argmax(ratio))
    fmax, ft = float(ratio[i]), float(t[i])
    if not fmax <= friction_gate * mu:
        reasons.append(
            f"friction demand measured in MuJoCo {fmax:.3g} > {friction_gate:g} μ = "
            f"{friction_gate * mu:.3g} (at t = {ft:.3f} s)"
        )
    peak = playback.actuator_peak
    if not peak <= force_gate:
        pair, i = _force_peak(playback)
        reasons.append(
            f"rotor pair {pair} actuator force {peak:.3g} × forcerange > {force_gate:g} "
            f"(at t = {ser.t[i]:.3f} s)"
        )
    correction = playback.correction
    cmax = math.nan
    if correction is not None:
        size = np.abs(correction).max(axis=1) if correction.size else np.zeros(1)
        i = int(np.argmax(size))
        cmax = float(size[i])
        if not cmax <= correction_gate:
            reasons.append(f"feedback correction {cmax:.3g} rad/s > {correction_gate:g} rad/s "
                           f"(at t = {ser.t[i]:.3f} s)")  # fmt: skip
    brief += reasons[len(bad) :]  # slip, friction, force, correction: one line each already
    return GateReport(
        passed=not reasons, reasons=tuple(reasons), max_error=max_error, slip_max=slip_max,
        friction_demand_max=fmax, friction_demand_t=ft, mu=mu, run_tolerance=run_tolerance,
        slip_tolerance=slip_tolerance, friction_gate=friction_gate, force_gate=force_gate,
        actuator_force_max=peak, brief=tuple(brief), drifted=len(bad),
        correction_gate=correction_gate, correction_max=cmax,
    )  # fmt: skip


def _force_peak(playback: Playback) -> tuple[str, int]:
    """Pair (x or y) and sample of the largest actuator force."""
    i, j = np.unravel_index(int(np.argmax(np.abs(playback.actuator_force))),
                            playback.actuator_force.shape)  # fmt: skip
    return "xy"[int(j)], int(i)
