"""The time-optimal execution of a planned path within the limits (TOPP-RA).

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

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..orientation import orientation_matrix
from ..params import RobotParams, check_finite
from ..plan import Piece, Plan, Segment, piece_sample
from .limits import LIMITS, PathRates, TimeLimits

#: Grid intervals per second of nominal time (and at least this many per piece).
GRID_DENSITY = 400.0
MIN_GRID = 40
#: Relative jump of the path tangent q' above which a joint of pieces is a stop (ṡ = 0).
JOINT_TOLERANCE = 1e-6
#: A limit counts as active (binding) at a grid point when its ratio is at least this.
ACTIVE_RATIO = 0.98


# ----------------------------------------------------------------------------------------------
# Path coefficients


def _rates(piece: Piece, t: NDArray, c_cmd: float, robot: RobotParams) -> NDArray[np.float64]:
    """Per nominal time, the :class:`~sphere_rotors.planning.timing.limits.PathRates` stacked
    (N, 7): q' (the commanded pair speeds, plan's c), w (world ω per unit ṡ, robot's k and c) and
    the body rates n_i · w + q_i'."""
    x = piece.state(t)
    q = piece.rotor_speeds(t, c_cmd)
    rot = orientation_matrix(x[:, 0], x[:, 1], x[:, 2])
    h = q[:, 0, None] * rot[:, :, 0] + q[:, 1, None] * rot[:, :, 1]
    w = -robot.c * h * np.array([1.0, 1.0, robot.k])
    body = np.einsum("nji,nj->ni", rot, w)[:, :2] + q
    return PathRates.stack(q, w, body)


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
    rates: PathRates  # (2, N+1, ...): left and right evaluations
    slopes: PathRates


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
        rates = PathRates.of(np.stack([np.concatenate(left_r), np.concatenate(right_r)]))
        slopes = PathRates.of(np.stack([np.concatenate(left_s), np.concatenate(right_s)]))
        out.append(_Stretch(tuple((i, j) for i, j, _ in g), starts, grid, rates, slopes))
    return out


def _coefficients(
    rates: PathRates, slopes: PathRates, limits: TimeLimits
) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """The LP of one stretch: the second-order rows ``a s̈ + b ṡ² ≤ g`` of every limit that has
    some (both sides of each grid point) and the bound on ṡ² at each grid point. Returns
    a (N+1, m), b (N+1, m), g (m,), xmax (N+1,)."""
    a, b, g = limits.rows(rates, slopes)
    return a, b, g, limits.speed.squared_speed_bound(rates)


def _ratios(
    rates: PathRates, slopes: PathRates, u: NDArray, x: NDArray, limits: TimeLimits
) -> NDArray[np.float64]:
    """Demand / bound of each limit (:data:`LIMITS` order) at the grid points, (N+1, 3): the
    larger of the left and right evaluations."""
    out = np.zeros((x.shape[0], len(LIMITS)))
    for side in (0, 1):
        r, s = rates.side(side), slopes.side(side)
        out = np.maximum(out, np.stack([lim.ratio(r, s, u, x) for lim in limits], -1))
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
            G = np.broadcast_to(g, (n, g.shape[-1])).copy()  # g: per row, or per point and row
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


def _toppra_speeds(grid, a, b, g, xmax) -> NDArray[np.float64] | None:
    """ṡ on the grid from TOPP-RA's seidel solver, or None (infeasible, or not finite)."""
    import toppra.algorithm as algo

    logging.getLogger("toppra").setLevel(logging.ERROR)
    inst = algo.TOPPRA([_constraint(a, b, g, xmax, grid)], _Path(grid), gridpoints=grid,
                       solver_wrapper="seidel")  # fmt: skip
    _, sd, _ = inst.compute_parameterization(0.0, 0.0)
    return sd if sd is not None and np.all(np.isfinite(sd)) else None


def _solve_rows(grid, a, b, g, xmax) -> tuple[NDArray, NDArray] | None:
    """TOPP-RA (seidel LP solver) from rest to rest under the rows ``a s̈ + b ṡ² ≤ g`` and the
    ṡ² bound; None when infeasible.

    Where the rows' coefficients differ by orders of magnitude, the seidel LP can return NaN
    for a set that is not empty: robustness case 101's final heading correction (Δψ 1.4e-4,
    coefficients 1e-5 to 0.8 at one grid point, ṡ² bounds near 1e5) was reported infeasible,
    "friction binds", and the closed loop failed there, while a slower timing was plainly
    feasible. Such a result is solved again with every row scaled to unit norm (the same
    constraints), so a timing that solves at once is unchanged to the bit.
    """
    sd = _toppra_speeds(grid, a, b, g, xmax)
    if sd is None:
        norm = np.hypot(a, b)
        norm = np.where(norm > 1e-12 * max(float(norm.max(initial=0.0)), 1e-300), norm, 1.0)
        sd = _toppra_speeds(grid, a / norm, b / norm, np.broadcast_to(g, a.shape) / norm, xmax)
    if sd is None:
        return None
    x = sd**2
    x[0] = x[-1] = 0.0
    u = np.diff(x) / (2 * np.diff(grid))  # consistent with x exactly (s̈ per interval)
    return x, np.append(u, 0.0)


def _binding_cause(stretch: _Stretch, limits: TimeLimits) -> str:
    """Which limit alone makes a stretch infeasible (or ``combination``)."""
    alone = [
        (lim, limits.rows(stretch.rates, stretch.slopes, (lim,))) for lim in limits.second_order
    ]
    for lim, (_, _, g) in alone:
        if not np.all(g > 0):
            return lim.name
    big = np.full(stretch.grid.shape, 1e12)
    for lim, (a, b, g) in alone:
        if _solve_rows(stretch.grid, a, b, g, big) is None:
            return lim.name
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

    def sample(self, t: ArrayLike, c: float) -> tuple[NDArray, NDArray, NDArray]:
        """The three at once, through the source's :func:`~..plan.piece_sample`."""
        s, sd, shape = self._local(t)
        x, u, q = piece_sample(self.source, s, c)
        return (x.reshape(*shape, 5), (u * sd[:, None]).reshape(*shape, 2),
                (q * sd[:, None]).reshape(*shape, 2))  # fmt: skip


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


def retime(plan: Plan, limits: TimeLimits, *, density: float = GRID_DENSITY):
    """Time-optimal re-timing of ``plan`` under ``limits`` (TOPP-RA per smooth stretch).

    Returns ``(retimed plan or None, binding series, infeasible limit or None)``. The path's
    angular velocity uses ``limits.robot`` (the physical robot's k and c); the commands, the
    plan's own c.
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
