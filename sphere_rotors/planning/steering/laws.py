"""The step laws of the iterative steering on the nilpotent approximation, Section III-B.

Each iteration computes geometric-phase circle controls from the nilpotent approximation at the
current state and applies them to the *original* model (12), integrated exactly by
:mod:`sphere_rotors.planning.quadrature`. First part: the heading ψ, (32)-(38); second part: the position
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

The parts' loops are in :mod:`~sphere_rotors.planning.steering.loop`, the circles and their exact
integration in :mod:`~sphere_rotors.planning.steering.circles`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..params import ParameterError, RobotParams, check_finite
from ..quadrature import MIN_DEGREE, QuadratureError
from ..results import Ended
from ..status import Status
from .circles import Circle, CirclePiece, integrate_iteration
from .options import HALF_PI, SteeringOptions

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


# --------------------------------------------------------------------------------------------
# Single iterations


def checked_state(state: ArrayLike) -> NDArray[np.float64]:
    """``state`` as an array of five finite numbers (ϑ, ϕ, ψ, x, y), or :class:`ParameterError`."""
    s = np.asarray(state, dtype=float)
    if s.shape != (5,) or not all(map(math.isfinite, s.tolist())):
        raise ParameterError(f"state must be 5 finite numbers (ϑ, ϕ, ψ, x, y), got {s}")
    return s


def _gamma_xy(psi0: float, params: RobotParams, d: NDArray[np.float64]) -> tuple[float, float]:
    """Γ_xy d, the (z4, z5) block of (18)-(20) (:func:`~sphere_rotors.planning.nilpotent.gamma_matrix`)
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
    s = checked_state(state)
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
    s = checked_state(state)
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


def state_tuple(x: ArrayLike) -> tuple[float, ...]:
    """A state (or any array) as a tuple of floats, for the frozen logs."""
    return tuple(np.asarray(x, dtype=float).ravel().tolist())


def part_goal(part: str, goal: ArrayLike | float) -> float | NDArray[np.float64]:
    """The goal of ``part`` checked: ψ_f (``"heading"``) or (x_f, y_f) (``"position"``)."""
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
    refused : Ended or None
        ``None`` when a step was produced (``accepted``); otherwise how the part ends here and why
        (:class:`~sphere_rotors.planning.results.Ended`): ``SINGULAR`` (constant law: the circle
        would reach the singular line) or ``DIVERGED`` (automatic law: no step of any size down
        to ``max_radius`` · 0.7⁶⁰ decreased the error by the required factor).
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
    refused: Ended | None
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
        return self.refused is None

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
    s = checked_state(state)
    g = part_goal(part, goal)
    err = part_error(part, s, g)
    start = state_tuple(s)

    def result(status, message, eta, rho_used, next_rho, cand, pieces, end, new_err, rej, deg):
        circles, sub, target, theta, sigma, ok = cand
        exc = tuple(max(c.excursion[j] for c in circles) for j in range(2))
        refused = None if status is None else Ended(status=status, message=message)
        return Iteration(
            part=part, refused=refused, start_state=start, end_state=state_tuple(end),
            error_before=float(err), error=float(new_err), eta=float(eta), rho=float(rho_used),
            next_rho=float(next_rho), subgoal=state_tuple(sub), target=state_tuple(target), circles=circles,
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
            pieces, end, deg = integrate_iteration(part, circles, s, params, degree)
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
                pieces, end, deg = integrate_iteration(part, cand[0], s, params, degree)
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
