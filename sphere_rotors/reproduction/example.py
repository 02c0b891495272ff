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
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, fields

import numpy as np
from numpy.typing import NDArray

from ..planning.nilpotent import gamma_matrix
from ..planning.params import RobotParams
from ..planning.planner import PlannerOptions, PlanResult, plan_motion
from ..planning.steering import (
    HALF_PI,
    PartResult,
    SteeringOptions,
    heading_paper_bound,
    heading_step,
    position_paper_bound,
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


# --------------------------------------------------------------------------------------------
# Fig. 8 sweep


@dataclass(frozen=True)
class SweepPoint:
    """Second part of the example at one (k, η).

    Attributes
    ----------
    variant : str
        ``"shared_eta"`` (both parts use η, as the planner does) or ``"part1_eta_0.6"``.
    k, eta : float
    part1_eta : float
    part1_status : str
    part1_iterations : int
    status : str
        Status of the second part, or ``"not_run"`` when the first part failed.
    iterations : int
        Iterations of the second part (0 when not run).
    final_error : float
        Position error at the end of the second part (first part's error if not run).
    min_error : float
        Smallest position error reached.
    start_x, start_y : float
        Start of the second part (end of the first).
    bounds_ok : bool
        All iterations of both parts satisfied the paper's hemisphere bounds (39), (57).
    first_bound_ok : bool
        The bounds (39) at the start of part 1 and (57) at the start of part 2 hold.
    max_excursion : float
        Largest |ϑ|, |ϕ| reached in either part.
    seconds : float
        Wall time of the point.
    """

    variant: str
    k: float
    eta: float
    part1_eta: float
    part1_status: str
    part1_iterations: int
    status: str
    iterations: int
    final_error: float
    min_error: float
    start_x: float
    start_y: float
    bounds_ok: bool
    first_bound_ok: bool
    max_excursion: float
    seconds: float

    @property
    def converged(self) -> bool:
        return self.status == "converged"


def sweep_point(
    k: float,
    eta: float,
    part1_eta: float | None = None,
    cap: int = FIG8_CAP,
    part1_cap: int = FIG8_PART1_CAP,
) -> SweepPoint:
    """Run the nontrivial manoeuvre of the example (first part, then second part) at (k, η).

    Parameters
    ----------
    k, eta : float
        Inertia ratio and the η of the second part.
    part1_eta : float, optional
        η of the first part; ``None`` uses ``eta`` (variant ``shared_eta``).
    cap, part1_cap : int
        Iteration caps of the second and first part.

    Returns
    -------
    SweepPoint
    """
    wall = time.perf_counter()
    params = RobotParams(R=1.0, k=k)
    e1 = eta if part1_eta is None else part1_eta
    variant = "shared_eta" if part1_eta is None else f"part1_eta_{part1_eta:g}"
    o1 = SteeringOptions(
        eta=e1, dT=PAPER_DT, tol=PAPER_TOL, max_iterations=part1_cap, eta_law="constant"
    )
    o2 = SteeringOptions(
        eta=eta, dT=PAPER_DT, tol=PAPER_TOL, max_iterations=cap, eta_law="constant"
    )
    p1 = steer_heading(PAPER_START, PAPER_GOAL[2], params, o1)
    start2 = p1.end_state
    d0 = math.hypot(start2[3] - PAPER_GOAL[3], start2[4] - PAPER_GOAL[4])
    first_ok = heading_paper_bound(e1, PAPER_GOAL[2] - PAPER_START[2], k) and position_paper_bound(
        eta, d0, k, 1.0
    )
    logs = list(p1.iterations)
    if p1.converged:
        p2 = steer_position(start2, PAPER_GOAL[3:5], params, o2)
        logs += list(p2.iterations)
        errors = [d0] + [log.error for log in p2.iterations]
        status, iters, final = p2.status.value, len(p2.iterations), float(p2.error)
    else:
        errors = [d0]
        status, iters, final = "not_run", 0, float(p1.error)
    return SweepPoint(
        variant=variant, k=float(k), eta=float(eta), part1_eta=float(e1),
        part1_status=p1.status.value, part1_iterations=len(p1.iterations), status=status,
        iterations=iters, final_error=final, min_error=float(min(errors)),
        start_x=float(start2[3]), start_y=float(start2[4]),
        bounds_ok=all(log.paper_bound_ok for log in logs), first_bound_ok=bool(first_ok),
        max_excursion=float(max((max(log.excursion) for log in logs), default=0.0)),
        seconds=time.perf_counter() - wall,
    )  # fmt: skip


def _sweep_task(args: tuple) -> SweepPoint:
    return sweep_point(*args)


def fig8_sweep(
    ks: Sequence[float] = FIG8_KS,
    etas: Sequence[float] = FIG8_ETAS,
    *,
    part1_eta: float | None = None,
    cap: int = FIG8_CAP,
    part1_cap: int = FIG8_PART1_CAP,
    workers: int = 2,
) -> tuple[list[SweepPoint], float]:
    """Fig. 8: iterations of the second part versus η for every k.

    Parameters
    ----------
    ks, etas : sequence of float
    part1_eta : float, optional
        See :func:`sweep_point`.
    cap, part1_cap : int
    workers : int
        Processes of a :class:`~concurrent.futures.ProcessPoolExecutor` (1 runs in-process).

    Returns
    -------
    points : list of SweepPoint
        In the order (k, η) of the arguments (deterministic whatever the worker count).
    wall_seconds : float
    """
    tasks = [(float(k), float(e), part1_eta, cap, part1_cap) for k in ks for e in etas]
    wall = time.perf_counter()
    # Longest tasks first (small η) so the two workers stay balanced; results keep task order.
    order = sorted(range(len(tasks)), key=lambda i: tasks[i][1])
    if workers > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            done = list(pool.map(_sweep_task, [tasks[i] for i in order], chunksize=1))
    else:
        done = [_sweep_task(tasks[i]) for i in order]
    points: list[SweepPoint | None] = [None] * len(tasks)
    for i, p in zip(order, done, strict=True):
        points[i] = p
    return [p for p in points if p is not None], time.perf_counter() - wall


def convergence_intervals(points: Sequence[SweepPoint]) -> dict[float, dict]:
    """Per k: the converged η, their range, and the longest run of consecutive converged η."""
    out: dict[float, dict] = {}
    for k in sorted({p.k for p in points}):
        pts = sorted((p for p in points if p.k == k), key=lambda p: p.eta)
        conv = [p.eta for p in pts if p.converged]
        best: list[float] = []
        run: list[float] = []
        for p in pts:
            run = [*run, p.eta] if p.converged else []
            if len(run) > len(best):
                best = run
        out[k] = {
            "n_converged": len(conv),
            "n_total": len(pts),
            "converged_etas": conv,
            "eta_min": min(conv) if conv else None,
            "eta_max": max(conv) if conv else None,
            "longest_interval": [best[0], best[-1]] if best else None,
            "longest_interval_count": len(best),
            "statuses": {
                s: sum(p.status == s for p in pts) for s in sorted({p.status for p in pts})
            },
        }
    return out


# --------------------------------------------------------------------------------------------
# Constant versus automatic η (issue 9)

#: Inertia ratios of the law comparison (Fig. 8's and more) and distances of the example's start
#: from the goal along its diagonal (the paper's is 2√2).
LAW_KS: tuple[float, ...] = (0.0, 2.5, 3.0, 4.0, 5.0, 7.5, 10.0, 15.0, 20.0)
LAW_DISTANCES: tuple[float, ...] = (1.0, 2.0 * math.sqrt(2.0), 5.0, 10.0, 20.0, 50.0, 100.0)
LAW_DISTANCE_KS: tuple[float, ...] = (0.0, 2.5, 10.0)


@dataclass(frozen=True)
class LawPoint:
    """One plan of the example (start (0, 0, 3π/4, d/√2, d/√2), goal 0) with one step law.

    Attributes
    ----------
    law : str
        ``"auto"`` or ``"constant"``.
    eta : float
        η of the constant law (``nan`` for the automatic law).
    k, distance : float
    status : str
    heading_iterations, position_iterations : int
    rejected : int
        Candidate iterations the automatic law integrated and rejected (0 for the constant law).
    duration : float
        Motion duration of the plan [s] (ΔT = 1).
    plan_seconds : float
        Wall time to plan (a measurement, not deterministic).
    final_error : float
    """

    law: str
    eta: float
    k: float
    distance: float
    status: str
    heading_iterations: int
    position_iterations: int
    rejected: int
    duration: float
    plan_seconds: float
    final_error: float

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @property
    def iterations(self) -> int:
        return self.heading_iterations + self.position_iterations


def law_start(distance: float) -> tuple[float, ...]:
    """The example's start moved along its diagonal to ``distance`` from the goal."""
    h = distance / math.sqrt(2.0)
    return (0.0, 0.0, PAPER_START[2], h, h)


def law_point(k: float, distance: float, law: str, eta: float = PAPER_ETA) -> LawPoint:
    """Plan the example at (k, distance) with the constant law at ``eta`` or the automatic law
    (default options otherwise; ΔT = 1, tolerance 0.001 as in Section III-C)."""
    opts = PlannerOptions(eta_law=law, eta=eta, dT=PAPER_DT, tol=PAPER_TOL)
    res = plan_motion(law_start(distance), PAPER_GOAL, RobotParams(R=1.0, k=k), opts)
    its = {p.name: p for p in res.parts}
    rej = sum(p.steering.rejected for p in res.parts if p.steering is not None)
    return LawPoint(
        law=law, eta=float(eta) if law == "constant" else math.nan, k=float(k),
        distance=float(distance), status=res.status.value,
        heading_iterations=its["heading"].iterations if "heading" in its else 0,
        position_iterations=its["position"].iterations if "position" in its else 0,
        rejected=int(rej), duration=float(res.duration), plan_seconds=float(res.plan_seconds),
        final_error=float(res.final_error),
    )  # fmt: skip


def _law_task(args: tuple) -> LawPoint:
    return law_point(*args)


def law_comparison(
    ks: Sequence[float] = LAW_KS,
    distances: Sequence[float] = LAW_DISTANCES,
    distance_ks: Sequence[float] = LAW_DISTANCE_KS,
    etas: Sequence[float] = FIG8_ETAS,
    *,
    workers: int = 2,
) -> dict[str, list[LawPoint]]:
    """Constant versus automatic η on the example: a Fig. 8-style sweep of k at the paper's
    distance, and a sweep of the distance for a few k.

    For every (k, distance) the constant law runs at every η of ``etas`` (so that its best η,
    the converged one with the shortest motion, is known: a user of the constant law would have
    to find it by such a scan) and the automatic law runs once with default options.

    Returns
    -------
    dict
        ``"k"`` and ``"distance"``: lists of :class:`LawPoint`, the constant-law points of each
        (k, distance) first, then the automatic one, in a deterministic order.
    """
    grids = {
        "k": [(float(k), PAPER_DISTANCE) for k in ks],
        "distance": [(float(k), float(d)) for k in distance_ks for d in distances],
    }
    out: dict[str, list[LawPoint]] = {}
    for name, grid in grids.items():
        tasks = [(k, d, "constant", float(e)) for k, d in grid for e in etas]
        tasks += [(k, d, "auto", PAPER_ETA) for k, d in grid]
        if workers > 1:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                pts = list(pool.map(_law_task, tasks, chunksize=2))
        else:
            pts = [_law_task(t) for t in tasks]
        out[name] = pts
    return out


def law_summary(points: Sequence[LawPoint]) -> list[dict]:
    """Per (k, distance): the constant law at the paper's η = 0.6, the constant law at its best
    η (converged, shortest motion), the automatic law, and the duration ratios."""
    rows = []
    keys = dict.fromkeys((p.k, p.distance) for p in points)
    for k, d in keys:
        here = [p for p in points if p.k == k and p.distance == d]
        auto = next(p for p in here if p.law == "auto")
        const = [p for p in here if p.law == "constant"]
        paper = min(const, key=lambda p: abs(p.eta - PAPER_ETA))
        conv = [p for p in const if p.converged]
        best = min(conv, key=lambda p: (p.duration, p.eta)) if conv else None
        rows.append({
            "k": k, "distance": d, "auto": asdict(auto), "constant_paper_eta": asdict(paper),
            "constant_best": asdict(best) if best else None,
            "constant_converged_etas": [p.eta for p in conv],
            "ratio_to_paper_eta": auto.duration / paper.duration
            if paper.converged and auto.converged else None,
            "ratio_to_best": auto.duration / best.duration if best and auto.converged else None,
        })  # fmt: skip
    return rows


PAPER_DISTANCE = math.hypot(PAPER_START[3], PAPER_START[4])


# --------------------------------------------------------------------------------------------
# The claims table


@dataclass(frozen=True)
class Claim:
    """One row of the paper-versus-ours table."""

    claim: str
    paper: str
    ours: str
    agree: bool
    explanation: str = ""


def _fmt(x: float, nd: int = 3) -> str:
    return f"{x:.{nd}g}" if abs(x) < 1e-3 and x != 0 else f"{x:.{nd}f}"


def _heading_claims(h: PartMetrics, eta_analysis: dict) -> list[Claim]:
    """Part 1 of Section III-C: the iteration count and the end point."""
    rows: list[Claim] = []
    lo, hi = eta_analysis["eta_interval_for_five_iterations"]
    five = eta_analysis["five_iteration_etas"]
    five_txt = (
        f"in our runs η ∈ [{five[0]['eta']:.2f}, {five[-1]['eta']:.2f}] gives five iterations"
        if five
        else "no scanned η gives five iterations"
    )
    ratios = h.contraction
    rows.append(Claim(
        "Part 1: \"after five iterations\" |ψ − ψf| < 0.001 (k = 2.5, η = 0.6)",
        str(PAPER_HEADING_ITERATIONS), f"{h.iterations} (error {_fmt(h.errors[-1])})",
        h.iterations == PAPER_HEADING_ITERATIONS,
        "A constant-η law multiplies the ψ error by exactly (1 − η) per iteration in the nilpotent "
        f"approximation; from 3π/4 it needs ≥ log(0.001/(3π/4))/log(0.4) = "
        f"{eta_analysis['nilpotent_bound_real']:.2f}, i.e. "
        f"{eta_analysis['nilpotent_iterations_at_paper_eta']} iterations at η = 0.6. Our measured "
        f"per-iteration ratios on the original model are {min(ratios):.3f}–{max(ratios):.3f} "
        f"(1 − η = 0.4). Five iterations need η ∈ [{lo:.3f}, {hi:.3f}) in the approximation; "
        f"{five_txt}. So 'five' is inconsistent with η = 0.6 (or counts differently).",
    ))  # fmt: skip
    best = eta_analysis["best_match"]
    ex, ey = h.end_state[3], h.end_state[4]
    a5 = eta_analysis["state_after_five_iterations_at_paper_eta"]
    fives = "; ".join(f"η = {q['eta']:.2f}: ({q['end_x']:.2f}, {q['end_y']:.2f})" for q in five)
    expl_xy = (
        f"Coarse scan η = 0.30…1.00 step 0.01 of the first part (k = 2.5, nothing else changed): "
        f"the closest end point is ({best['end_x']:.3f}, {best['end_y']:.3f}) at η = "
        f"{best['eta']:.2f} ({best['iterations']} iterations), distance "
        f"{best['distance_to_paper']:.3f} from (1.51, 2.85). End points of the five-iteration η: "
        f"{fives or 'none'}. After five iterations at η = 0.6 we are at "
        f"({a5[3]:.3f}, {a5[4]:.3f}). "
        + (f"The paper's end point is reproduced (to {best['distance_to_paper']:.3f}) only by "
           f"η = {best['eta']:.2f}, which takes {best['iterations']} iterations, not five: no "
           "single η reproduces both the iteration count and the end point."
           if best["distance_to_paper"] < 0.02 else
           "No η of the scan reproduces the end point closely.")
    )  # fmt: skip
    rows.append(Claim("Part 1: x changes from 2.0 to", "1.51", f"{ex:.3f}",
                      abs(ex - 1.51) < 0.01, expl_xy))  # fmt: skip
    rows.append(Claim("Part 1: y changes from 2.0 to", "2.85", f"{ey:.3f}",
                      abs(ey - 2.85) < 0.01, "See the row above (same scan)."))  # fmt: skip
    return rows


def _position_claims(example: ExampleRun, eta_analysis: dict) -> list[Claim]:
    """Part 2 of Section III-C: the iteration count, the contact angles and ψ at iteration ends,
    and the decreasing changes."""
    h, p = example.heading, example.position
    assert h is not None and p is not None
    rows: list[Claim] = []
    d0 = p.errors[0]
    nb = contraction_iterations(PAPER_ETA, d0, PAPER_TOL)
    from_paper = eta_analysis.get("position_from_paper_point")
    rows.append(Claim(
        "Part 2: \"after ten iterations\" the position error < 0.001 (η = 0.6)",
        str(PAPER_POSITION_ITERATIONS), f"{p.iterations} (error {_fmt(p.errors[-1])})",
        p.iterations == PAPER_POSITION_ITERATIONS,
        f"Our part 2 starts at distance {d0:.3f} (not the paper's "
        f"{math.hypot(*PAPER_PART1_END_XY):.3f}); the (1 − η) contraction alone needs ≥ {nb} "
        f"iterations from there; the measured first ratios "
        f"{', '.join(f'{r:.2f}' for r in p.contraction[:4])} are slower than 0.4 (the nilpotent "
        "approximation is poor far from the goal), the last ones ≈ "
        f"{p.contraction[-1]:.2f}."
        + (f" Started from the paper's part-1 end (0, 0, 0, 1.51, 2.85) instead, part 2 takes "
           f"{from_paper['iterations']} iterations ({from_paper['status']})."
           if from_paper else ""),
    ))  # fmt: skip
    cmax = max(example.max_abs_contact_integer_times, h.max_abs_contact_at_ends,
               p.max_abs_contact_at_ends)  # fmt: skip
    rows.append(Claim(
        "ϑ, ϕ are zero at the end of each iteration (integer times), both parts",
        "0", f"max |ϑ|, |ϕ| = {cmax:.1e}", cmax < 1e-9,
        "Measured on the integrated circle paths before the loop re-closes them, and on "
        "plan.sample at integer times.",
    ))  # fmt: skip
    rows.append(Claim(
        "ψ keeps zero values at the end of each iteration (integer times) in part 2",
        "0", f"max |ψ| at iteration ends = {example.max_abs_psi_iteration_ends_part2:.1e} "
        f"(drift within part 2 {p.max_abs_psi_drift_at_ends:.1e})",
        p.max_abs_psi_drift_at_ends < 1e-9
        and example.max_abs_psi_iteration_ends_part2 < PAPER_TOL,
        "ψ at iteration ends is the part-1 residual (below the 0.001 tolerance); the figure "
        "eight leaves it unchanged to rounding. Time convention: the library's figure eight is "
        "two circles of ΔT each (2ΔT per iteration), so at the odd integer times (middle of a "
        f"figure eight) |ψ| reaches {example.max_abs_psi_integer_times_part2:.2f}; the paper's "
        "'integer moments' suggest one iteration per ΔT (circles of ΔT/2), which only rescales "
        "time: the paths do not depend on ΔT (r ∝ ω).",
    ))  # fmt: skip
    rows.append(Claim(
        "The magnitude of the change of the state decreases as the robot approaches the target",
        "decreasing",
        f"part 1 {'decreasing' if h.change_decreasing else 'not monotone'}, part 2 "
        f"{'decreasing' if p.change_decreasing else 'not monotone'} (‖Δx‖ per iteration: "
        f"{h.change_norms[0]:.3f}→{h.change_norms[-1]:.1e}; {p.change_norms[0]:.3f}→"
        f"{p.change_norms[-1]:.1e})",
        h.change_decreasing and p.change_decreasing,
        "" if h.change_decreasing and p.change_decreasing else
        "Per-iteration norms are listed in data.json (examples.*.heading/position.change_norms).",
    ))  # fmt: skip
    return rows


def _k10_claims(k10_05: ExampleRun, k10_06: ExampleRun, scaling: dict) -> list[Claim]:
    """k = 10 with η = 0.5 and 0.6, and how the input magnitude scales with η."""
    rows: list[Claim] = []
    q5, q6 = k10_05.position, k10_06.position
    it5 = f"{q5.iterations} ({q5.status})" if q5 else k10_05.status
    it6 = f"{q6.iterations} ({q6.status})" if q6 else k10_06.status
    rows.append(Claim(
        "k = 10: η = 0.5 converges", "converges", f"{k10_05.status}, part 2 {it5} iterations",
        k10_05.converged, "",
    ))  # fmt: skip
    rows.append(Claim(
        "k = 10: η = 0.6 does not converge (η must be decreased from 0.6 to 0.5)",
        "does not converge", f"{k10_06.status}, part 2 {it6} iterations",
        not k10_06.converged,
        "" if not k10_06.converged else
        "With the stated algorithm (constant η, tolerance 0.001) η = 0.6 converges for k = 10 "
        "in our runs; see also the Fig. 8 sweep for k = 10 in sweep.csv. The paper's statement "
        "may refer to its iteration cap or to a different convergence test, which it does not give.",
    ))  # fmt: skip
    if q5 and q6:
        rows.append(Claim(
            "k = 10: decreasing η (0.6 → 0.5) increases the number of iterations",
            "more iterations at 0.5", f"{q5.iterations} at η = 0.5 vs {q6.iterations} at 0.6",
            q5.iterations > q6.iterations,
            "" if q5.iterations > q6.iterations else
            "At k = 10 the approximation is poor far from the goal: with η = 0.6 the early "
            f"iterations barely reduce the distance (ratios "
            f"{', '.join(f'{r:.2f}' for r in q6.contraction[:4])}), with η = 0.5 faster "
            f"({', '.join(f'{r:.2f}' for r in q5.contraction[:4])}).",
        ))  # fmt: skip
    rows.append(Claim(
        "The input magnitude is directly proportional to η",
        f"r(0.5)/r(0.6) = {scaling['eta_ratio']:.3f}",
        f"part 1 {scaling['heading_r_ratio']:.3f}, part 2 {scaling['position_r_ratio']:.3f}",
        abs(scaling["heading_r_ratio"] - scaling["eta_ratio"]) < 1e-6,
        f"By (32)-(38) r ∝ √η (√(5/6) = {scaling['sqrt_eta_ratio']:.3f}) and by (41)-(55) "
        f"r ∝ ∛η (∛(5/6) = {scaling['cbrt_eta_ratio']:.3f}); smaller η still gives smaller "
        "circles, as the paper says, but not proportionally.",
    ))  # fmt: skip

    return rows


def _fig8_claims(sweep: Sequence[SweepPoint], sweep_fixed: Sequence[SweepPoint]) -> list[Claim]:
    """Fig. 8: the convergence interval of η against k."""
    rows: list[Claim] = []

    def edges(points: Sequence[SweepPoint]) -> tuple[list[float], dict[float, dict]]:
        iv = convergence_intervals(points)
        ks = sorted(iv)
        return [
            (iv[k]["longest_interval"] or [0.0, 0.0])[1] for k in ks
        ], iv  # upper ends of the longest converged η-interval, in k order

    def edges_txt(points: Sequence[SweepPoint]) -> str:
        iv = convergence_intervals(points)
        return ", ".join(
            f"k = {k:g}: {iv[k]['n_converged']}/{iv[k]['n_total']}"
            + (f" [{iv[k]['longest_interval'][0]:.2f}, {iv[k]['longest_interval'][1]:.2f}]"
               if iv[k]["longest_interval"] else "")
            for k in sorted(iv)
        )  # fmt: skip

    up_fixed, _ = edges(sweep_fixed)
    up_shared, _ = edges(sweep)
    shrink_fixed = all(b <= a for a, b in itertools.pairwise(up_fixed))
    shrink_shared = all(b <= a for a, b in itertools.pairwise(up_shared))
    strict_fixed = all(b < a for a, b in itertools.pairwise(up_fixed))
    rows.append(Claim(
        "Fig. 8: the η-interval of convergence shrinks as k grows",
        "shrinking",
        f"part 1 at η = 0.6: {edges_txt(sweep_fixed)}; same η in both parts: "
        f"{edges_txt(sweep)}",
        shrink_fixed,
        ("Upper end of the converged η-interval (cap 100) is non-increasing in k"
         + (" (strictly)" if strict_fixed else " (ties at the 0.04 grid)")
         + " when the second part starts from the same point for every η. ")
        + ("With the same η in both parts the same holds. " if shrink_shared else
           "With the same η in both parts k = 0 loses the high η because its first part "
           "stops (status 'singular': the heading circle of radius √(η|Δψ|/π) reaches the "
           "singular line for |2k − 1| = 1), not because the second part fails. ")
        + "The lower end is set by the iteration cap (η = 0.04 needs ≈ 190 iterations), "
        "not by divergence.",
    ))  # fmt: skip
    return rows


def _k10_edge_evidence(sweep: Sequence[SweepPoint]) -> str:
    """Where η = 0.6 sits in the k = 10 sweep (evidence for the k = 10, η = 0.6 row)."""
    k10 = {s.eta: s for s in sweep if s.k == 10.0}
    k10_txt = ""
    if k10:
        conv10 = sorted(e for e, s in k10.items() if s.converged)
        nxt = [e for e in sorted(k10) if conv10 and e > conv10[-1]]
        k10_txt = (
            (
                f" In the sweep (k = 10, same η in both parts) the largest converging η is "
                f"{conv10[-1]:.2f}"
                + (f" and η = {nxt[0]:.2f} is {k10[nxt[0]].status}" if nxt else "")
                + ": η = 0.6 sits at the edge of the convergence interval, so the paper's "
                "'0.6 fails' is consistent with an edge slightly lower than ours."
            )
            if conv10
            else ""
        )
    return k10_txt


def _bound_claims(
    h: PartMetrics, p: PartMetrics, sweep: Sequence[SweepPoint], sweep_fixed: Sequence[SweepPoint]
) -> list[Claim]:
    """The hemisphere bounds (39)-(40), (57): hold in the example, guard the singularity only."""
    rows: list[Claim] = []
    allpts = list(sweep) + list(sweep_fixed)
    viol = [s for s in allpts if not s.bounds_ok]
    sing_ok = [s for s in allpts if s.bounds_ok and "singular" in (s.status, s.part1_status)]
    rows.append(Claim(
        "Hemisphere bounds (39)-(40), (57) hold in the example",
        "hold", f"part 1 {'hold' if h.bounds_ok else 'violated'}, part 2 "
        f"{'hold' if p.bounds_ok else 'violated'}; max |ϑ|, |ϕ| on the path "
        f"{max(h.max_excursion, p.max_excursion):.3f} < π/2",
        h.bounds_ok and p.bounds_ok, "",
    ))  # fmt: skip
    rows.append(Claim(
        "Which η of the sweep violate the bounds (39), (57) (the paper: they guard the "
        "singularity, not convergence)", "not stated",
        f"{len(viol)} of {len(allpts)} sweep points violate them"
        + (": " + ", ".join(f"(k={s.k:g}, η={s.eta:.2f})" for s in viol[:8]) if viol else ""),
        True,
        "Non-converged points that satisfy the bounds show that the bounds are unrelated to "
        f"convergence: {sum((not s.converged) and s.bounds_ok for s in allpts)} such points.",
    ))  # fmt: skip
    rows.append(Claim(
        "If η satisfies (39) / (57) the contact point stays in the lower hemisphere",
        "guaranteed",
        f"{len(sing_ok)} sweep points satisfy the bounds but a circle reaches |ϕ| ≥ π/2"
        + (": " + ", ".join(sorted({f"(k={s.k:g}, η={s.eta:.2f})" for s in sing_ok})) if sing_ok
           else ""),
        not sing_ok,
        "" if not sing_ok else
        "The text bounds |ϑ|, |ϕ| by r/ω, but the circle (33)-(34) passes through the start "
        "point, so |ϕ| reaches 2r/ω (the library's singular check uses the true excursion "
        "ρ(1 + |cos θ|)). With r/ω = √(η|Δψ|/(|2k − 1|π)), k = 0, |Δψ| = 3π/4: 2r/ω ≥ π/2 for "
        f"η ≥ {math.pi**3 / (16 * 0.75 * math.pi):.3f}.",
    ))  # fmt: skip
    return rows


def _gamma_claims(gamma: list[dict]) -> list[Claim]:
    """Γ of (18) tends to singular as k grows."""
    rows: list[Claim] = []
    g = {row["k"]: row for row in gamma}
    rows.append(Claim(
        "As k → ∞ the matrix Γ of (18) becomes singular",
        "singular", ", ".join(f"k = {k:g}: det Γ = {g[k]['det']:.2e}" for k in sorted(g)),
        abs(g[max(g)]["det"]) < abs(g[min(g)]["det"]),
        "",
    ))  # fmt: skip
    return rows


def build_claims(
    example: ExampleRun,
    k10_05: ExampleRun,
    k10_06: ExampleRun,
    eta_analysis: dict,
    sweep: Sequence[SweepPoint],
    sweep_fixed: Sequence[SweepPoint],
    scaling: dict,
    gamma: list[dict],
) -> list[Claim]:
    """Every number and claim of Section III-C against our result, with evidence where they differ.

    ``sweep`` is the Fig. 8 sweep with the same η in both parts, ``sweep_fixed`` the one with the
    first part at η = 0.6 (the second part then starts from the same point for every η).
    """
    h, p = example.heading, example.position
    assert h is not None and p is not None, "the paper example must run both parts"
    rows = [
        *_heading_claims(h, eta_analysis),
        *_position_claims(example, eta_analysis),
        *_k10_claims(k10_05, k10_06, scaling),
        *_fig8_claims(sweep, sweep_fixed),
    ]
    # The k = 10, η = 0.6 row gets the sweep's evidence appended.
    evidence = _k10_edge_evidence(sweep)
    for i, row in enumerate(rows):
        if row.claim.startswith("k = 10: η = 0.6 does not converge") and not row.agree:
            rows[i] = Claim(row.claim, row.paper, row.ours, row.agree, row.explanation + evidence)
    return [*rows, *_bound_claims(h, p, sweep, sweep_fixed), *_gamma_claims(gamma)]


def claims_markdown(rows: Sequence[Claim]) -> str:
    """The claims table as Markdown."""

    def esc(s: str) -> str:
        return s.replace("|", "\\|").replace("\n", " ")

    lines = ["| claim | paper | ours | agree | explanation / evidence |", "|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {esc(r.claim)} | {esc(r.paper)} | {esc(r.ours)} | {'yes' if r.agree else 'no'} "
            f"| {esc(r.explanation)} |"
        )
    return "\n".join(lines)


def sample_part(
    result: PlanResult, parts: Sequence[str], per_second: int = 100
) -> dict[str, NDArray[np.float64]]:
    """Sample the plan over the segments of the given parts (for the figures).

    Returns t, state (N, 5) and the piece kind of every sample.
    """
    segs = [s for s in result.plan.segments if s.part in parts]
    if not segs:
        return {"t": np.zeros(0), "state": np.zeros((0, 5)), "kind": np.zeros(0, dtype=object)}
    ts, kinds = [], []
    for seg in segs:
        t0 = seg.t0
        for piece in seg.pieces:
            n = max(2, math.ceil(piece.duration * per_second) + 1)
            tt = np.linspace(t0, t0 + piece.duration, n)
            # Stay inside the piece so sample() does not pick the next one at the boundary.
            tt[-1] = np.nextafter(tt[-1], -np.inf)
            ts.append(tt)
            kinds.append(np.full(n, piece.kind, dtype=object))
            t0 += piece.duration
    t = np.concatenate(ts)
    return {"t": t, "state": result.plan.sample(t).state, "kind": np.concatenate(kinds)}


__all__ = [
    "FIG8_ETAS",
    "FIG8_KS",
    "HALF_PI",
    "LAW_DISTANCES",
    "LAW_DISTANCE_KS",
    "LAW_KS",
    "PAPER_START",
    "Claim",
    "ExampleRun",
    "LawPoint",
    "PartMetrics",
    "SweepPoint",
    "build_claims",
    "claims_markdown",
    "contraction_iterations",
    "convergence_intervals",
    "eta_interval_for_iterations",
    "fig8_sweep",
    "gamma_conditioning",
    "heading_eta_analysis",
    "heading_eta_scan",
    "input_scaling",
    "law_comparison",
    "law_point",
    "law_start",
    "law_summary",
    "part_metrics",
    "run_example",
    "sample_part",
    "sweep_point",
]
