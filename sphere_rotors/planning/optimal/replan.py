r"""Minimum-time re-plans from a moving state, stage by stage, warm-started from the last one.

A re-plan starts where the robot *is*: the measured shell state (ϑ, ϕ, ψ, x, y) and the measured
rotor pair speeds, not rest; it ends at rest on the goal, under the limits of the default planner
(:mod:`~sphere_rotors.planning.optimal.transcription`: friction cone, rotor torques, the chart
margin at both ends of every interval, ``|q̇_i| ≤ speed limit`` at the nodes). The model, its
Hermite-Simpson defects and the limits are the transcription's own CasADi functions
(:func:`~sphere_rotors.planning.optimal.transcription.model_functions`); what differs is the
layout. One phase of ``n`` equal intervals of a free duration ``T``, ordered stage by stage as
structure-exploiting solvers (FATROP) need: the variables ``x_0, u_0, x_1, …, x_n`` with

- ``x_k`` = (Q, θ, p/ρ, v) of node k (the cascade of
  :mod:`~sphere_rotors.planning.optimal.rotor_path`), ``T`` and the previous interval's scaled
  acceleration (so the smoothing term ``Σ |Δa|²`` of the default planner is a stage cost);
- ``u_k`` = (a, midpoint, end of the interval) of interval k;

and the constraints ``[gap_0, path_0, gap_1, path_1, …, path_n]``: the gap
``x_{k+1} = (end, v + A0 a h, T, a)`` and the stage's defects and limits; the initial state is a
parameter with an equality constraint at stage 0 (the measurement), the goal at stage n. No
cruise: a motion that needs more than about ``n`` radians of rolling is beyond one re-plan's
grid (the turn per interval is bounded as in the default planner).

Warm starts (:func:`shifted_guess`): the previous solution shifted to the new start time, its
primal values interpolated onto the new grid and its multipliers carried stage by stage; IPOPT
then runs with ``warm_start_init_point`` and an exact Hessian (an L-BFGS Hessian forgets its
memory between solves). Solvers (:data:`~sphere_rotors.planning.motion_options.SOLVERS`): IPOPT with the exact Hessian, IPOPT with
L-BFGS (the default planner's setting), FATROP, and CasADi's ``sqpmethod`` with the ``qrqp`` QP
(one iteration of it is a real-time iteration). A compute budget (CPU seconds) ends a solve
with the status ``over_budget`` instead of an exception. The solvers run on the NLP's functions
compiled to machine code where a C compiler is found (:mod:`~sphere_rotors.compiled`).
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ...compiled import compiled_nlpsol
from ...interrupts import solve_interruptibly
from ..motion_options import SOLVERS
from ..orientation import orientation_matrix
from ..params import RobotParams
from ..plan import Plan, Segment
from ..results import Ended
from ..state import check_state, wrapped_difference
from ..status import Status
from ..timing.limits import TimeLimits
from .motion import MotionOptions, _polish
from .posing import pose_motion, scaled_pose
from .rotor_path import Pose, RotorPath, RotorPathError, link, qmul
from .seeds import phase_guess
from .transcription import IPOPT, MAX_ITERATIONS, NODE, Scaling, _quat_product, model_functions

#: Stage state: node (Q, θ, p/ρ, v), T, previous scaled acceleration.
NX = NODE + 3
#: Stage control: scaled acceleration, midpoint (Q, θ, p/ρ), interval end (Q, θ, p/ρ).
NU = 2 + 2 * (NODE - 2)
#: Rows of a stage's path constraints: defects (14), limits at both ends (2 × 5).
N_PATH = 2 * (NODE - 2) + 10
#: Rows of the initial condition (stage 0) and of the goal (stage n).
N_INITIAL, N_GOAL = NODE, 7
#: Least duration of a re-plan [s].
T_MIN = 1e-2
#: IPOPT's settings for warm starts: the primal-dual point is taken as it is, pushed off the
#: bounds only slightly, with a small barrier parameter (the point is near a solution already).
WARM = {"warm_start_init_point": "yes", "warm_start_bound_push": 1e-6,
        "warm_start_slack_bound_push": 1e-6, "warm_start_mult_bound_push": 1e-6,
        "mu_init": 1e-4}  # fmt: skip


class ReplanError(ValueError):
    """Bad options or a bad moving start (names the field)."""


@dataclass(frozen=True)
class ReplanOptions:
    """Options of :func:`replan`.

    Attributes
    ----------
    solver : str
        One of :data:`SOLVERS`.
    intervals : int
        Collocation intervals of the single phase (4-200).
    max_iterations : int
        Iteration cap of one solve (1 with an ``"sqp-*"`` solver is a real-time iteration).
    budget : float
        CPU seconds one solve may take (``inf``: no limit). IPOPT stops itself at it
        (``max_cpu_time``); the other solvers are judged after the solve.
    tol : float
        The solver's convergence tolerance (IPOPT, FATROP ``tol``; sqpmethod ``tol_du``).
    compiled : bool
        Evaluate the NLP's functions as machine code compiled with the system C compiler and
        cached on disk (:func:`~sphere_rotors.compiled.compiled_nlpsol`: the same solution to
        rounding; a warm FATROP solve 0.56 × the CPU at moderate load, IPOPT 0.88 ×, both
        about 1 × on a saturated machine; the first build compiles for 40-150 s, so it is
        opt-in: ``[feedback] compiled``); without a compiler, or False, CasADi's virtual
        machine.
    """

    solver: str = "ipopt"
    intervals: int = 24
    max_iterations: int = MAX_ITERATIONS
    budget: float = math.inf
    tol: float = IPOPT["tol"]
    compiled: bool = False

    def __post_init__(self) -> None:
        if self.solver not in SOLVERS:
            raise ReplanError(f"solver must be one of {', '.join(SOLVERS)}, got {self.solver!r}")
        if not (isinstance(self.intervals, int) and 4 <= self.intervals <= 200):
            raise ReplanError(f"intervals must be an integer in [4, 200], got {self.intervals!r}")
        t = self.tol
        if isinstance(t, bool) or not isinstance(t, int | float) or not 0 < t < 1:
            raise ReplanError(f"tol must be a number in (0, 1), got {self.tol!r}")
        if not isinstance(self.compiled, bool):
            raise ReplanError(f"compiled must be true or false, got {self.compiled!r}")
        if not (isinstance(self.max_iterations, int) and self.max_iterations >= 1):
            raise ReplanError(f"max_iterations must be an integer ≥ 1, got {self.max_iterations!r}")
        b = self.budget
        if isinstance(b, bool) or not isinstance(b, int | float) or not b > 0 or math.isnan(b):
            raise ReplanError(f"budget must be a positive number of CPU seconds, got {b!r}")


@dataclass(frozen=True)
class Guess:
    """A primal (and optionally dual) starting point of the stage-wise NLP."""

    w: NDArray[np.float64] = field(repr=False)
    lam_x: NDArray[np.float64] | None = field(default=None, repr=False)
    lam_g: NDArray[np.float64] | None = field(default=None, repr=False)


@dataclass(frozen=True)
class ReplanResult(Ended):
    """Outcome of :func:`replan`: how the solve ended
    (:class:`~sphere_rotors.planning.results.Ended`) and what it found.

    Attributes
    ----------
    status : Status
        ``converged``; ``over_budget`` (the budget ran out first); ``max_iterations``; or
        ``failed`` (the solver stopped elsewhere, or the plan could not be built).
    message : str
    solver : str
    warm : bool
        Whether the solve started from a given guess.
    iterations : int
    cpu_seconds : float
        CPU time of the solver call (``time.process_time``).
    duration : float
        The solution's ``T`` [s].
    objective : float
    guess : Guess
        The solution and its multipliers, for the next warm start (:func:`shifted_guess`).
    start, speeds, goal : tuple
        The moving start (state, rotor speeds [rad/s]) and the goal.
    intervals : int
    radius, qmax : float
        The shell radius [m] and the rotor speed limit [rad/s] of the problem's scaling.
    """

    solver: str
    warm: bool
    iterations: int
    cpu_seconds: float
    duration: float
    objective: float
    guess: Guess = field(repr=False)
    start: tuple[float, ...]
    speeds: tuple[float, float]
    goal: tuple[float, ...]
    intervals: int
    radius: float
    qmax: float


def _layout(n: int) -> tuple[int, NDArray[np.intp], NDArray[np.intp]]:
    """Size of w, and the first row of every stage's block in w and in g."""
    xs = np.arange(n + 1) * (NX + NU)
    rows = np.concatenate([[0], NX + N_PATH + N_INITIAL + (np.arange(n) * (NX + N_PATH))])
    return n * (NX + NU) + NX, xs, rows


@functools.lru_cache(maxsize=16)
def _nlp(n: int):
    """The stage-wise NLP of ``n`` intervals (see the module text): the CasADi dict, which rows
    are equalities, and the bounds of g."""
    import casadi as ca

    _, G, F, D = model_functions()
    m = NODE - 2
    x = [ca.MX.sym(f"x{k}", NX) for k in range(n + 1)]
    u = [ca.MX.sym(f"u{k}", NU) for k in range(n)]
    x0, goal, P = ca.MX.sym("x0", NODE - 1), ca.MX.sym("goal", 6), ca.MX.sym("P", 8)
    g: list = []
    eq: list[bool] = []
    lim_lb, lim_ub = [-np.inf, -1.0, -1.0, -np.inf, -np.inf], [1.0, 1.0, 1.0, 0.0, 0.0]
    cost = x[n][NODE]  # T
    for k in range(n):
        xk, uk = x[k], u[k]
        T, a, mid, end = xk[NODE], uk[:2], uk[2 : 2 + m], uk[2 + m :]
        h = T / n
        defects, v1 = D(xk[:m], mid, end, xk[m:NODE], a, h, P)
        g.append(x[k + 1] - ca.vertcat(end, v1, T, a))
        eq += [True] * NX
        if k == 0:  # the measured start, θ = 0 (see rotor_path's cascade)
            g.append(xk[:NODE] - ca.vertcat(x0[:4], 0, x0[4:]))
            eq += [True] * N_INITIAL
        g.append(defects)
        eq += [True] * (2 * m)
        g.append(G(F(xk[:4], xk[4]), xk[m:NODE], a, h, P))
        g.append(G(F(end[:4], end[4]), v1, a, h, P))
        eq += [False] * 10
        cost = cost + P[5] * ca.sumsqr(a - xk[NODE + 1 :])
    xn = x[n]
    qn, qg = F(xn[:4], xn[4]), goal[:4]
    err = _conj_product(ca, qg, qn)
    g.append(ca.vertcat(xn[m:NODE], err[1:], xn[5:7] - goal[4:6]))
    eq += [True] * N_GOAL
    w = ca.vertcat(*[v for k in range(n) for v in (x[k], u[k])], x[n])
    gv = ca.vertcat(*g)
    lbg = np.zeros(gv.shape[0])
    ubg = np.zeros(gv.shape[0])
    _, _, rows = _layout(n)
    for k in range(n):
        r = rows[k] + NX + (N_INITIAL if k == 0 else 0) + 2 * m
        lbg[r : r + 10], ubg[r : r + 10] = lim_lb * 2, lim_ub * 2
    nlp = {"x": w, "f": cost, "g": gv, "p": ca.vertcat(x0, goal, P)}
    return nlp, eq, lbg, ubg


def _conj_product(ca, a, b):
    """``conj(a) b`` for CasADi quaternions (the goal error: vector part zero at the goal)."""
    return _quat_product(ca, ca.vertcat(a[0], -a[1], -a[2], -a[3]), b)


@functools.lru_cache(maxsize=32)
def _solver(n: int, name: str, warm: bool, max_iterations: int, budget: float,
            tol: float = IPOPT["tol"], compiled: bool = False):  # fmt: skip
    """The CasADi solver of :func:`_nlp` for ``name``, built once per process per setting
    (``compiled``: on the functions compiled to machine code where a C compiler is found)."""
    import casadi as ca

    def nlpsol(*args):
        return compiled_nlpsol(*args) if compiled else solve_interruptibly(ca.nlpsol, *args)

    nlp, eq, _, _ = _nlp(n)
    common = {"print_time": 0, "expand": True}
    if name.startswith("ipopt"):
        ipopt = {**IPOPT, "print_level": 0, "sb": "yes", "max_iter": max_iterations, "tol": tol}
        if name == "ipopt":  # the exact Hessian: a warm start keeps its value
            del ipopt["hessian_approximation"], ipopt["limited_memory_max_history"]
        if warm:
            ipopt.update(WARM)
        if math.isfinite(budget):
            ipopt["max_cpu_time"] = float(budget)
        return nlpsol(f"replan_{name.replace('-', '_')}", "ipopt", nlp, {**common, "ipopt": ipopt})
    if name == "fatrop":
        opts = {**common, "structure_detection": "auto", "equality": eq,
                "fatrop": {"print_level": 0, "max_iter": max_iterations, "tol": tol,
                           **({"mu_init": 1e-4, "bound_push": 1e-7} if warm else {})}}  # fmt: skip
        return nlpsol("replan_fatrop", "fatrop", nlp, opts)
    qp = name.split("-", 1)[1]
    qp_opts: dict = {}
    if qp == "osqp":
        qp_opts = {"osqp": {"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 20000}}
    elif qp == "qrqp":
        qp_opts = {"print_iter": False, "print_header": False, "print_info": False}
    opts = {**common, "qpsol": qp, "max_iter": max_iterations, "print_header": False,
            "print_iteration": False, "print_status": False, "convexify_strategy": "regularize",
            "tol_pr": 1e-8, "tol_du": tol, "error_on_fail": False,
            "qpsol_options": {**qp_opts, "error_on_fail": False}}  # fmt: skip
    return nlpsol(f"replan_sqp_{qp}", "sqpmethod", nlp, opts)


def call_solver(solver, args: dict) -> tuple[dict, dict, float]:
    """One solver call: its outputs, its statistics and its CPU seconds; a Ctrl-C or SIGTERM
    during it stops the run (:func:`~sphere_rotors.interrupts.solve_interruptibly`)."""
    cpu = time.process_time()
    out = solve_interruptibly(solver, **args)
    return out, solver.stats(), time.process_time() - cpu


@dataclass(frozen=True)
class _Posed:
    """A re-plan's numbers: parameters, bounds, scaling."""

    p: NDArray[np.float64]
    lbx: NDArray[np.float64]
    ubx: NDArray[np.float64]
    qmax: float
    scaling: Scaling
    cap: float
    x0: NDArray[np.float64]  # (Q, p/ρ, v)
    goal: NDArray[np.float64]  # (q, p/ρ)


def _pose_replan(xs, qdot, xg, params, limits, motion: MotionOptions, n: int) -> _Posed:
    posed = pose_motion(xs, xg, params, limits, motion)
    sc, qmax = posed.problem.scaling, posed.problem.qmax
    b = posed.problem.boundary
    v0 = np.asarray(qdot, dtype=float) / qmax
    x0 = np.concatenate([b.q_start, b.p_start, v0])
    goal = np.concatenate([b.q_goal, b.p_goal])
    nw, xi, _ = _layout(n)
    lbx, ubx = np.full(nw, -np.inf), np.full(nw, np.inf)
    cap = posed.relaxed_cap
    for s in xi:
        lbx[s + 7 : s + 9], ubx[s + 7 : s + 9] = -1.0, 1.0
        lbx[s + NODE], ubx[s + NODE] = T_MIN, cap
    p = np.concatenate([x0, goal, sc.vector()])
    return _Posed(p, lbx, ubx, qmax, sc, cap, x0, goal)


def cold_guess(start: ArrayLike, speeds: ArrayLike, goal: ArrayLike, params: RobotParams,
               limits: TimeLimits, options: ReplanOptions | None = None,
               motion: MotionOptions | None = None) -> Guess:  # fmt: skip
    """The interpolation guess of :mod:`~sphere_rotors.planning.optimal.seeds` from the moving
    start to the goal (a landing profile from a moving start, the smooth step from rest)."""
    opts, mo = options or ReplanOptions(), motion or MotionOptions()
    n = opts.intervals
    xs, xg = check_state("start", start), check_state("goal", goal)
    pr = _pose_replan(xs, speeds, xg, params, limits, mo, n)
    sc = pr.scaling
    length = float(np.linalg.norm(pr.goal[4:6] - pr.x0[4:6])) * params.R
    T = min(1.0 + 2.0 * math.sqrt(length / (sc.roll_accel * params.R)), 0.9 * pr.cap)
    v0 = pr.x0[6:8]
    profile = "land" if float(np.abs(v0).max()) > 0.05 else "rest"
    nodes, mids, acc = phase_guess(pr.x0[:4], pr.x0[4:6], v0, pr.goal[:4], pr.goal[4:6],
                                   np.zeros(2), T, np.full(n, 1.0 / n), sc, profile=profile)  # fmt: skip
    return Guess(_pack(np.insert(nodes, 4, 0.0, axis=1), np.insert(mids, 4, 0.0, axis=1), acc, T))


def _pack(nodes: NDArray, mids: NDArray, acc: NDArray, T: float) -> NDArray[np.float64]:
    """w from nodes (n+1, 9), midpoints (n, 7), accelerations (n, 2) and T."""
    n = acc.shape[0]
    prev = np.vstack([acc[:1], acc[:-1]])
    xs = np.hstack([nodes, np.full((n + 1, 1), T), np.vstack([prev, acc[-1:]])])
    us = np.hstack([acc, mids, nodes[1:, : NODE - 2]])
    return np.concatenate([np.hstack([xs[:-1], us]).ravel(), xs[-1]])


def unpack(w: NDArray[np.float64], n: int) -> tuple[NDArray, NDArray, NDArray, float]:
    """Nodes (n+1, 9: Q, θ, p/ρ, v), midpoints (n, 7), scaled accelerations (n, 2) and T of w."""
    body = w[: n * (NX + NU)].reshape(n, NX + NU)
    nodes = np.vstack([body[:, :NODE], w[n * (NX + NU) :][None, :NODE]])
    return nodes, body[:, NX + 2 : NX + NU - (NODE - 2)], body[:, NX : NX + 2], float(w[NODE])


def replan(
    start: ArrayLike,
    speeds: ArrayLike,
    goal: ArrayLike,
    params: RobotParams,
    limits: TimeLimits,
    options: ReplanOptions | None = None,
    *,
    guess: Guess | None = None,
    motion: MotionOptions | None = None,
) -> ReplanResult:
    """The minimum-time motion from a moving start to rest at ``goal``.

    Parameters
    ----------
    start : array_like, shape (5,)
        The measured state (ϑ, ϕ, ψ, x, y).
    speeds : array_like, shape (2,)
        The measured rotor pair speeds q̇1, q̇2 [rad/s] (within the speed limit).
    goal : array_like, shape (5,)
    params, limits :
        As for :func:`~sphere_rotors.planning.optimal.motion.plan_fastest`.
    options : ReplanOptions, optional
    guess : Guess, optional
        A warm start (:func:`shifted_guess`); default the cold :func:`cold_guess`.
    motion : MotionOptions, optional
        The chart margin and time caps of the default planner.

    Returns
    -------
    ReplanResult
        Never raises for a hard problem or an exhausted budget: the status says what happened.
    """
    opts, mo = options or ReplanOptions(), motion or MotionOptions()
    n = opts.intervals
    xs, xg = check_state("start", start), check_state("goal", goal)
    qdot = np.asarray(speeds, dtype=float)
    if qdot.shape != (2,) or not np.all(np.isfinite(qdot)):
        raise ReplanError(f"speeds must be two finite rotor speeds, got {speeds!r}")
    pr = _pose_replan(xs, qdot, xg, params, limits, mo, n)
    if float(np.abs(qdot).max()) > pr.qmax * (1 + 1e-9):
        raise ReplanError(f"speeds {qdot.tolist()} exceed the rotor speed limit {pr.qmax:.6g}")
    warm = guess is not None
    g0 = guess if guess is not None else cold_guess(xs, qdot, xg, params, limits, opts, mo)
    nlp_g = _nlp(n)
    solver = _solver(n, opts.solver, warm, opts.max_iterations, float(opts.budget),
                     float(opts.tol), opts.compiled)  # fmt: skip
    args = {"x0": np.clip(g0.w, pr.lbx, pr.ubx), "p": pr.p, "lbx": pr.lbx, "ubx": pr.ubx,
            "lbg": nlp_g[2], "ubg": nlp_g[3]}  # fmt: skip
    if warm and g0.lam_g is not None:
        args["lam_g0"] = g0.lam_g
    if warm and g0.lam_x is not None:
        args["lam_x0"] = g0.lam_x
    began = time.process_time()
    try:
        out, stats, cpu = call_solver(solver, args)
    except RuntimeError as e:  # a QP plugin's own failure (OSQP: "not quasidefinite")
        last = str(e).strip().splitlines()[-1]
        out = {"x": np.full(g0.w.size, np.nan), "f": np.nan, "lam_x": np.zeros(g0.w.size),
               "lam_g": np.zeros(nlp_g[2].size)}  # fmt: skip
        stats, cpu = {"return_status": f"solver error: {last}"}, time.process_time() - began
    w = np.asarray(out["x"]).ravel()
    status, message = _status(stats, cpu, opts, w)
    return ReplanResult(
        status=status, message=message, solver=opts.solver, warm=warm,
        iterations=int(stats.get("iter_count", 0)), cpu_seconds=cpu, duration=float(w[NODE]),
        objective=float(np.asarray(out["f"]).ravel()[0]),
        guess=Guess(w, np.asarray(out["lam_x"]).ravel(), np.asarray(out["lam_g"]).ravel()),
        start=tuple(map(float, xs)), speeds=(float(qdot[0]), float(qdot[1])),
        goal=tuple(map(float, xg)), intervals=n, radius=params.R, qmax=pr.qmax,
    )  # fmt: skip


def _status(stats: dict, cpu: float, opts: ReplanOptions, w: NDArray) -> tuple[Status, str]:
    ret = str(stats.get("return_status", "unknown"))
    it = int(stats.get("iter_count", 0))
    ok = bool(stats.get("success", False)) or ret == "Solved_To_Acceptable_Level"
    if not np.all(np.isfinite(w)):
        return Status.FAILED, f"{opts.solver}: not finite ({ret})"
    # A solve that converged after the budget is over it too: its plan came too late to use.
    if ret == "Maximum_CpuTime_Exceeded" or cpu > opts.budget:
        return Status.OVER_BUDGET, (f"{opts.solver}: over the budget of {opts.budget:g} CPU s "
                                    f"after {it} iterations ({cpu:.3g} s)")  # fmt: skip
    if ok:
        return Status.CONVERGED, f"{opts.solver}: {ret} in {it} iterations ({cpu:.3g} CPU s)"
    if it >= opts.max_iterations or "Maximum_Iterations" in ret or "MaxIter" in ret:
        return Status.MAX_ITERATIONS, f"{opts.solver}: {it} iterations, the cap ({ret})"
    return Status.FAILED, f"{opts.solver}: {ret} after {it} iterations"


def shifted_guess(previous: ReplanResult, elapsed: float,
                  start: ArrayLike | None = None, speeds: ArrayLike | None = None) -> Guess:  # fmt: skip
    """The previous solution shifted by ``elapsed`` seconds, for a re-plan of the same size.

    Primal values are interpolated onto the new grid (``T' = T − elapsed``, nodes and midpoints
    linear between the old ones, accelerations those of the old interval each new one falls in),
    the spin θ re-based to 0 at the new start (``Q' = qz(θ(elapsed)) Q``, ``θ' = θ − θ(elapsed)``:
    the same motion, see rotor_path's cascade), and the first node set to the measured ``start``
    and ``speeds`` when given. Multipliers are carried stage by stage (each new stage takes those
    of the old stage its midpoint falls in; the limits' by the ratio of the interval lengths, as a
    node's multiplier is the continuous one times the interval).
    """
    n = previous.intervals
    nodes, mids, acc, T = unpack(previous.guess.w, n)
    if not 0.0 <= elapsed < T:
        raise ReplanError(f"elapsed must be in [0, T = {T:.6g}) s, got {elapsed!r}")
    h = T / n
    Tn = max(T - elapsed, T_MIN)
    hn = Tn / n
    t_all = np.arange(2 * n + 1) * (h / 2)
    y_all = np.empty((2 * n + 1, NODE - 2))
    y_all[0::2], y_all[1::2] = nodes[:, : NODE - 2], mids
    t_nodes = elapsed + np.arange(n + 1) * hn
    t_mids = t_nodes[:-1] + hn / 2

    def at(t: NDArray) -> NDArray:
        y = np.stack([np.interp(t, t_all, y_all[:, j]) for j in range(NODE - 2)], -1)
        return y

    new_nodes, new_mids = at(t_nodes), at(t_mids)
    v = np.stack([np.interp(t_nodes, np.arange(n + 1) * h, nodes[:, 7 + j]) for j in range(2)], -1)
    new_nodes = np.hstack([new_nodes, v])
    th0 = float(np.interp(elapsed, t_all, y_all[:, 4]))
    spin = np.array([math.cos(th0 / 2), 0.0, 0.0, math.sin(th0 / 2)])
    for arr in (new_nodes, new_mids):
        arr[:, :4] = qmul(spin[None], arr[:, :4])  # not normalised: neither are the NLP's
        arr[:, 4] -= th0
    src = np.minimum((t_mids / h).astype(int), n - 1)
    new_acc = acc[src]
    if start is not None:
        xs = check_state("start", start)
        q, p = scaled_pose(xs, previous.radius)
        new_nodes[0, :4], new_nodes[0, 4], new_nodes[0, 5:7] = q, 0.0, p
    if speeds is not None:
        new_nodes[0, 7:9] = np.asarray(speeds, dtype=float) / previous.qmax
    w = _pack(new_nodes, new_mids, new_acc, Tn)
    lam_x = lam_g = None
    if previous.guess.lam_x is not None and previous.guess.lam_g is not None:
        lam_x, lam_g = _shift_duals(previous.guess.lam_x, previous.guess.lam_g, src, n, hn / h)
    return Guess(w, lam_x, lam_g)


def _shift_duals(lam_x: NDArray, lam_g: NDArray, src: NDArray, n: int, ratio: float):
    """Multipliers of the old stages ``src`` (per new stage), see :func:`shifted_guess`."""
    _, xi, rows = _layout(n)
    nx_new = lam_x.copy()
    ng_new = lam_g.copy()
    blk = NX + NU
    for j in range(n):
        i = int(src[j])
        nx_new[xi[j] : xi[j] + blk] = lam_x[xi[i] : xi[i] + blk]
        oi = rows[i] + (N_INITIAL if i == 0 else 0)
        oj = rows[j] + (N_INITIAL if j == 0 else 0)
        # gap (NX) then (initial at stage 0) defects and limits
        ng_new[rows[j] : rows[j] + NX] = lam_g[rows[i] : rows[i] + NX]
        d = NX + 2 * (NODE - 2)
        ng_new[oj + NX : oj + d] = lam_g[oi + NX : oi + d]
        ng_new[oj + d : oj + d + 10] = ratio * lam_g[oi + d : oi + d + 10]
    return nx_new, ng_new


@functools.lru_cache(maxsize=16)
def _constraints(n: int):
    import casadi as ca

    nlp = _nlp(n)[0]
    g = solve_interruptibly(ca.Function, "g", [nlp["x"], nlp["p"]], [nlp["g"]])
    return solve_interruptibly(g.expand)


def violation(result: ReplanResult, params: RobotParams, limits: TimeLimits,
              motion: MotionOptions | None = None) -> float:  # fmt: skip
    """Largest violation of the re-plan's constraints and bounds at its solution (scaled units):
    how far a real-time iteration's point is from feasible."""
    n = result.intervals
    _, _, lbg, ubg = _nlp(n)
    pr = _pose_replan(np.asarray(result.start), np.asarray(result.speeds), np.asarray(result.goal),
                      params, limits, motion or MotionOptions(), n)  # fmt: skip
    w = result.guess.w
    g = np.asarray(_constraints(n)(w, pr.p)).ravel()
    over = np.concatenate([lbg - g, g - ubg, pr.lbx - w, w - pr.ubx])
    return float(max(0.0, np.nanmax(over)))


def plan_of(result: ReplanResult, params: RobotParams, limits: TimeLimits,
            motion: MotionOptions | None = None, *, polish: bool = True,
            ) -> tuple[Plan | None, str]:  # fmt: skip
    """The exact plan of a re-plan: its node rotor speeds (linear between the knots, the first
    the measured ones, the last 0) integrated exactly from the start, the interior polished by
    Newton onto the goal (:func:`~sphere_rotors.planning.optimal.motion._polish`, as the default
    planner's phases are), or None and why not. ``polish=False`` keeps the solver's speeds and
    any end error (a re-plan in mid-course, which the next re-plans correct anyway)."""
    mo = motion or MotionOptions()
    n = result.intervals
    nodes, _, _, T = unpack(result.guess.w, n)
    qmax = result.qmax
    speeds = nodes[:, 7:9] * qmax
    speeds[0], speeds[-1] = result.speeds, 0.0
    knots = np.linspace(0.0, T, n + 1)
    xs = np.asarray(result.start)
    start = Pose.of_matrix(orientation_matrix(*xs[:3]), xs[3:5])
    q_goal, p_goal = scaled_pose(np.asarray(result.goal), 1.0)
    try:
        polished = _polish(start, knots, speeds, q_goal, p_goal, params, 0.01 * qmax) if polish \
            else speeds  # fmt: skip
        if polished is None:
            return None, "the re-plan's end could not be polished onto the goal"
        piece = link(xs, RotorPath("optimal", knots, polished, params, start))
    except RotorPathError as e:
        return None, f"the re-plan could not be integrated: {e}"
    plan = Plan(params=params, start=tuple(map(float, xs)),
                segments=(Segment(part="optimal", iteration=0, t0=0.0, pieces=(piece,)),))  # fmt: skip
    err = float(np.abs(wrapped_difference(plan.final_state, result.goal)).max())
    if polish and not err <= mo.tol:
        return None, f"the re-plan ends {err:.2e} from the goal (> tol)"
    return plan, ""
