"""Time planning: the fastest execution of a planned path within the robot's limits (TOPP-RA).

The paper separates path planning from time planning (Section III-B, comment 2). The system is
driftless, so a plan's path can be traced with any timing ``t ↦ s(t)``, where ``s`` is the
plan's nominal time along each piece: ``state(t) = path(s(t))`` and ``q̇(t) = q'(s) ṡ``. The
shell's angular velocity (6) is linear in ``q̇``, ``ω = w(s) ṡ`` with
``w = −c diag(1, 1, k)(q1' n1 + q2' n2)``, so ``ω̇ = w s̈ + w' ṡ²`` and every limit of the robot
is a second-order constraint ``a(s) s̈ + b(s) ṡ² + c(s) ∈ C`` (Pham & Pham, TOPP-RA, 2018):

- friction cone: the centre accelerates by ``R (ω̇y, −ω̇x)``, so the horizontal contact force over
  the normal force is ``R |ω̇_h| / g ≤ friction_margin · μ`` (a regular polygon inside the disc);
- rotor speed: ``|q̇_i| ≤ speed_margin · ctrlrange``;
- rotor torque: ``Jr |q̈_i + ω̇_i| ≤ force_margin · forcerange`` (``ω_i``: the shell's rate about
  the pair's axis, body frame);
- rest (``ṡ = 0``) at both ends and wherever the path's tangent jumps (between steering
  iterations and between parts); the two circles of a figure eight join smoothly and are one
  stretch.

Each smooth stretch is solved with ``toppra.algorithm.TOPPRA`` (seidel LP solver) on constraint
coefficients evaluated from the plan's exact pieces. The result is again a :class:`Plan` (its
pieces re-timed), so playback executes it at time scale 1; the path and final state are the
original plan's. Uniform slow-down (the previous behaviour, kept for the paper reproduction) is
the law ``"uniform"``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ...app.scenario_files import SimulationSettings
from ...simulation.robot import SimRobot
from ..model import angular_velocity
from ..orientation import orientation_matrix
from ..params import ParameterError, RobotParams, check_finite
from ..plan import Piece, Plan, PlanSample, Segment
from ..status import Status

#: Time laws by name.
TIME_LAWS = ("optimal", "uniform")
#: Limits in the order of the binding series.
LIMITS = ("friction", "speed", "torque")
#: Default margins: fractions of μ, ctrlrange and forcerange the time plan may use.
FRICTION_MARGIN = 0.5
SPEED_MARGIN = 0.8
FORCE_MARGIN = 0.8
#: Candidate factors of the uniform law (the smallest that fits is taken).
TIME_SCALES = (1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0)
#: Plan-time step of the demand estimate of the uniform law [s].
DEMAND_STEP = 2e-3
#: Grid intervals per second of nominal time (and at least this many per piece).
GRID_DENSITY = 400.0
MIN_GRID = 40
#: Facets of the polygon inside the friction disc (conservative by 1 − cos(π/N) = 0.5 %).
CONE_FACETS = 32
#: Relative jump of the path tangent q' above which a joint of pieces is a stop (ṡ = 0).
JOINT_TOLERANCE = 1e-6
#: A limit counts as active (binding) at a grid point when its ratio is at least this.
ACTIVE_RATIO = 0.98
#: Largest number of points of the binding series in the report.
REPORT_POINTS = 4000


@dataclass(frozen=True)
class TimingOptions:
    """How a plan is timed for execution (``[simulation]`` keys of the same names).

    Attributes
    ----------
    law : str
        ``"optimal"`` (time-optimal under the limits) or ``"uniform"`` (one slow-down factor).
    friction_margin, speed_margin, force_margin : float
        Fractions of μ, ``ctrlrange`` and ``forcerange`` the motion may use.
    """

    law: str = "optimal"
    friction_margin: float = FRICTION_MARGIN
    speed_margin: float = SPEED_MARGIN
    force_margin: float = FORCE_MARGIN

    @classmethod
    def of(cls, settings: SimulationSettings) -> TimingOptions:
        """The options of a scenario's ``[simulation]`` table (keys of the same names)."""
        return cls(
            law=settings.time_law, friction_margin=settings.friction_margin,
            speed_margin=settings.speed_margin, force_margin=settings.force_margin,
        )  # fmt: skip

    def __post_init__(self) -> None:
        if self.law not in TIME_LAWS:
            raise ParameterError(f"time_law must be one of {TIME_LAWS}, got {self.law!r}")
        for name in ("friction_margin", "speed_margin", "force_margin"):
            _margin(name, getattr(self, name))


@dataclass(frozen=True)
class TimeLimits:
    """The limits of :func:`time_plan`, already multiplied by their margins.

    Attributes
    ----------
    friction : float
        Largest ``R |ω̇_h| / g`` (``friction_margin · μ``).
    speed : float
        Largest rotor pair speed [rad/s] (``speed_margin · ctrlrange``).
    torque : float
        Largest ``Jr |q̈_i + ω̇_i|`` [N m] (``force_margin · forcerange``).
    mu, ctrlrange, forcerange : float
        The model's values.
    friction_margin, speed_margin, force_margin : float
        The margins.
    g : float
        Gravity [m/s²].
    robot : RobotParams
        The physical robot's parameters (R, k, c, Jr), for ω and the torque.
    """

    friction: float
    speed: float
    torque: float
    mu: float
    ctrlrange: float
    forcerange: float
    friction_margin: float
    speed_margin: float
    force_margin: float
    g: float
    robot: RobotParams = field(repr=False)

    def values(self) -> tuple[float, float, float]:
        return self.friction, self.speed, self.torque


def _margin(name: str, value: float) -> float:
    v = check_finite(name, value)
    if v <= 0:
        raise ParameterError(f"{name} must be positive, got {v}")
    return v


def limits_for(
    robot: SimRobot,
    *,
    friction_margin: float = FRICTION_MARGIN,
    speed_margin: float = SPEED_MARGIN,
    force_margin: float = FORCE_MARGIN,
) -> TimeLimits:
    """The robot's friction, ``ctrlrange`` and ``forcerange`` (the tightest of the rotor
    actuators), gravity and physical parameters, with the margins applied.

    Raises
    ------
    ParameterError
        A margin that is not a positive finite number (the message names it).
    """
    fm = _margin("friction_margin", friction_margin)
    sm = _margin("speed_margin", speed_margin)
    tm = _margin("force_margin", force_margin)
    return TimeLimits(
        friction=fm * robot.mu, speed=sm * robot.ctrl_limit, torque=tm * robot.force_limit,
        mu=robot.mu, ctrlrange=robot.ctrl_limit, forcerange=robot.force_limit,
        friction_margin=fm, speed_margin=sm, force_margin=tm, g=robot.gravity,
        robot=robot.params,
    )  # fmt: skip


# ----------------------------------------------------------------------------------------------
# Path coefficients


def _rates(piece: Piece, t: NDArray, c_cmd: float, robot: RobotParams) -> NDArray[np.float64]:
    """Per nominal time: q' (2, the commanded pair speeds, plan's c), w (3, world ω per unit ṡ,
    robot's k and c) and the body rates n_i · w + q_i' (2), stacked (N, 7)."""
    x = piece.state(t)
    q = piece.rotor_speeds(t, c_cmd)
    rot = orientation_matrix(x[:, 0], x[:, 1], x[:, 2])
    h = q[:, 0, None] * rot[:, :, 0] + q[:, 1, None] * rot[:, :, 1]
    w = -robot.c * h * np.array([1.0, 1.0, robot.k])
    body = np.einsum("nji,nj->ni", rot, w)[:, :2] + q
    return np.concatenate([q, w, body], axis=1)


def _rates_and_slopes(
    piece: Piece, t: NDArray, c_cmd: float, robot: RobotParams
) -> tuple[NDArray, NDArray]:
    """``_rates`` and their derivative in nominal time (second-order finite differences that
    stay inside the piece, whose functions are smooth on [0, duration])."""
    D = piece.duration
    h = 1e-5 * max(D, 1e-9)
    t = np.clip(t, 0.0, D)
    f0 = _rates(piece, t, c_cmd, robot)
    lo = t - h < 0.0
    hi = t + h > D
    mid = ~(lo | hi)
    d = np.empty_like(f0)
    if mid.any():
        tm = t[mid]
        d[mid] = (_rates(piece, tm + h, c_cmd, robot) - _rates(piece, tm - h, c_cmd, robot)) / (
            2 * h
        )
    for mask, sgn in ((lo & ~hi, 1.0), (hi, -1.0)):
        if mask.any():
            tm = t[mask]
            f1 = _rates(piece, tm + sgn * h, c_cmd, robot)
            f2 = _rates(piece, tm + 2 * sgn * h, c_cmd, robot)
            d[mask] = sgn * (-3 * f0[mask] + 4 * f1 - f2) / (2 * h)
    return f0, d


@dataclass(frozen=True)
class _Stretch:
    """Smoothly joined pieces traced without stopping: (segment, piece) indices, and the
    stretch's nominal grid with, per grid point, the rates and slopes from the left and right."""

    members: tuple[tuple[int, int], ...]
    starts: NDArray[np.float64]  # nominal start of each member within the stretch
    grid: NDArray[np.float64]
    rates: NDArray[np.float64]  # (2, N+1, 7): left and right evaluations
    slopes: NDArray[np.float64]


def _stretches(plan: Plan, c_cmd: float, robot: RobotParams, density: float) -> list[_Stretch]:
    flat = [(i, j, p) for i, s in enumerate(plan.segments) for j, p in enumerate(s.pieces)]
    flat = [f for f in flat if f[2].duration > 0]
    groups: list[list[tuple[int, int, Piece]]] = []
    for f in flat:
        if groups:
            prev = groups[-1][-1][2]
            a = prev.rotor_speeds(np.array([prev.duration]), c_cmd)[0]
            b = f[2].rotor_speeds(np.array([0.0]), c_cmd)[0]
            scale = max(np.abs(a).max(), np.abs(b).max(), 1e-12)
            if np.abs(a - b).max() <= JOINT_TOLERANCE * scale:
                groups[-1].append(f)
                continue
        groups.append([f])
    out = []
    for g in groups:
        durs = np.array([p.duration for _, _, p in g])
        starts = np.concatenate([[0.0], np.cumsum(durs)[:-1]])
        grids, left_r, left_s, right_r, right_s = [], [], [], [], []
        for m, (_, _, p) in enumerate(g):
            n = max(MIN_GRID, math.ceil(p.duration * density))
            local = np.linspace(0.0, p.duration, n + 1)
            r, s = _rates_and_slopes(p, local, c_cmd, robot)
            if m == 0:
                grids.append(starts[m] + local)
                left_r.append(r)
                left_s.append(s)
                right_r.append(r)
                right_s.append(s)
            else:  # the joint: the previous piece's end is the left, this piece's start the right
                grids.append(starts[m] + local[1:])
                left_r.append(r[1:])
                left_s.append(s[1:])
                right_r[-1] = right_r[-1].copy()
                right_s[-1] = right_s[-1].copy()
                right_r[-1][-1], right_s[-1][-1] = r[0], s[0]
                right_r.append(r[1:])
                right_s.append(s[1:])
        grid = np.concatenate(grids)
        rates = np.stack([np.concatenate(left_r), np.concatenate(right_r)])
        slopes = np.stack([np.concatenate(left_s), np.concatenate(right_s)])
        out.append(_Stretch(tuple((i, j) for i, j, _ in g), starts, grid, rates, slopes))
    return out


def _coefficients(
    rates: NDArray, slopes: NDArray, limits: TimeLimits
) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Second-order constraint rows for (s̈, ṡ²) at each grid point, both sides stacked:
    ``a s̈ + b ṡ² ≤ g`` (friction polygon and two-sided torques), and the squared speed bound
    on ṡ². Returns a (N+1, m), b (N+1, m), g (m,), xmax (N+1,)."""
    R, Jr = limits.robot.R, limits.robot.Jr
    if Jr is None:
        raise ParameterError("robot.Jr is unknown: the torque limit needs the rotor inertia")
    ang = 2 * math.pi * np.arange(CONE_FACETS) / CONE_FACETS
    dirs = np.stack([np.cos(ang), np.sin(ang)], -1)  # (F, 2)
    rows_a, rows_b, rows_g = [], [], []
    for side in (0, 1):
        r, s = rates[side], slopes[side]
        # Centre acceleration / g = (R/g)(ω̇y, −ω̇x); its norm bounded by the polygon.
        acc_a = (R / limits.g) * np.stack([r[:, 3], -r[:, 2]], -1)
        acc_b = (R / limits.g) * np.stack([s[:, 3], -s[:, 2]], -1)
        rows_a.append(acc_a @ dirs.T)
        rows_b.append(acc_b @ dirs.T)
        rows_g.append(np.full(CONE_FACETS, limits.friction * math.cos(math.pi / CONE_FACETS)))
        for sign in (1.0, -1.0):
            rows_a.append(sign * Jr * r[:, 5:7])
            rows_b.append(sign * Jr * s[:, 5:7])
            rows_g.append(np.full(2, limits.torque))
    a = np.concatenate(rows_a, axis=1)
    b = np.concatenate(rows_b, axis=1)
    g = np.concatenate(rows_g)
    qmax = np.abs(rates[:, :, 0:2]).max(axis=(0, 2))
    with np.errstate(divide="ignore", over="ignore"):  # no rotor motion: no speed bound
        xmax = np.where(qmax > 0, (limits.speed / np.maximum(qmax, 1e-300)) ** 2, np.inf)
    return a, b, g, np.minimum(xmax, 1e12)


def _ratios(
    rates: NDArray, slopes: NDArray, u: NDArray, x: NDArray, limits: TimeLimits
) -> NDArray[np.float64]:
    """Demand / limit of each limit in :data:`LIMITS` at the grid points, (N+1, 3) (the larger of
    the left and right evaluations)."""
    R, Jr = limits.robot.R, float(limits.robot.Jr or 0.0)
    sd = np.sqrt(np.maximum(x, 0.0))
    out = np.zeros((x.shape[0], 3))
    for side in (0, 1):
        r, s = rates[side], slopes[side]
        wd = r[:, 2:4] * u[:, None] + s[:, 2:4] * x[:, None]
        fr = R * np.hypot(wd[:, 0], wd[:, 1]) / limits.g / limits.friction
        sp = np.abs(r[:, 0:2]).max(axis=1) * sd / limits.speed
        tq = Jr * np.abs(r[:, 5:7] * u[:, None] + s[:, 5:7] * x[:, None]).max(axis=1)
        out = np.maximum(out, np.stack([fr, sp, tq / limits.torque], -1))
    return out


class _Path:
    """The minimal geometric-path interface TOPP-RA uses here (its interval); the constraint
    coefficients are computed from the plan's pieces, not from this object."""

    def __init__(self, grid: NDArray) -> None:
        self.path_interval = np.array([grid[0], grid[-1]])
        self.dof = 1


def _constraint(a: NDArray, b: NDArray, g: NDArray, xmax: NDArray, grid: NDArray):
    """A toppra canonical linear constraint with precomputed coefficients (interpolation
    discretisation: each stage also constrains the next grid point)."""
    from toppra.constraint import DiscretizationType, LinearConstraint
    from toppra.constraint.linear_constraint import canlinear_colloc_to_interpolate

    class Coefficients(LinearConstraint):
        def __init__(self) -> None:
            super().__init__()
            self.identical = False
            self.discretization_type = DiscretizationType.Interpolation
            self.dof = 1
            self._format_string = "    sphere_rotors limits\n"

        def compute_constraint_params(self, path, gridpoints, *args, **kwargs):
            if not np.array_equal(np.asarray(gridpoints), grid):
                raise ValueError("gridpoints differ from the ones the coefficients were made on")
            n = grid.shape[0]
            # v = (s̈, ṡ²) itself; the rows of the limits go into F v ≤ g.
            av = np.tile([1.0, 0.0], (n, 1))
            bv = np.tile([0.0, 1.0], (n, 1))
            F = np.stack([a, b], -1)
            G = np.broadcast_to(g, (n, g.shape[0])).copy()
            xb = np.stack([np.zeros(n), xmax], -1)
            out = canlinear_colloc_to_interpolate(
                av, bv, np.zeros_like(av), F, G, None, None, grid, identical=False
            )
            return (*out[:5], None, xb)

    return Coefficients()


def _solve(stretch: _Stretch, limits: TimeLimits) -> tuple[NDArray, NDArray] | None:
    """Rest-to-rest TOPP-RA on one stretch: squared path speed x and s̈ on the grid, or None."""

    a, b, g, xmax = _coefficients(stretch.rates, stretch.slopes, limits)
    return _solve_rows(stretch.grid, a, b, g, xmax)


def _solve_rows(grid, a, b, g, xmax) -> tuple[NDArray, NDArray] | None:
    import toppra.algorithm as algo

    logging.getLogger("toppra").setLevel(logging.ERROR)
    inst = algo.TOPPRA([_constraint(a, b, g, xmax, grid)], _Path(grid), gridpoints=grid,
                       solver_wrapper="seidel")  # fmt: skip
    _, sd, _ = inst.compute_parameterization(0.0, 0.0)
    if sd is None or not np.all(np.isfinite(sd)):
        return None
    x = sd**2
    x[0] = x[-1] = 0.0
    u = np.diff(x) / (2 * np.diff(grid))  # consistent with x exactly (s̈ per interval)
    return x, np.append(u, 0.0)


def _binding_cause(stretch: _Stretch, limits: TimeLimits) -> str:
    """Which limit alone makes a stretch infeasible (or ``combination``)."""
    a, b, g, xmax = _coefficients(stretch.rates, stretch.slopes, limits)
    nf = CONE_FACETS
    per_side = nf + 4
    fric = np.zeros(a.shape[1], bool)
    for side in (0, 1):
        fric[side * per_side : side * per_side + nf] = True
    if not np.all(g > 0):
        return "friction" if not np.all(g[fric] > 0) else "torque"
    for name, keep in (("friction", fric), ("torque", ~fric)):
        big = np.full_like(xmax, 1e12)
        if _solve_rows(stretch.grid, a[:, keep], b[:, keep], g[keep], big) is None:
            return name
    return "combination"


# ----------------------------------------------------------------------------------------------
# The re-timed plan


@dataclass(frozen=True)
class StretchLaw:
    """``s(t)`` on one stretch: piecewise constant s̈ between grid points (real times ``t``)."""

    s: NDArray[np.float64] = field(repr=False)  # nominal grid
    sd: NDArray[np.float64] = field(repr=False)  # ṡ at the grid points
    sdd: NDArray[np.float64] = field(repr=False)  # s̈ on [t_i, t_{i+1}) (last: 0)
    t: NDArray[np.float64] = field(repr=False)  # real time of the grid points from 0

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def evaluate(self, t: NDArray) -> tuple[NDArray, NDArray]:
        """Nominal time s and rate ṡ at real times ``t`` (from the stretch's start)."""
        t = np.clip(t, 0.0, self.t[-1])
        i = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, self.t.shape[0] - 2)
        tau = t - self.t[i]
        s = self.s[i] + self.sd[i] * tau + 0.5 * self.sdd[i] * tau * tau
        sd = np.maximum(self.sd[i] + self.sdd[i] * tau, 0.0)
        return np.clip(s, self.s[i], self.s[i + 1]), sd

    def time_at(self, s: float) -> float:
        """Real time at which nominal time ``s`` is reached."""
        i = int(np.clip(np.searchsorted(self.s, s, side="right") - 1, 0, self.s.shape[0] - 2))
        ds = s - self.s[i]
        if ds <= 0.0:
            return float(self.t[i])
        v, acc = self.sd[i], self.sdd[i]
        disc = v * v + 2 * acc * ds
        tau = ds / v if abs(acc) < 1e-300 else 2 * ds / (v + math.sqrt(max(disc, 0.0)))
        return float(min(self.t[i] + tau, self.t[i + 1]))


def _law(grid: NDArray, x: NDArray, u: NDArray) -> StretchLaw:
    sd = np.sqrt(np.maximum(x, 0.0))
    dt = 2 * np.diff(grid) / np.maximum(sd[1:] + sd[:-1], 1e-300)
    return StretchLaw(s=grid, sd=sd, sdd=u, t=np.concatenate([[0.0], np.cumsum(dt)]))


@dataclass(frozen=True)
class RetimedPiece:
    """A piece traced with a stretch's time law: real local time [0, duration]."""

    kind: str
    source: Piece = field(repr=False)
    law: StretchLaw = field(repr=False)
    t_start: float  # real time of the piece's start within the stretch
    s_start: float  # nominal time of the piece's start within the stretch
    real_duration: float

    @property
    def duration(self) -> float:
        return self.real_duration

    def _local(self, t: ArrayLike) -> tuple[NDArray, NDArray, tuple[int, ...]]:
        t = np.asarray(t, dtype=float)
        s, sd = self.law.evaluate(self.t_start + np.clip(t.ravel(), 0.0, self.real_duration))
        return np.clip(s - self.s_start, 0.0, self.source.duration), sd, t.shape

    def state(self, t: ArrayLike) -> NDArray[np.float64]:
        s, _, shape = self._local(t)
        return self.source.state(s).reshape(*shape, 5)

    def inputs(self, t: ArrayLike) -> NDArray[np.float64]:
        s, sd, shape = self._local(t)
        return (self.source.inputs(s) * sd[:, None]).reshape(*shape, 2)

    def rotor_speeds(self, t: ArrayLike, c: float) -> NDArray[np.float64]:
        s, sd, shape = self._local(t)
        return (self.source.rotor_speeds(s, c) * sd[:, None]).reshape(*shape, 2)


@dataclass(frozen=True)
class BindingSeries:
    """Demand over limit of each limit (:data:`LIMITS`) along the executed time plan.

    Attributes
    ----------
    t : (N,)
        Real times [s].
    ratio : (N, 3)
        friction demand / (margin μ), |q̇| / (margin ctrlrange), torque / (margin forcerange).
    """

    t: NDArray[np.float64]
    ratio: NDArray[np.float64]

    @property
    def active(self) -> NDArray[np.intp]:
        """Index of the binding limit per sample, −1 where none is within :data:`ACTIVE_RATIO`."""
        if self.ratio.size == 0:
            return np.zeros(0, np.intp)
        i = np.argmax(self.ratio, axis=1)
        return np.where(self.ratio.max(axis=1) >= ACTIVE_RATIO, i, -1)

    def shares(self) -> dict[str, float]:
        """Fraction of the run's time during which each limit binds (and ``none``)."""
        if self.t.size < 2:
            return {n: 0.0 for n in (*LIMITS, "none")}
        dt = np.diff(self.t)
        act = self.active[:-1]
        total = float(dt.sum()) or 1.0
        out = {n: float(dt[act == i].sum() / total) for i, n in enumerate(LIMITS)}
        out["none"] = float(dt[act < 0].sum() / total)
        return out


# ----------------------------------------------------------------------------------------------
# Demand and the uniform time scale (the law "uniform")


def demand_of(
    s: PlanSample | None, step: float, plan: Plan, robot: SimRobot, time_scale: float
) -> dict:
    """What the plan samples ``s`` (uniform plan-time ``step``) played at ``time_scale`` ask of
    the robot (see :func:`plan_demand`)."""
    out = {"ctrlrange": robot.ctrl_limit, "forcerange": robot.force_limit, "mu": robot.mu}
    if s is None or s.t.shape[0] < 2:
        return out | {"friction": 0.0, "speed": 0.0, "force": 0.0}
    rot = orientation_matrix(s.state[:, 0], s.state[:, 1], s.state[:, 2])
    w = angular_velocity(rot, s.rotor_speeds, plan.params)
    wd = np.gradient(w, step, axis=0)
    qd = np.gradient(s.rotor_speeds, step, axis=0)
    s2 = time_scale * time_scale
    out["friction"] = float(robot.R * np.hypot(wd[:, 0], wd[:, 1]).max() / robot.gravity / s2)
    out["speed"] = float(np.abs(s.rotor_speeds).max() / time_scale)
    out["force"] = float(
        robot.physical.Jr * (np.abs(qd).max() + np.linalg.norm(wd, axis=1).max()) / s2
    )
    return out


def plan_demand(plan: Plan, robot: SimRobot, time_scale: float = 1.0) -> dict:
    """What the plan played at ``time_scale`` asks of the robot, on a plan-time grid of
    :data:`DEMAND_STEP`.

    ``friction``: the largest ``R |ω̇_h| / g`` (the horizontal contact force over the weight);
    ``speed``: the largest |q̇| [rad/s]; ``force``: ``Jr (|q̈| + |ω̇|)`` [N m], an estimate of the
    tendon force. ω is the reduced model's with the plan's own parameters.
    """
    if plan.duration <= 0:
        return demand_of(None, DEMAND_STEP, plan, robot, time_scale)
    t = np.arange(0.0, plan.duration + DEMAND_STEP, DEMAND_STEP)
    return demand_of(plan.sample(t), DEMAND_STEP, plan, robot, time_scale)


@dataclass(frozen=True)
class UniformChoice:
    """The uniform slow-down factor: the smallest of :data:`TIME_SCALES` that fits.

    Attributes
    ----------
    scale : float
        The smallest candidate that fits, or the largest candidate when none does.
    fits : bool
        Whether ``scale`` fits every limit.
    needed : float
        The smallest factor that fits (continuous), from the estimated demand.
    binding : str
        The limit that needs ``needed`` (:data:`LIMITS`).
    factors : dict
        Factor needed by each limit alone.
    """

    scale: float
    fits: bool
    needed: float
    binding: str
    factors: dict[str, float]

    @property
    def message(self) -> str:
        if self.fits:
            return f"uniform factor {self.scale:g} fits ({self.binding} binds at {self.needed:.3g})"
        return (
            f"no uniform factor up to {self.scale:g} fits: {self.binding} needs {self.needed:.3g}"
        )


def uniform_choice(
    plan: Plan,
    robot: SimRobot,
    limits: TimeLimits | None = None,
    *,
    candidates: tuple[float, ...] | None = None,
) -> UniformChoice:
    """The uniform time scale with the demand estimate of ``playback.plan_demand``: speeds scale
    with ``1/f``, accelerations (friction, torque) with ``1/f²``."""
    lim = limits_for(robot) if limits is None else limits
    cands = TIME_SCALES if candidates is None else tuple(candidates)
    d = plan_demand(plan, robot, 1.0)
    factors = {
        "friction": math.sqrt(d["friction"] / lim.friction),
        "speed": d["speed"] / lim.speed,
        "torque": math.sqrt(d["force"] / lim.torque),
    }
    binding = max(factors, key=factors.__getitem__)
    needed = factors[binding]
    for s in cands:
        if s >= needed * (1 - 1e-12):
            return UniformChoice(float(s), True, needed, binding, factors)
    return UniformChoice(float(cands[-1]), False, needed, binding, factors)


@dataclass(frozen=True)
class TimePlan:
    """A plan with its execution timing.

    Attributes
    ----------
    law : str
        ``"optimal"`` or ``"uniform"``.
    status : Status
    message : str
        Names the binding limit when infeasible.
    binding_limit : str or None
        The limit that makes the plan infeasible (or, for a uniform law, that sets the factor).
    plan : Plan
        What to play: the re-timed plan (optimal, played at ``time_scale`` 1) or the source plan
        (uniform, played at ``time_scale``). When infeasible, the source plan.
    time_scale : float
        Real time per ``plan`` time for playback.
    source : Plan
        The planned path with its original timing.
    limits : TimeLimits
    binding : BindingSeries
        Demand over limit along the executed motion (optimal law; empty for uniform).
    uniform : UniformChoice
        The uniform factor, for comparison.
    """

    law: str
    status: Status
    message: str
    binding_limit: str | None
    plan: Plan = field(repr=False)
    time_scale: float
    source: Plan = field(repr=False)
    limits: TimeLimits = field(repr=False)
    binding: BindingSeries = field(repr=False)
    uniform: UniformChoice

    @property
    def ok(self) -> bool:
        return self.status is Status.OK

    @property
    def executed_duration(self) -> float:
        """Seconds of motion when played (``plan.duration × time_scale``)."""
        return self.plan.duration * self.time_scale


def retime(plan: Plan, limits: TimeLimits, *, density: float = GRID_DENSITY):
    """Time-optimal re-timing of ``plan`` under ``limits`` (TOPP-RA per smooth stretch).

    Returns ``(retimed plan or None, binding series, infeasible limit or None)``.
    """
    c_cmd = plan.params.c
    stretches = _stretches(plan, c_cmd, limits.robot, check_finite("density", density))
    segs: dict[int, list[RetimedPiece]] = {}
    t_all, r_all = [], []
    t_off = 0.0
    for st in stretches:
        sol = _solve(st, limits)
        if sol is None:
            return None, BindingSeries(np.zeros(0), np.zeros((0, 3))), _binding_cause(st, limits)
        x, u = sol
        law = _law(st.grid, x, u)
        ends = np.append(st.starts[1:], st.grid[-1])
        for (i, j), s0, s1 in zip(st.members, st.starts, ends, strict=True):
            t0, t1 = law.time_at(s0), law.time_at(s1) if s1 < st.grid[-1] else law.duration
            piece = plan.segments[i].pieces[j]
            segs.setdefault(i, []).append(
                RetimedPiece(piece.kind, piece, law, t0, float(s0), t1 - t0)
            )
        t_all.append(t_off + law.t)
        r_all.append(_ratios(st.rates, st.slopes, u, x, limits))
        t_off += law.duration
    segments, t = [], 0.0
    for i, seg in enumerate(plan.segments):
        pieces = tuple(segs.get(i, ()))
        if not pieces:
            continue
        segments.append(Segment(seg.part, seg.iteration, t, pieces))
        t += sum(p.duration for p in pieces)
    retimed = Plan(params=plan.params, start=plan.start, segments=tuple(segments), timing="linear")
    series = BindingSeries(
        np.concatenate(t_all) if t_all else np.zeros(0),
        np.concatenate(r_all) if r_all else np.zeros((0, 3)),
    )
    return retimed, series, None


def time_plan(
    plan: Plan,
    robot: SimRobot,
    options: TimingOptions | None = None,
    *,
    time_scale: float | None = None,
    density: float = GRID_DENSITY,
) -> TimePlan:
    """The execution timing of ``plan`` on ``robot``.

    Parameters
    ----------
    plan : Plan
        The planned path (any timing law; only its path is used by ``"optimal"``).
    robot : SimRobot
        Friction, ``ctrlrange``, ``forcerange``, gravity, and k, c, Jr for (6).
    options : TimingOptions, optional
        The law and the margins. ``"optimal"``: time-optimal parametrisation under the limits
        (rest at both ends and where the path's tangent jumps). ``"uniform"``: the plan slowed
        down by one factor, the smallest of ``playback.TIME_SCALES`` that fits (or
        ``time_scale``).
    time_scale : float, optional
        With ``"uniform"``: this factor instead of the chosen one.
    density : float
        Grid intervals per second of nominal time.

    Returns
    -------
    TimePlan
        Never raises for an infeasible plan: the status is ``infeasible`` and ``binding_limit``
        names the limit (then ``plan`` is the source plan at the largest uniform factor).

    Raises
    ------
    ParameterError
        Bad margins, density or law (the message names it).
    """
    opts = TimingOptions() if options is None else options
    law = opts.law
    lim = limits_for(
        robot, friction_margin=opts.friction_margin, speed_margin=opts.speed_margin,
        force_margin=opts.force_margin,
    )  # fmt: skip
    uni = uniform_choice(plan, robot, lim)
    empty = BindingSeries(np.zeros(0), np.zeros((0, 3)))
    if law == "uniform":
        if time_scale is not None:
            scale = _margin("time_scale", time_scale)
            fits = all(f <= scale * (1 + 1e-12) for f in uni.factors.values())
            worst = max(uni.factors, key=uni.factors.__getitem__)
            status = Status.OK if fits else Status.INFEASIBLE
            msg = (
                f"uniform factor {scale:g} given"
                if fits
                else f"uniform factor {scale:g} given, but {worst} needs {uni.factors[worst]:.3g}"
            )
            return TimePlan("uniform", status, msg, None if fits else worst, plan, scale, plan,
                            lim, empty, uni)  # fmt: skip
        status = Status.OK if uni.fits else Status.INFEASIBLE
        return TimePlan("uniform", status, uni.message, None if uni.fits else uni.binding, plan,
                        uni.scale, plan, lim, empty, uni)  # fmt: skip
    retimed, series, cause = retime(plan, lim, density=density)
    if retimed is None:
        msg = f"{Status.INFEASIBLE.message}: {cause} binds"
        return TimePlan("optimal", Status.INFEASIBLE, msg, cause, plan, uni.scale, plan,
                        lim, series, uni)  # fmt: skip
    msg = (
        f"time-optimal: {retimed.duration:.4g} s of motion (uniform factor {uni.scale:g}: "
        f"{uni.scale * plan.duration:.4g} s)"
    )
    return TimePlan("optimal", Status.OK, msg, None, retimed, 1.0, plan, lim, series, uni)


# ----------------------------------------------------------------------------------------------
# Report


def time_plan_report(tp: TimePlan, *, max_points: int = REPORT_POINTS) -> dict:
    """Plain data for a report: executed duration, the binding limit over time, and the
    comparison with the uniform factor."""
    b = tp.binding
    if b.t.size and max_points > 0:
        idx = np.arange(0, b.t.size, max(1, math.ceil(b.t.size / max_points)))
        if idx[-1] != b.t.size - 1:
            idx = np.append(idx, b.t.size - 1)
    else:  # no series (max_points 0, or a uniform law)
        idx = np.zeros(0, np.intp)
    act = b.active
    uni = tp.uniform
    return {
        "law": tp.law,
        "status": tp.status.value,
        "message": tp.message,
        "binding_limit": tp.binding_limit,
        "executed_duration": tp.executed_duration,
        "planned_duration": tp.source.duration,
        "margins": {"friction": tp.limits.friction_margin, "speed": tp.limits.speed_margin,
                    "force": tp.limits.force_margin},
        "limits": {"mu": tp.limits.mu, "ctrlrange": tp.limits.ctrlrange,
                   "forcerange": tp.limits.forcerange},
        "uniform": {"scale": uni.scale, "fits": uni.fits, "needed": uni.needed,
                    "binding": uni.binding, "factors": dict(uni.factors),
                    "duration": uni.scale * tp.source.duration},
        "speedup_vs_uniform": (uni.scale * tp.source.duration / tp.executed_duration
                               if tp.executed_duration > 0 else None),
        "binding_shares": b.shares(),
        "binding_series": {
            "limits": list(LIMITS),
            "t": b.t[idx].tolist(),
            "ratio": b.ratio[idx].tolist(),
            "active": [LIMITS[i] if i >= 0 else "none" for i in act[idx]],
        },
    }  # fmt: skip


def plot_binding(tp: TimePlan, path: str | Path) -> Path:
    """PNG of demand over limit for each limit along the executed motion, the binding one
    marked; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ...app.atomic import write_atomic

    b = tp.binding
    fig, ax = plt.subplots(figsize=(9, 3.2), dpi=110)
    colours = ("tab:red", "tab:blue", "tab:green")
    for i, (name, col) in enumerate(zip(LIMITS, colours, strict=True)):
        if b.t.size:
            ax.plot(b.t, b.ratio[:, i], color=col, lw=0.8, label=name)
    if b.t.size:
        act = b.active
        for i, col in enumerate(colours):
            m = act == i
            ax.fill_between(b.t, 1.02, 1.08, where=m, color=col, step="post", lw=0)
    ax.set_ylim(0, 1.1)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("demand / limit")
    ax.set_title(
        f"{tp.law} time plan: {tp.executed_duration:.1f} s "
        f"(uniform factor {tp.uniform.scale:g}: {tp.uniform.scale * tp.source.duration:.1f} s)"
    )
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    p = Path(path)
    write_atomic(p, buf.getvalue())
    return p
