"""Iterative steering on the nilpotent approximation, Section III-B.

Each iteration computes geometric-phase circle controls from the nilpotent approximation at the
current state and applies them to the *original* model (12), integrated exactly by
:mod:`sphere_rotors.quadrature`. First part: the heading ψ, (32)-(38); second part: the position
(x, y), (41)-(55). One iteration, with either step law, is :func:`steering_iteration`: it is public
so that closed-loop steering can call it with a measured state.

Two laws choose the step ratio η of the sub-goal ``x_i + η (x_f − x_i)``:

``"constant"``
    The paper's law (Section III-B): the same η at every iteration (optionally capped by
    ``max_step``). It converges only while η times the distance stays where the nilpotent
    approximation is accurate (measured: a few metres).
``"auto"`` (default)
    The globally convergent variant the paper mentions (Section III-B, comment 1; its refs. to
    Lucibello and Oriolo, Automatica 2001, and Oriolo and Vendittelli, IEEE T-RO 2005): the
    homogeneous size of every step is bounded by a radius ρ (the circle radius r/ω in the (ϑ, ϕ)
    plane), η_k is the largest ratio ≤ ``eta_max`` that respects it, and the step is accepted only
    if the *original* model, integrated exactly, removes at least ``contraction`` × the decrease
    the nilpotent approximation predicts; otherwise ρ is shrunk and the iteration redone (nothing
    is executed while planning). ρ grows back after steps that follow the prediction well. See
    :func:`steering_iteration` for the derivation and where it departs from the references.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..model import rotor_speeds_from_inputs
from ..params import ParameterError, RobotParams, check_finite
from ..quadrature import (
    MIN_DEGREE,
    SERIES_TOL,
    ChebyshevPath,
    QuadratureError,
    _antiderivative,
    _coefficients,
    _lobatto,
    integrate_triangular,
)
from ..status import Status

HALF_PI = 0.5 * math.pi
#: Largest degree of the precomputed-matrix path of :func:`integrate_circle`.
FAST_MAX_DEGREE = 256


#: Step laws of :class:`SteeringOptions` (``eta_law``).
ETA_LAWS = ("auto", "constant")
#: Automatic law: ρ is multiplied by this (and capped below the rejected circle's radius) after a
#: rejected candidate ...
RHO_SHRINK = 0.7
#: ... and by this (up to ``max_radius``) after a step that removed at least
#: :data:`GOOD_FRACTION` of the predicted decrease while ρ limited it.
RHO_GROW = 1.25
GOOD_FRACTION = 0.75
#: Candidates rejected in a row before an automatic-law part gives up (ρ is then below
#: max_radius × 0.7⁶⁰ ≈ 5e-10 max_radius: no step the nilpotent approximation can predict
#: decreases the error).
MAX_BACKTRACKS = 60
#: Automatic-law budget: this many times the iterations the run would need at the pace of its
#: first step, plus :data:`BUDGET_SLACK` (see :func:`iteration_budget`).
BUDGET_FACTOR = 4
BUDGET_SLACK = 50
#: A part whose budget would exceed this stops after its first step with ``MAX_ITERATIONS``
#: (the step bound allows too little progress per iteration; the message says how many were
#: needed), instead of planning for minutes.
MAX_BUDGET = 20_000


@dataclass(frozen=True)
class SteeringOptions:
    """Options of the iterative steering (Section III-B).

    Attributes
    ----------
    eta_law : str
        ``"auto"`` (default): the automatic step law, globally convergent (see
        :func:`steering_iteration`); ``"constant"``: the paper's constant η.
    eta : float
        Constant step ratio η ∈ (0, 1] of the sub-goal ``x_i + η (x_f − x_i)`` (constant law).
    eta_max : float
        Largest step ratio η_k ∈ (0, 1] of the automatic law (default 1: aim at the goal itself
        once it is within the step bound, where the error contracts faster than linearly).
    max_radius : float
        Automatic law: largest step bound ρ, the circle radius r/ω [rad] in the (ϑ, ϕ) plane
        (0 < ρ < π/4, so that every circle stays off the singular line). Default 0.5.
    contraction : float
        Automatic law: a step is accepted when the original model removes at least this fraction
        of the error decrease η_k · e the nilpotent approximation predicts, i.e.
        ``e_{k+1} ≤ (1 − contraction · η_k) e_k``. In (0, 1); default 0.5.
    dT : float
        Time ΔT of one circle [s]; ω = 2π/ΔT. A heading iteration lasts ΔT, a position one 2ΔT.
    tol : float
        Stopping tolerance: |ψ − ψf| in the first part, ‖(x, y) − (xf, yf)‖ in the second.
    max_iterations : int
        Iteration cap per part of the constant law. The automatic law derives its budget from
        the distance and the step bound instead (:func:`iteration_budget`).
    stall_iterations : int
        Constant law: declare divergence when the error has not reached a new minimum for this
        many iterations (the automatic law decreases the error at every accepted step).
    divergence_factor : float
        Constant law: declare divergence at once when the error exceeds this multiple of the
        initial error.
    max_step : float or None
        Constant law: optional cap on the length of one step towards the sub-goal: |ψ_i^d − ψ_i|
        [rad] in the heading part, ‖(x_i^d, y_i^d) − (x_i, y_i)‖ [m] in the position part.
        ``None`` (default) is the paper's constant-η law.
    """

    eta: float = 0.6
    dT: float = 1.0
    tol: float = 1e-3
    max_iterations: int = 100
    stall_iterations: int = 8
    divergence_factor: float = 10.0
    max_step: float | None = None
    eta_law: str = "auto"
    eta_max: float = 1.0
    max_radius: float = 0.5
    contraction: float = 0.5

    def __post_init__(self) -> None:
        for name in ("eta", "eta_max"):
            v = check_finite(name, getattr(self, name))
            if not 0.0 < v <= 1.0:
                raise ParameterError(f"{name} must be in (0, 1], got {v}")
        if check_finite("dT", self.dT) <= 0.0:
            raise ParameterError(f"dT must be positive, got {self.dT}")
        if check_finite("tol", self.tol) <= 0.0:
            raise ParameterError(f"tol must be positive, got {self.tol}")
        for name in ("max_iterations", "stall_iterations"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
                raise ParameterError(f"{name} must be a positive integer, got {v!r}")
        if check_finite("divergence_factor", self.divergence_factor) <= 1.0:
            raise ParameterError("divergence_factor must be greater than 1")
        if self.max_step is not None and check_finite("max_step", self.max_step) <= 0.0:
            raise ParameterError(f"max_step must be positive, got {self.max_step}")
        if self.eta_law not in ETA_LAWS:
            raise ParameterError(f"eta_law must be one of {ETA_LAWS}, got {self.eta_law!r}")
        if not 0.0 < check_finite("max_radius", self.max_radius) < 0.5 * HALF_PI:
            raise ParameterError(f"max_radius must be in (0, π/4), got {self.max_radius}")
        if not 0.0 < check_finite("contraction", self.contraction) < 1.0:
            raise ParameterError(f"contraction must be in (0, 1), got {self.contraction}")

    @property
    def omega(self) -> float:
        return 2.0 * math.pi / self.dT

    def step_ratio(self, distance: float) -> float:
        """η of the constant law, reduced where ``max_step`` caps the step η · distance."""
        if self.max_step is None or self.eta * distance <= self.max_step:
            return self.eta
        return self.max_step / distance


# --------------------------------------------------------------------------------------------
# Circle controls and the pieces of path they produce


@dataclass(frozen=True)
class Circle:
    """Inputs ``u(t) = r (cos(θ + σ ω t), sin(θ + σ ω t))`` on ``t ∈ [0, 2π/ω]``, (33)-(34), (43)-(46).

    In the (ϑ, ϕ) plane this traces a circle of radius r/ω through the start point,
    counter-clockwise for σ = +1.
    """

    r: float
    theta: float
    sigma: float
    omega: float

    @property
    def duration(self) -> float:
        return 2.0 * math.pi / self.omega

    def inputs(self, t: ArrayLike) -> NDArray[np.float64]:
        a = self.theta + self.sigma * self.omega * np.asarray(t, dtype=float)
        return self.r * np.stack([np.cos(a), np.sin(a)], -1)

    def angles(self, t: ArrayLike) -> NDArray[np.float64]:
        """Closed-form (ϑ − ϑ0, ϕ − ϕ0) along the circle, (35)-(36), (47)-(50)."""
        a = self.theta + self.sigma * self.omega * np.asarray(t, dtype=float)
        rho = self.r / (self.sigma * self.omega)
        return np.stack(
            [rho * (np.sin(a) - math.sin(self.theta)), rho * (math.cos(self.theta) - np.cos(a))], -1
        )

    @property
    def excursion(self) -> tuple[float, float]:
        """Largest |ϑ − ϑ0| and |ϕ − ϕ0| along the circle (the text's (39), (56) use r/ω for both)."""
        rho = abs(self.r / self.omega)
        return rho * (1 + abs(math.sin(self.theta))), rho * (1 + abs(math.cos(self.theta)))


@dataclass(frozen=True)
class CirclePiece:
    """One circle of inputs applied to the original model, with the exact path it produces."""

    kind: str  # "heading", "position_a" (43)-(44) or "position_b" (45)-(46)
    circle: Circle
    path: ChebyshevPath

    @property
    def duration(self) -> float:
        return self.circle.duration

    def state(self, t: ArrayLike) -> NDArray[np.float64]:
        return self.path(t)

    def inputs(self, t: ArrayLike) -> NDArray[np.float64]:
        return self.circle.inputs(t)

    def rotor_speeds(self, t: ArrayLike, c: float) -> NDArray[np.float64]:
        return rotor_speeds_from_inputs(self.path(t), self.circle.inputs(t), c)


@dataclass(frozen=True)
class IterationLog:
    """One steering iteration: what was aimed at, the controls, and where the original model went.

    ``subgoal`` is ψ_i^d (heading) or (x_i^d, y_i^d) (position); ``target`` its image in the
    privileged coordinates, Ψ_i^d of (32) or (X_i^d, Y_i^d) of (41)-(42). ``theta`` is θ_i of (55)
    (0 in the heading part) and ``sigma`` σ_i (+1 in the position part).
    """

    part: str
    index: int
    start_state: tuple[float, ...]
    subgoal: tuple[float, ...]
    target: tuple[float, ...]
    r: float
    theta: float
    sigma: float
    end_state: tuple[float, ...]
    error_before: float
    error: float
    excursion: tuple[float, float]
    paper_bound_ok: bool
    pieces: tuple[CirclePiece, ...] = field(repr=False, compare=False)
    eta: float = float("nan")
    rho: float = float("inf")
    rejected: int = 0


@dataclass(frozen=True)
class PartResult:
    """Result of one steering part: status, iteration log and end state.

    ``budget`` is the iteration cap the part ran with (``max_iterations`` for the constant law,
    :func:`iteration_budget` for the automatic one) and ``rejected`` the number of candidate
    iterations the automatic law integrated and rejected (they are not in the plan).
    """

    name: str
    status: Status
    message: str
    start_state: tuple[float, ...]
    end_state: tuple[float, ...]
    error: float
    iterations: tuple[IterationLog, ...]
    warnings: tuple[str, ...] = ()
    budget: int = 0
    rejected: int = 0
    eta_law: str = "constant"

    @property
    def converged(self) -> bool:
        return self.status is Status.CONVERGED


# --------------------------------------------------------------------------------------------
# Single iterations


def _south_pole_state(state: ArrayLike) -> NDArray[np.float64]:
    s = np.asarray(state, dtype=float)
    if s.shape != (5,) or not all(map(math.isfinite, s.tolist())):
        raise ParameterError(f"state must be 5 finite numbers (ϑ, ϕ, ψ, x, y), got {s}")
    return s


def _gamma_xy(psi0: float, params: RobotParams, d: NDArray[np.float64]) -> tuple[float, float]:
    """Γ_xy d, the (z4, z5) block of (18)-(20) (:func:`~sphere_rotors.nilpotent.gamma_matrix`)
    applied to a displacement, in scalar arithmetic (γ44 = −γ55 = a sin ψ0 / R,
    γ45 = γ54 = a cos ψ0 / R, a = 1/(1 − 3k))."""
    a = 1.0 / (1.0 - 3.0 * params.k)
    sn, cs = math.sin(psi0), math.cos(psi0)
    g44, g45 = a * sn / params.R, a * cs / params.R
    dx, dy = float(d[0]), float(d[1])
    return g44 * dx + g45 * dy, g45 * dx + (-g44) * dy


def heading_step(
    state: ArrayLike,
    psi_goal: float,
    params: RobotParams,
    options: SteeringOptions,
    eta: float | None = None,
) -> tuple[Circle, float, float]:
    """Controls of one heading iteration, eqs. (32)-(38), with step ratio ``eta`` (default: the
    constant law's, ``options.step_ratio``).

    Returns
    -------
    circle : Circle
        r_i = ω √(|Ψ_i^d|/π), σ_i = sign Ψ_i^d (this is sign(ψf − ψi) of the text when k > 1/2; for
        the hypothetical k = 0, 2k − 1 < 0 reverses it).
    subgoal : float
        ψ_i^d = ψ_i + η (ψf − ψi).
    target : float
        Ψ_i^d = γ33 η (ψf − ψi) = η (ψf − ψi)/(2k − 1), eq. (32).
    """
    s = _south_pole_state(state)
    dpsi = float(psi_goal) - s[2]
    if eta is None:
        eta = options.step_ratio(abs(dpsi))
    target = eta * dpsi / (2.0 * params.k - 1.0)
    sigma = 1.0 if target >= 0.0 else -1.0
    w = options.omega
    return (
        Circle(r=w * math.sqrt(abs(target) / math.pi), theta=0.0, sigma=sigma, omega=w),
        (s[2] + eta * dpsi),
        target,
    )


def position_step(
    state: ArrayLike,
    xy_goal: ArrayLike,
    params: RobotParams,
    options: SteeringOptions,
    eta: float | None = None,
) -> tuple[Circle, Circle, tuple[float, float], tuple[float, float]]:
    """Controls of one position iteration (figure eight), eqs. (41)-(55) re-derived, with step
    ratio ``eta`` (default: the constant law's, ``options.step_ratio``).

    The sub-goal's image in the privileged coordinates at the current state (expansion point
    ψ0 = ψ_i) is (X, Y) = (z4, z5) of (24)-(25), (41)-(42). Integrating the nilpotent system under
    (43)-(46) gives (z4, z5) = 2π (r/ω)³ (−sin θ, cos θ), hence

    .. math:: r = ω \\left(\\frac{\\sqrt{X^2 + Y^2}}{2π}\\right)^{1/3}, \\qquad θ = \\operatorname{atan2}(−X, Y).

    Returns
    -------
    first, second : Circle
        The counter-clockwise (43)-(44) and clockwise (45)-(46) circles.
    subgoal : (float, float)
    target : (float, float)
        (X_i^d, Y_i^d).
    """
    s = _south_pole_state(state)
    goal = np.asarray(xy_goal, dtype=float)
    if eta is None:
        eta = options.step_ratio(float(np.hypot(*(goal - s[3:5]))))
    sub = s[3:5] + eta * (goal - s[3:5])
    X, Y = _gamma_xy(s[2], params, sub - s[3:5])
    w = options.omega
    r = w * (math.hypot(X, Y) / (2.0 * math.pi)) ** (1.0 / 3.0)
    theta = math.atan2(-X, Y)
    first = Circle(r=r, theta=theta, sigma=1.0, omega=w)
    second = Circle(r=r, theta=theta, sigma=-1.0, omega=w)
    return first, second, (float(sub[0]), float(sub[1])), (float(X), float(Y))


def heading_paper_bound(eta: float, dpsi: float, k: float) -> bool:
    """Lower-hemisphere condition (39) as printed: η |ψf − ψi| / (|2k − 1| π) < π²/4.

    It bounds r/ω by π/2, but the heading circle passes through its start point, so |ϕ| reaches
    2r/ω: the bound is necessary, not sufficient. The planner checks the exact excursion too.
    """
    return eta * abs(dpsi) / (abs(2 * k - 1) * math.pi) < HALF_PI**2


def position_paper_bound(eta: float, distance: float, k: float, R: float) -> bool:
    """Lower-hemisphere condition (57) as printed: η / R < π⁴ |3k − 1| / (32 d), d the distance
    to the goal.

    (57) follows from ∛(√(X² + Y²)/2π) < π/4, i.e. from keeping the whole circle (diameter 2r/ω)
    below π/2, which is stricter than (56) as printed (r/ω < π/2). The planner checks the exact
    excursion of every circle as well (``Circle.excursion``).
    """
    return distance == 0.0 or eta / R < math.pi**4 * abs(3 * k - 1) / (32.0 * distance)


# --------------------------------------------------------------------------------------------
# One iteration of either law


PARTS = ("heading", "position")


def _tup(x: ArrayLike) -> tuple[float, ...]:
    return tuple(np.asarray(x, dtype=float).ravel().tolist())


def _goal(part: str, goal: ArrayLike | float) -> float | NDArray[np.float64]:
    if part == "heading":
        return check_finite("psi_goal", goal)  # type: ignore[arg-type]
    if part != "position":
        raise ParameterError(f"part must be one of {PARTS}, got {part!r}")
    g = np.asarray(goal, dtype=float)
    if g.shape != (2,) or not np.all(np.isfinite(g)):
        raise ParameterError(f"xy_goal must be two finite numbers, got {goal!r}")
    return g


def part_error(part: str, state: ArrayLike, goal: ArrayLike | float) -> float:
    """Error a part steers to zero: |ψf − ψ| (heading) or ‖(x, y) − (xf, yf)‖ (position)."""
    s = np.asarray(state, dtype=float)
    if part == "heading":
        return abs(float(goal) - float(s[2]))  # type: ignore[arg-type]
    g = np.asarray(goal, dtype=float)
    return float(math.hypot(s[3] - g[0], s[4] - g[1]))


def _full_target(part: str, state: NDArray, goal, params: RobotParams) -> float:
    """|target| of the nilpotent step that aims at the goal itself (η = 1): |Ψ^d| = |Δψ|/|2k − 1|
    by (32), or ‖(X^d, Y^d)‖ = ‖Γ_xy Δ(x, y)‖ = ‖Δ(x, y)‖/(R |3k − 1|) by (41)-(42)."""
    if part == "heading":
        return abs(float(goal) - state[2]) / abs(2.0 * params.k - 1.0)
    return math.hypot(*_gamma_xy(state[2], params, np.asarray(goal) - state[3:5]))


def step_radius(part: str, target: float) -> float:
    """Circle radius r/ω [rad] of a step with nilpotent target of size ``target``: the step's
    homogeneous size. Heading (37): |Ψ| = π (r/ω)², so r/ω = √(|Ψ|/π) (weight 2 of z3); position
    (51)-(53): ‖(X, Y)‖ = 2π (r/ω)³, so r/ω = ∛(‖(X, Y)‖/2π) (weight 3 of z4, z5)."""
    if part == "heading":
        return math.sqrt(abs(target) / math.pi)
    return (abs(target) / (2.0 * math.pi)) ** (1.0 / 3.0)


def _target_for_radius(part: str, rho: float) -> float:
    return math.pi * rho**2 if part == "heading" else 2.0 * math.pi * rho**3


@dataclass(frozen=True)
class Iteration:
    """One steering iteration computed by :func:`steering_iteration`.

    Attributes
    ----------
    part : str
        ``"heading"`` or ``"position"``.
    status : Status or None
        ``None`` when a step was produced (``accepted``); otherwise why not: ``SINGULAR`` (constant
        law: the circle would reach the singular line) or ``DIVERGED`` (automatic law: no step of
        any size down to ``max_radius`` · 0.7⁶⁰ decreased the error by the required factor).
    message : str
        Why not, when ``status`` is set; empty otherwise.
    start_state, end_state : tuple of float
        Where the iteration starts and where the original model (12) goes under its circles
        (``end_state == start_state`` when no step was produced).
    error_before, error : float
        Part error (:func:`part_error`) at the start and at the end.
    eta : float
        Step ratio η_k used for the sub-goal ``x_i + η_k (x_f − x_i)``.
    rho, next_rho : float
        Step bound ρ (circle radius r/ω) the step respected, and the one to start the next
        iteration with (``inf`` for the constant law).
    subgoal, target : tuple of float
        ψ_i^d or (x_i^d, y_i^d), and Ψ_i^d of (32) or (X_i^d, Y_i^d) of (41)-(42).
    circles : tuple of Circle
        One (heading) or two (figure eight) circles.
    pieces : tuple of CirclePiece
        The circles integrated exactly on the original model (empty when no step was produced).
    theta, sigma : float
        θ_i of (55) (0 in the heading part) and σ_i.
    excursion : (float, float)
        Largest |ϑ|, |ϕ| along the circles (exact).
    paper_bound_ok : bool
        The paper's hemisphere bound, (39) or (57), at the constant law's η.
    rejected : int
        Candidate steps integrated and rejected before this one (automatic law).
    degree : int
        Chebyshev degree to start the next integration with.
    """

    part: str
    status: Status | None
    message: str
    start_state: tuple[float, ...]
    end_state: tuple[float, ...]
    error_before: float
    error: float
    eta: float
    rho: float
    next_rho: float
    subgoal: tuple[float, ...]
    target: tuple[float, ...]
    circles: tuple[Circle, ...] = field(repr=False)
    pieces: tuple[CirclePiece, ...] = field(repr=False)
    theta: float
    sigma: float
    excursion: tuple[float, float]
    paper_bound_ok: bool
    rejected: int
    degree: int

    @property
    def accepted(self) -> bool:
        return self.status is None

    def log(self, index: int) -> IterationLog:
        """The iteration as an entry of :attr:`PartResult.iterations`."""
        return IterationLog(
            part=self.part, index=index, start_state=self.start_state, subgoal=self.subgoal,
            target=self.target, r=float(self.circles[0].r), theta=self.theta, sigma=self.sigma,
            end_state=self.end_state, error_before=self.error_before, error=self.error,
            excursion=self.excursion, paper_bound_ok=self.paper_bound_ok, pieces=self.pieces,
            eta=self.eta, rho=self.rho, rejected=self.rejected,
        )  # fmt: skip


def _candidate(part, s, goal, params, options, eta):
    """Circles, sub-goal, target, θ, σ and the paper's bound for one step of ratio ``eta``."""
    if part == "heading":
        circle, sub, target = heading_step(s, goal, params, options, eta)
        ok = heading_paper_bound(options.eta, goal - s[2], params.k)
        return (circle,), (sub,), (target,), 0.0, circle.sigma, ok
    a, b, sub, target = position_step(s, goal, params, options, eta)
    ok = position_paper_bound(options.eta, part_error(part, s, goal), params.k, params.R)
    return (a, b), sub, target, a.theta, 1.0, ok


@functools.lru_cache(maxsize=16)
def _circle_matrices(n: int) -> tuple[NDArray[np.float64], ...]:
    """Linear maps of :func:`~sphere_rotors.quadrature.integrate_triangular` at degree ``n`` as
    matrices, built from the quadrature module's own routines applied to the identity: the
    Lobatto nodes x_j; ``Dt``, values → the Chebyshev coefficients the stopping rule looks at
    (the last three, m = n − 2 … n, and m = n/2 − 3 … n/2 − 1, the tail a series of half the
    degree would have); ``P``, values → coefficients of the antiderivative (zero at x = −1);
    ``E``, coefficients of degree n + 1 → values at the nodes."""
    eye = np.eye(n + 1)
    x = _lobatto(n)
    D = _coefficients(eye).T  # (n+1, n+1): a = D v
    h = n // 2
    Dt = D[[n - 2, n - 1, n, h - 3, h - 2, h - 1]]
    P = _antiderivative(D.T).T  # (n+2, n+1): b = P v
    E = np.cos(np.outer(np.arange(n + 1), np.arange(n + 2)) * np.pi / n)  # T_m(x_j)
    # One product gives the antiderivative (rows 0 … n + 1) and the tails (the last 6 rows).
    return x + 1.0, np.ascontiguousarray(np.vstack([P, Dt])), E


def _integrate_circle(
    circle: Circle, x0: NDArray[np.float64], params: RobotParams, degree: int
) -> tuple[ChebyshevPath, int]:
    """:func:`integrate_circle` and the degree to start the next (similar) circle with: half
    the resolved degree when the half-degree tail already met the stopping rule."""
    k, R = params.k, params.R
    T = circle.duration
    half = 0.5 * T
    n = degree
    scale = SERIES_TOL * max(1.0, float(np.abs(x0).max())) / half
    r, th0, w = circle.r, circle.theta, circle.sigma * circle.omega
    rho = r / w
    s0, c0 = math.sin(th0), math.cos(th0)
    while n <= FAST_MAX_DEGREE:
        xp1, PD, E = _circle_matrices(n)
        a = th0 + (w * half) * xp1
        ca, sa = np.cos(a), np.sin(a)
        ph = x0[1] + rho * (c0 - ca)  # (35)-(36): ϑ, ϕ along the circle in closed form
        cph = np.cos(ph)
        m1 = np.empty((n + 1, 3))
        m1[:, 0] = u1 = r * ca
        m1[:, 1] = u2 = r * sa
        m1[:, 2] = (1.0 - k) * np.sin(ph) * u1 + k * np.tan(x0[0] + rho * (sa - s0)) / cph * u2
        f1 = PD @ m1
        t1 = np.abs(f1[-6:])
        tail = float(t1[:3].max())
        if not tail < scale:  # also NaN
            if not math.isfinite(tail):
                break
            n *= 2
            continue
        f1 = f1[:-6] * half
        ps = x0[2] + E @ f1[:, 2]
        sps, cps = np.sin(ps), np.cos(ps)
        m2 = np.empty((n + 1, 2))
        m2[:, 0] = R * (-cph * cps * u1 + sps * u2)
        m2[:, 1] = R * (cph * sps * u1 + cps * u2)
        f2 = PD @ m2
        t2 = np.abs(f2[-6:])
        tail = float(t2[:3].max())
        if not tail < scale:
            if not math.isfinite(tail):
                break
            n *= 2
            continue
        coef = np.empty((5, n + 2))
        coef[:3] = f1.T
        coef[3:] = (f2[:-6] * half).T
        coef[:, 0] += x0  # T0 = 1: add the initial values
        lower = n > MIN_DEGREE and max(float(t1[3:].max()), float(t2[3:].max())) < scale
        return ChebyshevPath(duration=float(T), coef=coef), n // 2 if lower else n
    path = integrate_triangular(circle.inputs, x0, T, params, degree=max(n, degree))
    return path, path.degree


def integrate_circle(
    circle: Circle, start: ArrayLike, params: RobotParams, *, degree: int = MIN_DEGREE
) -> ChebyshevPath:
    """Exact integration of the original model (12) under one circle of inputs.

    The same Chebyshev quadrature, series and stopping rule as
    :func:`~sphere_rotors.quadrature.integrate_triangular` (same degree, agreement to rounding,
    tested), using what is known in closed form: along a circle ϑ and ϕ are (35)-(36)
    (:meth:`Circle.angles`), so the three integrands of the first stage, u1, u2 and ψ̇, are
    evaluated at the nodes at once, and the transforms are precomputed matrices (one product
    each instead of an FFT call: for the degrees of these circles, 32-256, call overhead and not
    arithmetic is the cost). Falls back to ``integrate_triangular`` above degree 256.
    """
    return _integrate_circle(circle, np.asarray(start, dtype=float), params, degree)[0]


def _integrate_eight(
    first: Circle, second: Circle, x0: NDArray[np.float64], params: RobotParams, degree: int
) -> tuple[ChebyshevPath, ChebyshevPath, int] | None:
    """Both circles of a figure eight at one degree, as :func:`_integrate_circle` does each.

    The second circle starts where the first ends. What couples them is only that start: ϑ, ϕ
    along each circle are closed form (the first circle closes to rounding, so the second's
    integrands use the same start angles), ψ̇ does not depend on ψ, and ẋ, ẏ do not depend on
    (x, y); so the two circles' integrands are evaluated together and each transform is one
    product for both. Returns None above :data:`FAST_MAX_DEGREE` (the caller then integrates
    the circles one by one).
    """
    k, R = params.k, params.R
    T = first.duration
    half = 0.5 * T
    n = degree
    scale = SERIES_TOL * max(1.0, float(np.abs(x0).max())) / half
    th0 = np.array([[first.theta], [second.theta]])
    w = np.array([[first.sigma * first.omega], [second.sigma * second.omega]])
    r = np.array([[first.r], [second.r]])
    rho = r / w
    s0, c0 = np.sin(th0), np.cos(th0)
    while n <= FAST_MAX_DEGREE:
        xp1, PD, E = _circle_matrices(n)
        a = th0 + (w * half) * xp1  # (2, n + 1)
        ca, sa = np.cos(a), np.sin(a)
        ph = x0[1] + rho * (c0 - ca)
        cph = np.cos(ph)
        u1, u2 = r * ca, r * sa
        m1 = np.empty((n + 1, 6))
        m1[:, 0:2] = u1.T
        m1[:, 2:4] = u2.T
        m1[:, 4:6] = (
            (1.0 - k) * np.sin(ph) * u1 + k * np.tan(x0[0] + rho * (sa - s0)) / cph * u2
        ).T
        f1 = PD @ m1
        t1 = np.abs(f1[-6:])
        tail = float(t1[:3].max())
        if not tail < scale:
            if not math.isfinite(tail):
                return None
            n *= 2
            continue
        f1 = f1[:-6] * half
        rel = E @ f1[:, 4:6]  # ψ − ψ(start of each circle) at the nodes
        psi_mid = x0[2] + float(f1[:, 4].sum())  # end of the first circle (T_m(1) = 1)
        ps = np.empty((2, n + 1))
        ps[0] = x0[2] + rel[:, 0]
        ps[1] = psi_mid + rel[:, 1]
        sps, cps = np.sin(ps), np.cos(ps)
        m2 = np.empty((n + 1, 4))
        m2[:, 0:2] = (R * (-cph * cps * u1 + sps * u2)).T
        m2[:, 2:4] = (R * (cph * sps * u1 + cps * u2)).T
        f2 = PD @ m2
        t2 = np.abs(f2[-6:])
        tail = float(t2[:3].max())
        if not tail < scale:
            if not math.isfinite(tail):
                return None
            n *= 2
            continue
        f2 = f2[:-6] * half
        ca_ = np.empty((5, n + 2))
        ca_[0], ca_[1], ca_[2], ca_[3], ca_[4] = f1[:, 0], f1[:, 2], f1[:, 4], f2[:, 0], f2[:, 2]
        ca_[:, 0] += x0
        mid = ca_.sum(axis=1)  # the first circle's end, where the second starts
        cb = np.empty((5, n + 2))
        cb[0], cb[1], cb[2], cb[3], cb[4] = f1[:, 1], f1[:, 3], f1[:, 5], f2[:, 1], f2[:, 3]
        cb[:, 0] += mid
        lower = n > MIN_DEGREE and max(float(t1[3:].max()), float(t2[3:].max())) < scale
        pa = ChebyshevPath(duration=float(T), coef=ca_)
        pb = ChebyshevPath(duration=float(T), coef=cb)
        return pa, pb, n // 2 if lower else n
    return None


def _integrate(part, circles, s, params, degree):
    """Integrate the circles one after the other on the original model (exact quadrature)."""
    if part == "position":
        both = _integrate_eight(circles[0], circles[1], s, params, degree)
        if both is not None:
            pa, pb, degree = both
            pieces = (
                CirclePiece(kind="position_a", circle=circles[0], path=pa),
                CirclePiece(kind="position_b", circle=circles[1], path=pb),
            )
            return pieces, pb.end, degree
    kinds = ["heading"] if part == "heading" else ["position_a", "position_b"]
    pieces, x = [], s
    for kind, c in zip(kinds, circles, strict=True):
        # Circles shrink as the error does: start from the last resolved degree.
        path, degree = _integrate_circle(c, x, params, degree)
        pieces.append(CirclePiece(kind=kind, circle=c, path=path))
        x = path.end
    # ϑ, ϕ come back to their start values to ~1e-16 (closed circles); the end is kept as
    # integrated, not reset.
    return tuple(pieces), np.array(x, dtype=float), degree


def steering_iteration(
    state: ArrayLike,
    goal: ArrayLike | float,
    part: str,
    params: RobotParams,
    options: SteeringOptions,
    *,
    rho: float | None = None,
    degree: int = MIN_DEGREE,
) -> Iteration:
    """One iteration of the iterative steering from a south-pole state, with either step law.

    Parameters
    ----------
    state : array_like, shape (5,)
        Current state (ϑ, ϕ, ψ, x, y), with ϑ = ϕ = 0 (the expansion point of Γ, (18)-(20)).
    goal : float or array_like, shape (2,)
        ψ_f (``part="heading"``) or (x_f, y_f) (``part="position"``).
    part : str
        ``"heading"`` ((32)-(38), one circle) or ``"position"`` ((41)-(55), a figure eight).
    params : RobotParams
    options : SteeringOptions
        ``eta_law`` selects the law.
    rho : float, optional
        Automatic law: step bound to start from (the previous iteration's ``next_rho``;
        default ``max_radius``).
    degree : int
        Chebyshev degree to start the exact integration with (the previous ``degree``).

    Returns
    -------
    Iteration
        The circles, the pieces integrated on the original model, the sub-goal and target, η_k
        and ρ. Non-convergence is a status, never an exception.

    Notes
    -----
    **Constant law** (the paper's): η_k = η (or ``max_step``/distance), one candidate; a circle
    whose exact excursion reaches π/2 gives ``SINGULAR``.

    **Automatic law.** In the privileged coordinates of (21)-(25), with weights (1, 1, 2, 3, 3),
    a heading step changes z3 by Ψ^d and a figure eight changes (z4, z5) by (X^d, Y^d); their
    homogeneous sizes are ‖Ψ^d‖^{1/2} and ‖(X^d, Y^d)‖^{1/3}, which by (37) and (51)-(53) are,
    up to the constants √π and ∛(2π), the circle radius r/ω (:func:`step_radius`). The error of
    one step on the original model against the nilpotent prediction is of higher homogeneous
    order (Lucibello and Oriolo, Automatica 2001): relative to the step it is O(r/ω). So

    1. the target of iteration k is the sub-goal ``x_k + η_k (x_f − x_k)`` with the largest
       η_k ≤ ``eta_max`` whose circle radius is ≤ ρ_k (Oriolo and Vendittelli, T-RO 2005:
       intermediate targets on a homogeneous ball);
    2. the candidate is integrated exactly on the original model (12); it is accepted when the
       error e = |ψ_f − ψ| or ‖(x, y) − (x_f, y_f)‖ drops to ``e_{k+1} ≤ (1 − β η_k) e_k`` with
       β = ``contraction``, i.e. when the original model delivers at least β of the decrease
       η_k e_k the approximation predicts; the exact excursion must stay below π/2;
    3. otherwise ρ_k is shrunk (×0.7, below the rejected circle's radius) and the iteration
       redone: planning executes nothing, so a rejection costs one integration;
    4. after a step limited by ρ that delivered ≥ 75 % of the prediction, ρ grows by 1.25 (up to
       ``max_radius``).

    Every accepted step decreases e by the factor (1 − β η_k) < 1, and because the higher-order
    term vanishes with ρ, some ρ > 0 is always accepted away from the singular line: the error
    converges from any start the chart allows, at a rate set by ρ far away and superlinearly near
    the goal (η_k = 1 aims at the goal itself once it is within the ball; the residual is the
    higher-order term).

    Departures from the references: (a) the ball radius and the contraction factor are not set
    from a-priori estimates of the higher-order remainder (unknown constants for this system) but
    tested on the exact original model at every iteration, with backtracking, i.e. a trust-region
    rule; (b) the error is measured per part in the paper's decomposition (ψ first, then (x, y)
    with ϑ = ϕ = 0 at every iteration end) instead of a homogeneous norm of the full 5-state
    error, because each part leaves the other coordinates' targets where the paper's strategy
    needs them (the heading part lets (x, y) drift; the position part re-aims with the ψ
    reached); (c) the targets lie on the straight line in the original coordinates x, as in the
    paper's constant law, which is also a straight line in the privileged coordinates (Γ is
    linear at the expansion point).
    """
    s = _south_pole_state(state)
    g = _goal(part, goal)
    err = part_error(part, s, g)
    start = _tup(s)

    def result(status, message, eta, rho_used, next_rho, cand, pieces, end, new_err, rej, deg):
        circles, sub, target, theta, sigma, ok = cand
        exc = tuple(max(c.excursion[j] for c in circles) for j in range(2))
        return Iteration(
            part=part, status=status, message=message, start_state=start, end_state=_tup(end),
            error_before=float(err), error=float(new_err), eta=float(eta), rho=float(rho_used),
            next_rho=float(next_rho), subgoal=_tup(sub), target=_tup(target), circles=circles,
            pieces=pieces, theta=float(theta), sigma=float(sigma), excursion=exc,
            paper_bound_ok=bool(ok), rejected=rej, degree=deg,
        )  # fmt: skip

    if options.eta_law == "constant":
        eta = options.step_ratio(err)
        cand = _candidate(part, s, g, params, options, eta)
        circles = cand[0]
        reach = max(max(c.excursion) for c in circles)
        inf = math.inf
        if reach >= HALF_PI:
            msg = (
                f"the circle of radius r/ω = {circles[0].r / circles[0].omega:.4f} "
                f"would reach |ϑ| or |ϕ| = {reach:.4f} ≥ π/2"
            )
            return result(Status.SINGULAR, msg, eta, inf, inf, cand, (), s, err, 0, degree)
        try:
            pieces, end, deg = _integrate(part, circles, s, params, degree)
        except QuadratureError as e:
            return result(Status.SINGULAR, str(e), eta, inf, inf, cand, (), s, err, 0, degree)
        return result(None, "", eta, inf, inf, cand, pieces, end, part_error(part, end, g), 0, deg)

    # Automatic law.
    rho = options.max_radius if rho is None else min(float(rho), options.max_radius)
    full = _full_target(part, s, g, params)
    beta = options.contraction
    rejected = 0
    while True:
        eta_rho = _target_for_radius(part, rho) / full if full > 0.0 else math.inf
        eta = min(options.eta_max, eta_rho)
        cand = _candidate(part, s, g, params, options, eta)
        radius = step_radius(part, eta * full)
        reach = max(max(c.excursion) for c in cand[0])
        if reach < HALF_PI:
            try:
                pieces, end, deg = _integrate(part, cand[0], s, params, degree)
            except QuadratureError:
                pieces = ()
            if pieces:
                new_err = part_error(part, end, g)
                gain = err - new_err  # the nilpotent prediction is eta * err
                if np.all(np.isfinite(end)) and gain >= beta * eta * err:
                    good = eta_rho < options.eta_max and gain >= GOOD_FRACTION * eta * err
                    nxt = min(options.max_radius, RHO_GROW * rho) if good else rho
                    return result(None, "", eta, rho, nxt, cand, pieces, end, new_err, rejected,
                                  deg)  # fmt: skip
        rejected += 1
        if rejected > MAX_BACKTRACKS:
            msg = (
                f"no step decreased the error by the required factor: after {MAX_BACKTRACKS} "
                f"reductions the step bound is r/ω ≤ {rho:.2e} rad (error {err:.3g})"
            )
            return result(Status.DIVERGED, msg, eta, rho, rho, cand, (), s, err, rejected,
                          degree)  # fmt: skip
        rho = RHO_SHRINK * min(rho, radius)


def iteration_budget(error: float, gain: float, options: SteeringOptions) -> int:
    """Iteration cap of an automatic-law part, fixed after its first accepted step.

    The position part is invariant under translations and rotations of the plane and the heading
    part under changes of ψ, so far from the goal every step is limited by the same accuracy
    bound ρ and removes about the same ``gain`` as the first one (measured on the original
    model: the backtracking has found ρ). Near the goal (η_k = ``eta_max``) every step multiplies
    the error by at most (1 − β η_max). The budget is :data:`BUDGET_FACTOR` times the sum of the
    two phases' counts, plus :data:`BUDGET_SLACK`::

        far = ⌈error / gain⌉,   near = ⌈ln(error / tol) / −ln(1 − β η_max)⌉

    with ``error`` the error after the first step. It grows linearly with the distance and is
    deterministic (no wall clock). The constant law keeps ``max_iterations``.
    """
    if error < options.tol:
        return BUDGET_SLACK
    far = math.ceil(error / gain) if gain > 0.0 else 0
    rate = -math.log1p(-options.contraction * options.eta_max)
    near = math.ceil(math.log(error / options.tol) / rate)
    return BUDGET_FACTOR * (far + near) + BUDGET_SLACK


# --------------------------------------------------------------------------------------------
# The two parts


def _run_part(
    name: str,
    start: ArrayLike,
    goal: float | NDArray[np.float64],
    params: RobotParams,
    options: SteeringOptions,
) -> tuple[PartResult, NDArray]:
    state = _south_pole_state(start)
    constant = options.eta_law == "constant"
    err0 = part_error(name, state, goal)
    # The automatic law's budget is fixed after its first step (provisional until then).
    budget = options.max_iterations if constant else BUDGET_SLACK
    best, since_best = err0, 0
    logs: list[IterationLog] = []
    warnings: list[str] = []
    status = Status.MAX_ITERATIONS
    message = ""
    degree = MIN_DEGREE
    rho: float | None = None
    rejected = 0
    i = -1
    while True:
        i += 1
        err = part_error(name, state, goal)
        if err < options.tol:
            status = Status.CONVERGED
            break
        if i == budget:
            if not constant:
                message = (
                    f"iteration budget {budget} reached (derived from the distance "
                    f"{err0:.3g} and the first step); error {err:.3g}"
                )
            break
        if constant and (
            err > options.divergence_factor * max(err0, options.tol)
            or since_best >= options.stall_iterations
        ):
            status = Status.DIVERGED
            break
        it = steering_iteration(state, goal, name, params, options, rho=rho, degree=degree)
        rejected += it.rejected
        if not it.paper_bound_ok and constant:
            warnings.append(
                f"iteration {i}: eta = {options.eta} violates the paper's hemisphere bound"
            )
        if not it.accepted:
            status = it.status  # type: ignore[assignment]
            warnings.append(f"iteration {i}: {it.message}")
            message = it.message
            break
        logs.append(it.log(i))
        if not constant and i == 0:
            budget = 1 + iteration_budget(it.error, err0 - it.error, options)
            if budget > MAX_BUDGET:
                message = (
                    f"at the pace of the first step (error {err0:.3g} → {it.error:.3g}) the part "
                    f"would need a budget of {budget} iterations, more than {MAX_BUDGET}"
                )
                state = np.array(it.end_state, dtype=float)
                break
        state = np.array(it.end_state, dtype=float)
        degree, rho = it.degree, it.next_rho
        if not np.all(np.isfinite(state)):
            status = Status.DIVERGED
            break
        if it.error < best:
            best, since_best = it.error, 0
        else:
            since_best += 1
    result = PartResult(
        name=name, status=status,
        message=status.message if not message or status is Status.CONVERGED
        else f"{status.message} ({message})",
        start_state=_tup(_south_pole_state(start)), end_state=_tup(state),
        error=float(part_error(name, state, goal)), iterations=tuple(logs),
        warnings=tuple(dict.fromkeys(warnings)), budget=budget, rejected=rejected,
        eta_law=options.eta_law,
    )  # fmt: skip
    return result, state


def steer_heading(
    start: ArrayLike, psi_goal: float, params: RobotParams, options: SteeringOptions
) -> PartResult:
    """First part of the nontrivial manoeuvre: steer ψ to ``psi_goal`` from (0, 0, ψs, xs, ys).

    Every iteration is integrated on the original model; (x, y) drift freely.
    """
    return _run_part("heading", start, _goal("heading", psi_goal), params, options)[0]


def steer_position(
    start: ArrayLike, xy_goal: ArrayLike, params: RobotParams, options: SteeringOptions
) -> PartResult:
    """Second part of the nontrivial manoeuvre: steer (x, y) to ``xy_goal`` keeping ϑ = ϕ = 0 and ψ
    at the end of every iteration (the figure eight leaves ψ unchanged in the original model: the
    second circle is the point reflection of the first, traversed backwards)."""
    return _run_part("position", start, _goal("position", xy_goal), params, options)[0]
