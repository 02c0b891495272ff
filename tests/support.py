"""Test helpers shared by several test modules (not part of the package)."""

from __future__ import annotations

import json
import math
import os

import numpy as np
from scipy.integrate import solve_ivp

from sphere_rotors.planning.model import control_matrix_H, pose_derivative, state_derivative
from sphere_rotors.planning.orientation import orientation_matrix, quaternion_from_matrix
from sphere_rotors.planning.plan import Plan
from sphere_rotors.simulation.trace import Trace

#: bench_motion's pair L100_k10_11 (seed 16, twelve per cell; k = 10): start and goal. The
#: first guesses with 13 and 12 cruise turns hit IPOPT's iteration limit; that with 14 converges.
L100_K10_11 = (
    (-0.5877183484546972, -0.06711582162070062, 1.1248898282837656, 0.0, 0.0),
    (-0.47965464131284197, 1.0824777798134593, 2.1791125839501175, -39.93934979256464,
     91.67795993665635),
)  # fmt: skip
#: A 30 m pair at k = 10 with a cruise of two turns or more (every guess of the order is seen
#: when every solve fails): start and goal.
CRUISE_PAIR_K10 = ((0.43, -0.26, 1.91, 0.0, 0.0), (-0.96, -1.16, -1.12, 11.2, -27.8))


def trace_from_plan(plan: Plan, *, dt: float = 0.01, R: float | None = None) -> Trace:
    """A synthetic trace that follows the plan exactly (the reduced model's kinematics).

    ``state = planned``, the shell pose from eqs. (1)-(3) at height R, rotor angles the integral
    of the plan's rotor speeds (trapezoidal).
    """
    R = plan.params.R if R is None else R
    n = max(math.ceil(plan.duration / dt - 1e-9), 0) + 1
    t = np.minimum(np.arange(n) * dt, plan.duration)
    s = plan.sample(t)
    rot = orientation_matrix(s.state[:, 0], s.state[:, 1], s.state[:, 2])
    quat = quaternion_from_matrix(rot)
    pos = np.column_stack([s.state[:, 3], s.state[:, 4], np.full(n, R)])
    q = s.rotor_speeds
    angle = np.zeros((n, 2))
    if n > 1:
        angle[1:] = np.cumsum(0.5 * (q[1:] + q[:-1]) * np.diff(t)[:, None], axis=0)
    parts = np.array([seg.part for seg in plan.segments], dtype=np.str_)
    iters = np.array([seg.iteration for seg in plan.segments], dtype=np.intp)
    return Trace(
        t=t, state=s.state.copy(), planned=s.state.copy(), quat=quat, pos=pos,
        rotor_angle=angle, rotor_speed=q.copy(), command=q.copy(),
        segment=s.segment.astype(np.intp), piece=s.piece.astype(np.intp),
        segment_part=parts, segment_iteration=iters,
    )  # fmt: skip


#: Reference Runge-Kutta tolerances (DOP853).
RK_RTOL, RK_ATOL = 1e-13, 1e-14


def wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def rk_states(controls, start, duration, params, t_eval):
    sol = solve_ivp(
        lambda t, x: state_derivative(x, controls(t), params), (0.0, duration), start,
        method="DOP853", rtol=RK_RTOL, atol=RK_ATOL, t_eval=t_eval,
    )  # fmt: skip
    assert sol.success
    return sol.y.T


def integrate_H(qdot, start, duration, params, t_eval=None, rtol=1e-12):
    """ẋ = H(x) q̇(t) in the contact coordinates."""
    sol = solve_ivp(
        lambda t, x: control_matrix_H(x, params) @ qdot(t), (0.0, duration), start,
        method="DOP853", rtol=rtol, atol=1e-13, t_eval=t_eval,
    )  # fmt: skip
    assert sol.success
    return sol.y.T


def integrate_pose(qdot, rot0, xy0, duration, params, t_eval=None, rtol=1e-12):
    """Chart-free Ṙ = Ω(ω) R, centre velocity R (ωy, −ωx); returns rotations and positions."""

    def rhs(t, y):
        rd, xyd = pose_derivative(y[:9].reshape(3, 3), qdot(t), params)
        return np.concatenate([rd.ravel(), xyd])

    sol = solve_ivp(rhs, (0.0, duration), np.concatenate([np.ravel(rot0), xy0]),
                    method="DOP853", rtol=rtol, atol=1e-13, t_eval=t_eval)  # fmt: skip
    assert sol.success
    return sol.y[:9].T.reshape(-1, 3, 3), sol.y[9:].T


def strict_json(text: str, where: str = "JSON") -> object:
    """Parse ``text`` as strict JSON: a bare NaN or Infinity is an error (naming ``where``)."""

    def no_constants(name: str) -> object:
        raise ValueError(f"{where}: bare {name}")

    return json.loads(text, parse_constant=no_constants)


def subprocess_env() -> dict[str, str]:
    """The environment for a child ``python -m sphere_rotors``: this one, with headless EGL
    unless the caller chose a GL backend."""
    return {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}


def scenario_file(tmp_path_factory, text: str, name: str = "short"):
    """A scenario file ``<name>.toml`` holding ``text`` in a fresh temporary folder."""
    p = tmp_path_factory.mktemp("scenario") / f"{name}.toml"
    p.write_text(text, encoding="utf-8")
    return p
