"""The two parts of the nontrivial manoeuvre (Section III-B): iterations of the steering law
until the part's error is within tolerance, with the constant law's divergence tests and the
automatic law's iteration budget."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..params import RobotParams
from ..quadrature import MIN_DEGREE
from ..results import Ended
from ..schema import option_named
from ..status import Status
from .laws import (
    IterationLog,
    checked_state,
    part_error,
    part_goal,
    state_tuple,
    steering_iteration,
)
from .options import SteeringOptions

#: Automatic-law budget: this many times the iterations the run would need at the pace of its
#: first step, plus :data:`BUDGET_SLACK` (see :func:`iteration_budget`).
BUDGET_FACTOR = 4
BUDGET_SLACK = 50
#: A part whose budget would exceed this stops after its first step with ``MAX_ITERATIONS``
#: (the step bound allows too little progress per iteration; the message says how many were
#: needed), instead of planning for minutes.
MAX_BUDGET = 20_000


@dataclass(frozen=True)
class PartResult(Ended):
    """Result of one steering part: status, iteration log and end state.

    ``budget`` is the iteration cap the part ran with (``max_iterations`` for the constant law,
    :func:`iteration_budget` for the automatic one) and ``rejected`` the number of candidate
    iterations the automatic law integrated and rejected (they are not in the plan);
    ``eta_law`` the law it ran with (default: the options' default).
    """

    name: str
    start_state: tuple[float, ...]
    end_state: tuple[float, ...]
    error: float
    iterations: tuple[IterationLog, ...]
    warnings: tuple[str, ...] = ()
    budget: int = 0
    rejected: int = 0
    eta_law: str = option_named(SteeringOptions, "eta_law").default


def iteration_budget(
    error: float, gain: float, options: SteeringOptions, tol: float | None = None
) -> int:
    """Iteration cap of an automatic-law part, fixed after its first accepted step.

    The position part is invariant under translations and rotations of the plane and the heading
    part under changes of ψ, so far from the goal every step is limited by the same accuracy
    bound ρ and removes about the same ``gain`` as the first one (measured on the original
    model: the backtracking has found ρ). Near the goal (η_k = ``eta_max``) every step multiplies
    the error by at most (1 − β η_max). The budget is :data:`BUDGET_FACTOR` times the sum of the
    two phases' counts, plus :data:`BUDGET_SLACK`::

        far = ⌈error / gain⌉,   near = ⌈ln(error / tol) / −ln(1 − β η_max)⌉

    with ``error`` the error after the first step and ``tol`` the part's tolerance in its own
    unit (default ``options.tol``). It grows linearly with the distance and is
    deterministic (no wall clock). The constant law keeps ``max_iterations``.
    """
    tol = options.tol if tol is None else tol
    if error < tol:
        return BUDGET_SLACK
    far = math.ceil(error / gain) if gain > 0.0 else 0
    rate = -math.log1p(-options.contraction * options.eta_max)
    near = math.ceil(math.log(error / tol) / rate)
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
    state = checked_state(start)
    constant = options.eta_law == "constant"
    err0 = part_error(name, state, goal)
    # tol is in radians and radii: the position part's error is in metres
    tol = options.tol * (params.R if name == "position" else 1.0)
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
        if err < tol:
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
            err > options.divergence_factor * max(err0, tol)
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
        if it.refused is not None:
            status, message = it.refused.status, it.refused.message
            warnings.append(f"iteration {i}: {message}")
            break
        logs.append(it.log(i))
        if not constant and i == 0:
            budget = 1 + iteration_budget(it.error, err0 - it.error, options, tol)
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
        start_state=state_tuple(checked_state(start)), end_state=state_tuple(state),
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
    return _run_part("heading", start, part_goal("heading", psi_goal), params, options)[0]


def steer_position(
    start: ArrayLike, xy_goal: ArrayLike, params: RobotParams, options: SteeringOptions
) -> PartResult:
    """Second part of the nontrivial manoeuvre: steer (x, y) to ``xy_goal`` keeping ϑ = ϕ = 0 and ψ
    at the end of every iteration (the figure eight leaves ψ unchanged in the original model: the
    second circle is the point reflection of the first, traversed backwards)."""
    return _run_part("position", start, part_goal("position", xy_goal), params, options)[0]
