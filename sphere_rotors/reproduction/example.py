"""Reproduction of the simulation study of Section III-C (Figs. 4-8) of Morinaga, Svinin and
Yamamoto, IEEE T-RO 30(4), 2014.

Everything here runs the library's planner unchanged: no parameter is tuned to hit a number of the
paper. Where our numbers differ from the paper's, the functions below compute evidence for what
explains the difference (for example the contraction bound of a constant-η law, or a coarse scan
of the η that best reproduces a reported end state). All runs are deterministic.

The entry points are :func:`run_example` (one nontrivial manoeuvre with its derived metrics),
:func:`heading_eta_analysis` (which η would give the paper's first-part numbers),
:func:`fig8_sweep` (iterations of the second part versus η and k) and :func:`build_claims`
(the paper-versus-ours table). ``scripts/reproduce_paper.py`` writes them to a report.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, fields

import numpy as np
from numpy.typing import NDArray

from ..app.paths_figure import sample_pieces
from ..planning.nilpotent import gamma_matrix
from ..planning.params import RobotParams
from ..planning.planner import PlannerOptions, PlanResult, plan_motion
from ..planning.steering import (
    PartResult,
    SteeringOptions,
    heading_step,
    position_step,
    steer_heading,
    steer_position,
)

#: Start and goal of the paper's example, (ϑ, ϕ, ψ, x, y).
PAPER_START: tuple[float, ...] = (0.0, 0.0, 3.0 * math.pi / 4.0, 2.0, 2.0)
PAPER_GOAL: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
PAPER_K = 2.5
PAPER_ETA = 0.6
PAPER_DT = 1.0
PAPER_TOL = 1e-3
#: The numbers the text of Section III-C reports.
PAPER_HEADING_ITERATIONS = 5
PAPER_POSITION_ITERATIONS = 10
PAPER_PART1_END_XY = (1.51, 2.85)
PAPER_K10_ETA = 0.5
#: Fig. 8: the inertia ratios (the paper's 0, 2.5, 10 and one more) and 24 values of η.
FIG8_KS: tuple[float, ...] = (0.0, 2.5, 5.0, 10.0)
FIG8_ETAS: tuple[float, ...] = tuple(round(0.04 * j, 2) for j in range(1, 25))
FIG8_CAP = 100
#: Cap of the first part in the sweep: large enough that a small η still reaches the tolerance
#: (the nilpotent contraction needs ~190 iterations at η = 0.04); only the second part is capped
#: at :data:`FIG8_CAP`, as Fig. 8 counts the second part.
FIG8_PART1_CAP = 1000


# --------------------------------------------------------------------------------------------
# One example run


@dataclass(frozen=True)
class PartMetrics:
    """Derived numbers of one steering part of the nontrivial manoeuvre.

    Attributes
    ----------
    name : str
        ``"heading"`` or ``"position"``.
    status : str
        Status value of the part.
    iterations : int
        Number of iterations performed.
    errors : list of float
        Error before the first iteration, then after every iteration (|ψ − ψf| or distance).
    start_state, end_state : list of float
    change_norms : list of float
        Euclidean norm of (end − start) state of every iteration.
    circle_radii : list of float
        Radius r/ω of the circle(s) in the (ϑ, ϕ) plane of every iteration.
    change_decreasing : bool
        Whether ``change_norms`` is strictly decreasing.
    max_abs_contact_at_ends : float
        Largest |ϑ|, |ϕ| at the end of an iteration, from the integrated paths themselves (before
        the steering loop re-closes the circles).
    max_abs_psi_drift_at_ends : float
        Largest |ψ − ψ(start of part)| at the end of an iteration.
    max_excursion : float
        Largest |ϑ| or |ϕ| reached inside the part (closed form of the circles).
    bounds_ok : bool
        Every iteration satisfied the paper's hemisphere bound, (39) or (57).
    contraction : list of float
        Error ratios error_i / error_{i-1}.
    """

    name: str
    status: str
    iterations: int
    errors: list[float]
    start_state: list[float]
    end_state: list[float]
    change_norms: list[float]
    circle_radii: list[float]
    change_decreasing: bool
    max_abs_contact_at_ends: float
    max_abs_psi_drift_at_ends: float
    max_excursion: float
    bounds_ok: bool
    contraction: list[float]


def part_metrics(part: PartResult) -> PartMetrics:
    """Compute :class:`PartMetrics` from a steering part's iteration log."""
    logs = part.iterations
    errors = [float(logs[0].error_before)] if logs else [float(part.error)]
    errors += [float(log.error) for log in logs]
    changes = [float(np.linalg.norm(np.subtract(log.end_state, log.start_state))) for log in logs]
    radii = [float(log.r / log.pieces[0].circle.omega) for log in logs]
    raw_ends = [np.asarray(log.pieces[-1].path.end, dtype=float) for log in logs]
    contact = max((float(np.abs(e[:2]).max()) for e in raw_ends), default=0.0)
    psi0 = part.start_state[2]
    drift = max((abs(float(e[2]) - psi0) for e in raw_ends), default=0.0)
    exc = max((max(log.excursion) for log in logs), default=0.0)
    ratios = [errors[i + 1] / errors[i] for i in range(len(errors) - 1) if errors[i] > 0]
    return PartMetrics(
        name=part.name, status=part.status.value, iterations=len(logs), errors=errors,
        start_state=list(part.start_state), end_state=list(part.end_state),
        change_norms=changes, circle_radii=radii,
        change_decreasing=all(b < a for a, b in itertools.pairwise(changes)),
        max_abs_contact_at_ends=contact, max_abs_psi_drift_at_ends=drift, max_excursion=exc,
        bounds_ok=all(log.paper_bound_ok for log in logs), contraction=ratios,
    )  # fmt: skip


@dataclass(frozen=True)
class ExampleRun:
    """One run of the paper's nontrivial manoeuvre with :func:`plan_motion`.

    Attributes
    ----------
    k, eta : float
    status : str
    converged : bool
    heading, position : PartMetrics or None
    final_state : list of float
    plan_seconds : float
    max_abs_contact_integer_times : float
        Largest |ϑ|, |ϕ| of ``plan.sample`` at the integer times 0, 1, ..., T.
    max_abs_psi_integer_times_part2 : float
        Largest |ψ| of ``plan.sample`` at the integer times of the second part. A position
        iteration of the library lasts 2ΔT, so odd times are the middle of a figure eight.
    max_abs_psi_iteration_ends_part2 : float
        Largest |ψ| at the end of a second-part iteration (integrated path ends).
    result : PlanResult
        The planner's result (not serialised).
    """

    k: float
    eta: float
    status: str
    converged: bool
    heading: PartMetrics | None
    position: PartMetrics | None
    final_state: list[float]
    plan_seconds: float
    max_abs_contact_integer_times: float
    max_abs_psi_integer_times_part2: float
    max_abs_psi_iteration_ends_part2: float
    result: PlanResult = field(repr=False, compare=False)

    def to_dict(self) -> dict:
        """JSON-ready summary (without the plan itself)."""
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "result"}
        for name in ("heading", "position"):
            d[name] = asdict(d[name]) if d[name] is not None else None
        d["plan"] = self.result.to_dict()
        return d


def paper_options(eta: float = PAPER_ETA, max_iterations: int = 100) -> PlannerOptions:
    """Planner options of Section III-C: ΔT = 1, tolerance 0.001, constant η for both parts."""
    return PlannerOptions(
        eta=eta, dT=PAPER_DT, tol=PAPER_TOL, max_iterations=max_iterations, eta_law="constant"
    )


def run_example(k: float = PAPER_K, eta: float = PAPER_ETA) -> ExampleRun:
    """Run the paper's example (start (0, 0, 3π/4, 2, 2), goal 0, R = 1, ΔT = 1).

    Parameters
    ----------
    k : float
        Inertia ratio.
    eta : float
        Constant η of both parts.

    Returns
    -------
    ExampleRun
    """
    params = RobotParams(R=1.0, k=k)
    res = plan_motion(PAPER_START, PAPER_GOAL, params, paper_options(eta))
    parts = {p.name: p for p in res.parts}
    steering = {n: p.steering for n, p in parts.items() if p.steering is not None}
    heading = part_metrics(steering["heading"]) if "heading" in steering else None
    position = part_metrics(steering["position"]) if "position" in steering else None
    plan = res.plan
    t_int = np.arange(0.0, math.floor(plan.duration + 1e-9) + 1.0)
    states = plan.sample(t_int).state
    contact = float(np.abs(states[:, :2]).max())
    psi_part2 = psi_ends = 0.0
    t_pos = [s.t0 for s in plan.segments if s.part == "position"]
    if t_pos:
        sel = t_int >= t_pos[0] - 1e-9
        psi_part2 = float(np.abs(states[sel, 2]).max()) if sel.any() else 0.0
        ends = [float(log.pieces[-1].path.end[2]) for log in steering["position"].iterations]
        psi_ends = max((abs(v) for v in ends), default=0.0)
    return ExampleRun(
        k=float(k), eta=float(eta), status=res.status.value, converged=res.converged,
        heading=heading, position=position, final_state=list(res.final_state),
        plan_seconds=float(res.plan_seconds), max_abs_contact_integer_times=contact,
        max_abs_psi_integer_times_part2=psi_part2, max_abs_psi_iteration_ends_part2=psi_ends,
        result=res,
    )  # fmt: skip


# --------------------------------------------------------------------------------------------
# First part: which η explains the paper's "five iterations" and (1.51, 2.85)


def contraction_iterations(eta: float, err0: float, tol: float) -> int:
    """Iterations a constant-η law needs in the nilpotent approximation, where every iteration
    multiplies the error by exactly (1 − η): the least n with err0 (1 − η)^n < tol."""
    if err0 < tol:
        return 0
    if eta >= 1.0:
        return 1
    return math.floor(math.log(tol / err0) / math.log(1.0 - eta)) + 1


def eta_interval_for_iterations(n: int, err0: float, tol: float) -> tuple[float, float]:
    """The η for which :func:`contraction_iterations` equals ``n``: [lo, hi) (hi = 1 for n = 1).

    Reaching tol in n iterations and not in n − 1 means (1 − η)^n < tol/err0 ≤ (1 − η)^(n−1).
    """
    q = tol / err0
    lo = 1.0 - q ** (1.0 / n)
    hi = 1.0 if n == 1 else 1.0 - q ** (1.0 / (n - 1))
    return lo, hi


@dataclass(frozen=True)
class HeadingScanPoint:
    """First part of the example at one η: iterations, status and the end (x, y)."""

    eta: float
    iterations: int
    status: str
    end_x: float
    end_y: float
    distance_to_paper: float
    nilpotent_iterations: int


def heading_eta_scan(
    etas: Sequence[float], k: float = PAPER_K, max_iterations: int = FIG8_PART1_CAP
) -> list[HeadingScanPoint]:
    """Run the first part of the example for every η (coarse scan, nothing fitted).

    Returns the number of iterations, the end (x, y) and its distance to the paper's (1.51, 2.85).
    """
    params = RobotParams(R=1.0, k=k)
    err0 = abs(PAPER_START[2] - PAPER_GOAL[2])
    out = []
    for eta in etas:
        opts = SteeringOptions(eta=float(eta), dT=PAPER_DT, tol=PAPER_TOL, eta_law="constant",
                               max_iterations=max_iterations)  # fmt: skip
        part = steer_heading(PAPER_START, PAPER_GOAL[2], params, opts)
        x, y = part.end_state[3], part.end_state[4]
        out.append(
            HeadingScanPoint(
                eta=float(eta), iterations=len(part.iterations), status=part.status.value,
                end_x=float(x), end_y=float(y),
                distance_to_paper=float(math.hypot(x - PAPER_PART1_END_XY[0],
                                                   y - PAPER_PART1_END_XY[1])),
                nilpotent_iterations=contraction_iterations(float(eta), err0, PAPER_TOL),
            )
        )  # fmt: skip
    return out


def heading_eta_analysis(scan_etas: Sequence[float] | None = None) -> dict:
    """Evidence for the first-part numbers of the paper.

    Returns a dict with: the nilpotent iteration count at η = 0.6, the η interval that would give
    five iterations, the coarse scan (default η = 0.30, 0.31, ..., 1.00), the η of the scan that
    best reproduces (1.51, 2.85), the η of the scan giving five iterations and their end (x, y),
    and the state after five iterations at η = 0.6.
    """
    err0 = abs(PAPER_START[2] - PAPER_GOAL[2])
    if scan_etas is None:
        scan_etas = [round(0.30 + 0.01 * j, 2) for j in range(71)]
    scan = heading_eta_scan(scan_etas)
    best = min(scan, key=lambda p: p.distance_to_paper)
    five = [p for p in scan if p.iterations == PAPER_HEADING_ITERATIONS and p.status == "converged"]
    lo, hi = eta_interval_for_iterations(PAPER_HEADING_ITERATIONS, err0, PAPER_TOL)
    params = RobotParams(R=1.0, k=PAPER_K)
    opts = SteeringOptions(eta=PAPER_ETA, dT=PAPER_DT, tol=PAPER_TOL, eta_law="constant")
    part = steer_heading(PAPER_START, PAPER_GOAL[2], params, opts)
    after5 = part.iterations[min(4, len(part.iterations) - 1)].end_state
    p2 = steer_position((0.0, 0.0, 0.0, *PAPER_PART1_END_XY), PAPER_GOAL[3:5], params, opts)
    return {
        "position_from_paper_point": {
            "iterations": len(p2.iterations),
            "status": p2.status.value,
            "error": p2.error,
        },
        "err0": err0,
        "tol": PAPER_TOL,
        "nilpotent_iterations_at_paper_eta": contraction_iterations(PAPER_ETA, err0, PAPER_TOL),
        "nilpotent_bound_real": math.log(PAPER_TOL / err0) / math.log(1.0 - PAPER_ETA),
        "eta_interval_for_five_iterations": [lo, hi],
        "scan": [asdict(p) for p in scan],
        "best_match": asdict(best),
        "five_iteration_etas": [asdict(p) for p in five],
        "state_after_five_iterations_at_paper_eta": list(after5),
    }


def input_scaling(k: float = PAPER_K, eta_a: float = 0.5, eta_b: float = 0.6) -> dict:
    """How the circle radius r (the input magnitude) scales with η at the example's start state.

    The paper says the input magnitude is directly proportional to η; by (32)-(38) r ∝ √η in the
    first part and by (41)-(55) r ∝ ∛η in the second.
    """
    params = RobotParams(R=1.0, k=k)
    ra: list[float] = []
    rb: list[float] = []
    for eta, acc in ((eta_a, ra), (eta_b, rb)):
        opts = SteeringOptions(eta=eta, dT=PAPER_DT, tol=PAPER_TOL, eta_law="constant")
        acc.append(heading_step(PAPER_START, PAPER_GOAL[2], params, opts)[0].r)
        acc.append(position_step(PAPER_START, PAPER_GOAL[3:5], params, opts)[0].r)
    return {
        "eta_ratio": eta_a / eta_b,
        "heading_r_ratio": ra[0] / rb[0],
        "position_r_ratio": ra[1] / rb[1],
        "sqrt_eta_ratio": math.sqrt(eta_a / eta_b),
        "cbrt_eta_ratio": (eta_a / eta_b) ** (1.0 / 3.0),
    }


def gamma_conditioning(ks: Sequence[float] = (2.5, 10.0, 100.0, 1000.0)) -> list[dict]:
    """det Γ and its condition number versus k (the paper: Γ becomes singular as k → ∞)."""
    out = []
    for k in ks:
        G = gamma_matrix(0.0, RobotParams(R=1.0, k=k))
        out.append(
            {"k": float(k), "det": float(np.linalg.det(G)), "cond": float(np.linalg.cond(G))}
        )
    return out


def sample_part(
    result: PlanResult, parts: Sequence[str], per_second: int = 100
) -> dict[str, NDArray[np.float64]]:
    """Sample the plan over the segments of the given parts (for the figures).

    Returns t, state (N, 5) and the piece kind of every sample
    (:func:`~sphere_rotors.app.paths_figure.sample_pieces`).
    """
    return sample_pieces(result.plan, parts, per_second)
