"""Iterative steering on the nilpotent approximation, Section III-B.

Each iteration computes geometric-phase circle controls from the nilpotent approximation at the
current state and applies them to the *original* model (12), integrated exactly by
:mod:`sphere_rotors.quadrature`. First part: the heading ψ, (32)-(38); second part: the position
(x, y), (41)-(55). The single-iteration steps :func:`heading_step` and :func:`position_step` are
public so that closed-loop steering can call them with a measured state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .model import rotor_speeds_from_inputs
from .nilpotent import gamma_matrix
from .params import ParameterError, RobotParams, check_finite
from .quadrature import MIN_DEGREE, ChebyshevPath, QuadratureError, integrate_triangular
from .status import Status

HALF_PI = 0.5 * math.pi


@dataclass(frozen=True)
class SteeringOptions:
    """Options of the iterative steering (Section III-B).

    Attributes
    ----------
    eta : float
        Constant step ratio η ∈ (0, 1] of the sub-goal ``x_i + η (x_f − x_i)``.
    dT : float
        Time ΔT of one circle [s]; ω = 2π/ΔT. A heading iteration lasts ΔT, a position one 2ΔT.
    tol : float
        Stopping tolerance: |ψ − ψf| in the first part, ‖(x, y) − (xf, yf)‖ in the second.
    max_iterations : int
        Iteration cap per part.
    stall_iterations : int
        Declare divergence when the error has not reached a new minimum for this many iterations.
    divergence_factor : float
        Declare divergence at once when the error exceeds this multiple of the initial error.
    max_step : float or None
        Optional cap on the length of one step towards the sub-goal: |ψ_i^d − ψ_i| [rad] in the
        heading part, ‖(x_i^d, y_i^d) − (x_i, y_i)‖ [m] in the position part. ``None`` (default)
        is the paper's constant-η law. A cap keeps the circles where the nilpotent approximation
        is accurate, so far goals converge (the paper's remark 1 on adjusting η).
    """

    eta: float = 0.6
    dT: float = 1.0
    tol: float = 1e-3
    max_iterations: int = 100
    stall_iterations: int = 8
    divergence_factor: float = 10.0
    max_step: float | None = None

    def __post_init__(self) -> None:
        eta = check_finite("eta", self.eta)
        if not 0.0 < eta <= 1.0:
            raise ParameterError(f"eta must be in (0, 1], got {eta}")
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

    @property
    def omega(self) -> float:
        return 2.0 * math.pi / self.dT

    def step_ratio(self, distance: float) -> float:
        """η, reduced where ``max_step`` caps the step η · distance."""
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


@dataclass(frozen=True)
class PartResult:
    """Result of one steering part: status, iteration log and end state."""

    name: str
    status: Status
    message: str
    start_state: tuple[float, ...]
    end_state: tuple[float, ...]
    error: float
    iterations: tuple[IterationLog, ...]
    warnings: tuple[str, ...] = ()

    @property
    def converged(self) -> bool:
        return self.status is Status.CONVERGED


# --------------------------------------------------------------------------------------------
# Single iterations


def _south_pole_state(state: ArrayLike) -> NDArray[np.float64]:
    s = np.asarray(state, dtype=float)
    if s.shape != (5,) or not np.all(np.isfinite(s)):
        raise ParameterError(f"state must be 5 finite numbers (ϑ, ϕ, ψ, x, y), got {s}")
    return s


def heading_step(
    state: ArrayLike, psi_goal: float, params: RobotParams, options: SteeringOptions
) -> tuple[Circle, float, float]:
    """Controls of one heading iteration, eqs. (32)-(38).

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
    state: ArrayLike, xy_goal: ArrayLike, params: RobotParams, options: SteeringOptions
) -> tuple[Circle, Circle, tuple[float, float], tuple[float, float]]:
    """Controls of one position iteration (figure eight), eqs. (41)-(55) re-derived.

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
    eta = options.step_ratio(float(np.hypot(*(goal - s[3:5]))))
    sub = s[3:5] + eta * (goal - s[3:5])
    G = gamma_matrix(s[2], params)
    X, Y = G[3:5, 3:5] @ (sub - s[3:5])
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


def circle_pieces(
    circles: tuple[Circle, ...], start: ArrayLike, params: RobotParams, *, degree: int = MIN_DEGREE
) -> tuple[tuple[CirclePiece, ...], int]:
    """Apply one iteration's circles to the original model (12), integrated exactly.

    The kinds follow the circles: one circle is a heading iteration, two are the (43)-(44) and
    (45)-(46) circles of a position iteration. Returns the pieces and the series degree the last
    one needed (circles shrink with the error: the next iteration starts from half of it).

    Raises
    ------
    QuadratureError
        If a circle cannot be resolved (it passes too close to a singularity).
    """
    kinds = ("heading",) if len(circles) == 1 else ("position_a", "position_b")
    pieces = []
    x = np.asarray(start, dtype=float)
    for kind, c in zip(kinds, circles, strict=True):
        path = integrate_triangular(c.inputs, x, c.duration, params, degree=degree)
        degree = max(MIN_DEGREE, path.degree // 2)
        pieces.append(CirclePiece(kind=kind, circle=c, path=path))
        x = path.end
    return tuple(pieces), degree


# --------------------------------------------------------------------------------------------
# The two parts


def _tup(x: ArrayLike) -> tuple[float, ...]:
    return tuple(float(v) for v in np.asarray(x, dtype=float).ravel())


def _run_part(name, start, error_fn, step_fn, params, options) -> tuple[PartResult, NDArray]:
    state = _south_pole_state(start)
    err0 = error_fn(state)
    best, since_best = err0, 0
    logs: list[IterationLog] = []
    warnings: list[str] = []
    status = Status.MAX_ITERATIONS
    degree = MIN_DEGREE
    for i in range(options.max_iterations + 1):
        err = error_fn(state)
        if err < options.tol:
            status = Status.CONVERGED
            break
        if i == options.max_iterations:
            break
        if (
            err > options.divergence_factor * max(err0, options.tol)
            or since_best >= options.stall_iterations
        ):
            status = Status.DIVERGED
            break
        circles, subgoal, target, theta, sigma, bound_ok = step_fn(state)
        exc = tuple(max(c.excursion[j] for c in circles) for j in range(2))
        if not bound_ok:
            warnings.append(
                f"iteration {i}: eta = {options.eta} violates the paper's hemisphere bound"
            )
        if max(exc) >= HALF_PI:
            status = Status.SINGULAR
            warnings.append(
                f"iteration {i}: the circle of radius r/ω = {circles[0].r / circles[0].omega:.4f} "
                f"would reach |ϑ| or |ϕ| = {max(exc):.4f} ≥ π/2"
            )
            break
        try:
            pieces, degree = circle_pieces(circles, state, params, degree=degree)
        except QuadratureError as exc_:
            status = Status.SINGULAR
            warnings.append(f"iteration {i}: {exc_}")
            break
        # ϑ, ϕ back at their start values to ~1e-16 (closed circles).
        x = np.array(pieces[-1].path.end, dtype=float)
        new_err = error_fn(x)
        logs.append(
            IterationLog(
                part=name, index=i, start_state=_tup(state), subgoal=_tup(subgoal), target=_tup(target),
                r=float(circles[0].r), theta=float(theta), sigma=sigma, end_state=_tup(x), error_before=float(err),
                error=float(new_err), excursion=exc, paper_bound_ok=bound_ok, pieces=pieces,
            )
        )  # fmt: skip
        state = x
        if not np.all(np.isfinite(state)):
            status = Status.DIVERGED
            break
        if new_err < best:
            best, since_best = new_err, 0
        else:
            since_best += 1
    result = PartResult(
        name=name, status=status, message=status.message, start_state=_tup(_south_pole_state(start)),
        end_state=_tup(state), error=float(error_fn(state)), iterations=tuple(logs),
        warnings=tuple(dict.fromkeys(warnings)),
    )  # fmt: skip
    return result, state


def steer_heading(
    start: ArrayLike, psi_goal: float, params: RobotParams, options: SteeringOptions
) -> PartResult:
    """First part of the nontrivial manoeuvre: steer ψ to ``psi_goal`` from (0, 0, ψs, xs, ys).

    Every iteration is integrated on the original model; (x, y) drift freely.
    """
    psi_goal = check_finite("psi_goal", psi_goal)

    def error(x):
        return abs(psi_goal - x[2])

    def step(x):
        circle, sub, target = heading_step(x, psi_goal, params, options)
        ok = heading_paper_bound(options.eta, psi_goal - x[2], params.k)
        return (circle,), (sub,), (target,), 0.0, circle.sigma, ok

    return _run_part("heading", start, error, step, params, options)[0]


def steer_position(
    start: ArrayLike, xy_goal: ArrayLike, params: RobotParams, options: SteeringOptions
) -> PartResult:
    """Second part of the nontrivial manoeuvre: steer (x, y) to ``xy_goal`` keeping ϑ = ϕ = 0 and ψ
    at the end of every iteration (the figure eight leaves ψ unchanged in the original model: the
    second circle is the point reflection of the first, traversed backwards)."""
    goal = np.asarray(xy_goal, dtype=float)
    if goal.shape != (2,) or not np.all(np.isfinite(goal)):
        raise ParameterError(f"xy_goal must be two finite numbers, got {xy_goal!r}")

    def error(x):
        return float(math.hypot(x[3] - goal[0], x[4] - goal[1]))

    def step(x):
        a, b, sub, target = position_step(x, goal, params, options)
        ok = position_paper_bound(options.eta, error(x), params.k, params.R)
        return (a, b), sub, target, a.theta, 1.0, ok

    return _run_part("position", start, error, step, params, options)[0]
