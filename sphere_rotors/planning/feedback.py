"""Feedback around a plan: time-varying LQR on the chart-free linearisation of ẋ = H(x) q̇.

The reduced model (6)-(8) in its chart-free form (:func:`~sphere_rotors.planning.model.pose_derivative`):
``Ṙ = [ω]× R`` with ``ω = −c D (q̇1 n1 + q̇2 n2)``, ``D = diag(1, 1, k)`` (world axes, the inertia
about the contact point), and the centre velocity ``ṗ = R_s (ωy, −ωx)``. Along a plan
``(R_p(t), p_p(t), q̇_p(t))`` the error ``e = (η, δp)`` with ``R = exp([η]×) R_p`` (η a world
rotation vector: no chart, so no singular line) and ``δp = p − p_p`` obeys, to first order,

.. math:: \\dot η = (c D [h_p]_× + [ω_p]_×) η − c D N_p δq, \\qquad
          \\dot{δp} = R_s S (c D [h_p]_× η − c D N_p δq),

``h_p = q̇_{p1} n_1 + q̇_{p2} n_2``, ``N_p = [n_1 | n_2]``, ``S = ((0, 1, 0), (−1, 0, 0))``
(:func:`error_dynamics`, checked against finite differences of the nonlinear model in the tests).
The rotor-speed correction ``δq = −K(t) e`` minimises ``∫ eᵀQe + δqᵀRδq dt + e(T)ᵀQ_f e(T)``
(a discrete Riccati recursion on the control grid, :func:`tracking_gains`). Only the plan's
interface is used (``sample(t)``: states and rotor speeds), so any
:class:`~sphere_rotors.planning.plan.Plan` can be tracked. Nothing here touches MuJoCo
(:mod:`sphere_rotors.simulation.tracking` runs the loop).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from .motion_options import SOLVERS
from .orientation import orientation_matrix, quaternion_product
from .params import RobotParams
from .plan import Plan
from .schema import Options, option

_S = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class FeedbackOptions(Options):
    """The closed loop's options (the ``[feedback]`` table); used when ``[simulation]
    closed_loop = true``.

    Attributes
    ----------
    feedback : bool
        Time-varying LQR within every executed stretch; False re-plans only.
    control_period : float
        Time between two feedback updates (the correction is held in between) [s].
    angle_scale, heading_scale, position_scale : float
        Error scales of the LQR weights ``Q = diag(1/ε_a², 1/ε_a², 1/ε_h², 1/ε_p², 1/ε_p²)``
        (η_x, η_y tilt, η_z the rotation about the vertical, δx, δy) [rad, m].
    correction_scale : float
        Correction scale of ``R = 1/u² I`` [rad/s].
    terminal_weight : float
        ``Q_f = Q × this`` [s]: how hard the end of a stretch is pulled onto the plan.
    max_correction : float
        Largest |δq| of either pair [rad/s]; the command stays within the ctrlrange as well.
    correction_rate : float
        Largest rate of change of δq [rad/s²] (keeps the correction's torque and friction demand
        small against the margins the time plan leaves).
    tracking_tolerance : float
        Gate: largest error to the plan being tracked, every sample, every coordinate [rad, m].
    horizon : float
        Re-planning horizon: a stretch is the plan's next segments (at least one) up to this
        much plan time; the loop measures at its end, at rest, and re-plans when the measured
        state is off the plan [s].
    replan_tolerance : float
        Re-plan at the end of a stretch when the measured state is this far from the plan's
        (largest coordinate) [rad, m].
    initial_step : float
        The first plan moves ψ and x, y by at most this (a probe), before anything has been
        measured [rad, m].
    step_margin : float
        Fraction of ``tracking_tolerance`` the next stretch's expected deviation from its plan may
        use: the loop sizes its steps with the deviation per unit of planned motion it measured.
    settle_time : float
        Rest after every executed stretch; the estimate is averaged over its second half [s].
    correction_tol : float
        The planner's ``tol`` in the loop: at most this fraction of the goal tolerance.
    max_replans : int
        Largest number of plans in one closed-loop run (the ``stop`` loop).
    loop : str
        ``realtime``: the real-time controller (:mod:`sphere_rotors.control.realtime`: re-plans
        from the moving state at ``replan_period``, warm-started, each within ``budget``, its
        compute time charged as latency; LQR along the current plan); ``stop``: the
        stop-and-replan loop (every stretch timed from rest and followed by ``settle_time`` of
        rest; :func:`~sphere_rotors.simulation.closed_loop.steer_receding`).
    replan_period : float
        Time between two re-plans of the real-time loop [s].
    budget : float
        CPU seconds one re-plan may take (solve, exact plan, gains); its plan takes effect this
        long after its measurement, or not at all when it took longer (an overrun) [s].
    solver : str
        The re-plans' solver (:data:`~sphere_rotors.planning.motion_options.SOLVERS`).
    replan_intervals : int
        Collocation intervals of one re-plan.
    hold_time : float
        After a converged loop, the robot keeps station at the goal this long under the same
        faults (:mod:`~sphere_rotors.simulation.hold`); the verdict covers the hold [s].
    stall_plans : int
        The stop loop fails fast: it ends, failed, when this many plans of its final approach in
        a row began no nearer the goal than 0.9 × the best before them, or, in its receding
        phase, six times as many minimum-time plans brought neither the time to go below its best
        nor the error below 0.9 × its best ("the loop cycles or diverges";
        :func:`~sphere_rotors.simulation.stall.stalled`). 0: only ``max_replans`` ends
        it.
    momentum_gain : float
        The stop loop's momentum feedback: per update, this share of the difference between the
        measured momentum about the contact point (gyro and encoders) and the one the rotors
        hold is taken into the rotors (:class:`~sphere_rotors.simulation.tracking.LiveMomentum`;
        a CoM offset's torque, a push). 0 (the default): off, the momentum measured at each rest
        is held from the next stretch on; 0.1 is the measured setting (docs/guide/closed-loop.md).
    """

    feedback: bool = option(True, help="LQR feedback within every stretch")
    control_period: float = option(
        0.005, unit="s", ge=0.001, le=0.1, help="time between feedback updates"
    )
    angle_scale: float = option(0.1, unit="rad", ge=1e-6, le=10.0, help="LQR error scale, tilt")
    heading_scale: float = option(1.0, unit="rad", ge=1e-6, le=1e3, help="LQR error scale, heading")
    position_scale: float = option(0.1, unit="m", ge=1e-6, le=1e3, help="LQR error scale, position")
    correction_scale: float = option(
        10.0, unit="rad/s", ge=1e-3, le=1e3, help="LQR correction scale"
    )
    terminal_weight: float = option(
        1.0, unit="s", ge=0.0, le=1e3, help="end-of-stretch weight Q_f / Q"
    )
    max_correction: float = option(
        40.0, unit="rad/s", ge=0.0, le=1e3, help="largest rotor speed correction"
    )
    correction_rate: float = option(
        30.0, unit="rad/s²", ge=1e-3, le=1e5, help="largest correction rate"
    )
    tracking_tolerance: float = option(
        0.25, unit="rad, m", ge=1e-9, le=1e3, help="gate: error to the plan"
    )
    horizon: float = option(
        0.25, unit="s", ge=0.0, le=1e5, help="plan time of a stretch (≥ 1 segment)"
    )
    replan_tolerance: float = option(
        1e-3, unit="rad, m", ge=1e-9, le=1e3, help="re-plan when this far off"
    )
    initial_step: float = option(
        0.005, unit="rad, m", ge=1e-6, le=1e3, help="largest step of the first plan"
    )
    step_margin: float = option(0.5, ge=0.01, le=1.0, help="share of the tolerance a step may use")
    settle_time: float = option(0.1, unit="s", ge=0.0, le=10.0, help="rest after every stretch")
    correction_tol: float = option(0.5, ge=1e-3, le=1.0, help="planner tol / goal tolerance")
    max_replans: int = option(1000, ge=1, le=100_000, help="largest number of plans (stop loop)")
    stall_plans: int = option(10, ge=0, le=100_000,
                              help="end the stop loop after this many plans without progress "
                                   "(0: never)")  # fmt: skip
    loop: str = option("stop", choices=("stop", "realtime"),
                       help="the real-time controller, or the stop-and-replan loop")  # fmt: skip
    replan_period: float = option(0.1, unit="s", ge=0.01, le=10.0,
                                  help="time between re-plans (real-time loop)")  # fmt: skip
    budget: float = option(0.05, unit="CPU s", gt=0.0, le=60.0,
                           help="compute budget of one re-plan, charged as latency")  # fmt: skip
    solver: str = option("ipopt", choices=SOLVERS, help="the re-plans' solver")
    replan_intervals: int = option(24, ge=4, le=200, help="collocation intervals of a re-plan")
    replan_deviation: float = option(
        0.002, unit="rad, m", ge=0.0, le=1e3,
        help="re-plan when the mean error to the plan over a period exceeds this (0: always)",
    )  # fmt: skip
    adapt_model: bool = option(True, help="fit the planner's k and c to the motion (real-time)")
    compiled: bool = option(
        False, help="re-plans on machine code from the C compiler (first build 40-150 s)"
    )
    replan_iterations: int = option(
        10, ge=0, le=10_000,
        help="a re-plan's solver iterations (its budget, reproducible; 0: the measured CPU)",
    )  # fmt: skip
    hold_time: float = option(
        2.0, unit="s", ge=0.0, le=3600.0, help="station keeping at the goal after convergence"
    )
    momentum_gain: float = option(
        0.0, ge=0.0, le=1.0,
        help="share of the measured momentum error taken per update (stop loop; 0: off)",
    )  # fmt: skip

    def weights(self) -> tuple[NDArray[np.float64], ...]:
        """``Q`` (5, 5), ``R`` (2, 2) on δq, ``R_v`` (2, 2) on its rate, and the end weights
        ``Q_f`` (``Q`` × ``terminal_weight``) and ``R_f`` (``R`` × ``terminal_weight`` / control
        period: δq ends near zero)."""
        a, h, p = self.angle_scale**-2, self.heading_scale**-2, self.position_scale**-2
        q = np.diag([a, a, h, p, p])
        r = np.eye(2) * self.correction_scale**-2
        rv = np.eye(2) * self.correction_rate**-2
        return q, r, rv, q * self.terminal_weight, r * self.terminal_weight / self.control_period


def _skew(v: NDArray[np.float64]) -> NDArray[np.float64]:
    z = np.zeros(v.shape[:-1])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack([np.stack([z, -w, y], -1), np.stack([w, z, -x], -1),
                     np.stack([-y, x, z], -1)], -2)  # fmt: skip


def error_dynamics(
    rot: NDArray[np.float64], qdot: NDArray[np.float64], params: RobotParams
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``A`` (N, 5, 5) and ``B`` (N, 5, 2) of ``ė = A e + B δq`` about the poses ``rot``
    (N, 3, 3) driven by the rotor speeds ``qdot`` (N, 2); ``e = (η, δp)`` as in the module
    docstring, with the model (6)-(8) of ``params``."""
    c, k, radius = params.c, params.k, params.R
    d = np.array([1.0, 1.0, k])
    h = qdot[:, 0, None] * rot[:, :, 0] + qdot[:, 1, None] * rot[:, :, 1]
    cdh = c * d[:, None] * _skew(h)
    n = rot.shape[0]
    a = np.zeros((n, 5, 5))
    b = np.zeros((n, 5, 2))
    a[:, :3, :3] = cdh + _skew(-c * d * h)
    a[:, 3:, :3] = radius * _S @ cdh
    be = -c * d[:, None] * rot[:, :, :2]
    b[:, :3] = be
    b[:, 3:] = radius * _S @ be
    return a, b


@dataclass(frozen=True)
class Gains:
    """Feedback gains along a plan, one per control update.

    Attributes
    ----------
    period : float
        Time between updates [s]; gain ``j`` acts over ``[j period, (j + 1) period)``.
    K : (M, 2, 7)
        ``v = −K (e, δq)``: the rate of the correction.
    """

    period: float
    K: NDArray[np.float64] = field(repr=False)


def tracking_gains(
    plan: Plan, options: FeedbackOptions, duration: float, time_scale: float = 1.0
) -> Gains:
    """Time-varying LQR gains for tracking ``plan`` played at ``time_scale`` over real time
    ``[0, duration]`` (the plan and any rest after it).

    The correction δq is a state and its rate v the input, so that the design knows the rate
    limit and ends every stretch with δq back at zero: with ``z_j = (e_j, δq_{j−1})`` and the
    update ``δq_j = δq_{j−1} + h v_j`` held over the interval,

    .. math:: z_{j+1} = \\begin{pmatrix} A_d & B_d \\\\ 0 & I \\end{pmatrix} z_j
              + \\begin{pmatrix} h B_d \\\\ h I \\end{pmatrix} v_j,

    ``A_d = I + A h + (A h)²/2``, ``B_d = (I + A h/2) B h`` (second-order hold at the interval's
    midpoint). The cost is ``h (eᵀQe + δqᵀRδq + vᵀR_v v)`` per interval and ``eᵀQ_f e +
    δqᵀR_f δq`` at the end (:meth:`FeedbackOptions.weights`); the discrete Riccati recursion runs
    backwards on the control grid. The linearisation uses the plan's own parameters (the
    planner's model: the controller knows nothing better). ``v_j = −K_j z_j``.
    """
    h = options.control_period
    m = max(1, math.ceil(duration / h - 1e-9))
    s = plan.sample((np.arange(m) + 0.5) * h / time_scale)
    rot = orientation_matrix(s.state[:, 0], s.state[:, 1], s.state[:, 2])
    a, b = error_dynamics(rot, s.rotor_speeds / time_scale, plan.params)
    q, r, rv, qf, rf = options.weights()
    eye = np.eye(5)
    ad = eye + a * h + a @ a * (h * h / 2)
    bd = (eye + a * (h / 2)) @ b * h
    f = np.zeros((m, 7, 7))
    f[:, :5, :5], f[:, :5, 5:], f[:, 5:, 5:] = ad, bd, np.eye(2)
    g = np.concatenate([bd * h, np.broadcast_to(np.eye(2) * h, (m, 2, 2))], axis=1)
    qz = np.zeros((7, 7))
    qz[:5, :5], qz[5:, 5:] = q * h, r * h
    p = np.zeros((7, 7))
    p[:5, :5], p[5:, 5:] = qf, rf
    rh = rv * h
    gains = np.empty((m, 2, 7))
    for j in range(m - 1, -1, -1):
        gt_p = g[j].T @ p
        kj = np.linalg.solve(rh + gt_p @ g[j], gt_p @ f[j])
        p = qz + f[j].T @ p @ (f[j] - g[j] @ kj)
        p = 0.5 * (p + p.T)
        gains[j] = kj
    return Gains(period=h, K=gains)


def reference_poses(states: NDArray[np.float64]) -> NDArray[np.float64]:
    """Quaternions (N, 4), (w, x, y, z), of planned states (N, 5), for :func:`pose_error`."""
    rot = orientation_matrix(states[:, 0], states[:, 1], states[:, 2])
    xyzw = Rotation.from_matrix(rot).as_quat()
    return np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)


def pose_error(
    quat: tuple[float, ...] | NDArray[np.float64],
    x: float,
    y: float,
    ref_quat: tuple[float, ...] | NDArray[np.float64],
    ref_x: float,
    ref_y: float,
) -> tuple[float, float, float, float, float]:
    """``e = (η, δp)``: η the world rotation vector of ``q ⊗ q_ref⁻¹`` (shortest), δp the centre
    offset. Plain floats: it runs once per control update."""
    w1, x1, y1, z1 = (float(v) for v in quat)
    w2, x2, y2, z2 = (float(v) for v in ref_quat)
    w, vx, vy, vz = quaternion_product((w1, x1, y1, z1), (w2, -x2, -y2, -z2))  # q ⊗ conj(q_ref)
    if w < 0.0:
        w, vx, vy, vz = -w, -vx, -vy, -vz
    s = math.sqrt(vx * vx + vy * vy + vz * vz)
    scale = 2.0 * math.atan2(s, w) / s if s > 1e-12 else 2.0
    return vx * scale, vy * scale, vz * scale, x - ref_x, y - ref_y
