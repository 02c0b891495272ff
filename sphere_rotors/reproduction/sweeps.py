"""The sweeps of the reproduction: Fig. 8 (iterations of the second part versus η and k) and the
constant versus the automatic η law over k and the distance, run serially or on the batch's
Dask engine (a local cluster of ``workers`` processes)."""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

from ..batch.engine import dask_client, run_on_dask
from ..planning.params import RobotParams
from ..planning.planner import plan_motion
from ..planning.planner_options import PlannerOptions
from ..planning.steering import (
    SteeringOptions,
    heading_paper_bound,
    position_paper_bound,
    steer_heading,
    steer_position,
)
from .example import (
    FIG8_CAP,
    FIG8_ETAS,
    FIG8_KS,
    FIG8_PART1_CAP,
    PAPER_DT,
    PAPER_ETA,
    PAPER_GOAL,
    PAPER_START,
    PAPER_TOL,
)


def parallel_map(
    fn: Callable[[Any], Any],
    tasks: Sequence[Any],
    workers: int,
    prefix: str,
    client: Any = None,
) -> list:
    """``[fn(t) for t in tasks]`` in task order, whatever the order in which they finish: on
    ``client`` (a Dask client of the batch engine, :mod:`sphere_rotors.batch.engine`), else on a
    local cluster of ``workers`` processes, or serially for ``workers`` 1. A task that raises
    raises here."""
    if client is None and (workers <= 1 or len(tasks) <= 1):
        return [fn(t) for t in tasks]
    with contextlib.ExitStack() as stack:
        if client is None:
            client = stack.enter_context(dask_client(None, min(workers, len(tasks)),
                                                     dashboard=False))  # fmt: skip
        out: list = [None] * len(tasks)
        for i, result, exc in run_on_dask(client, fn, tasks, prefix=prefix, retries=0):
            if exc is not None:
                raise exc
            out[i] = result
    return out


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
    client: Any = None,
) -> tuple[list[SweepPoint], float]:
    """Fig. 8: iterations of the second part versus η for every k.

    Parameters
    ----------
    ks, etas : sequence of float
    part1_eta : float, optional
        See :func:`sweep_point`.
    cap, part1_cap : int
    workers : int
        Worker processes of a local Dask cluster (:func:`parallel_map`; 1 runs in-process).
    client : dask.distributed.Client, optional
        Run on this client instead (a script's one cluster for all its sweeps).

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
    done = parallel_map(_sweep_task, [tasks[i] for i in order], workers, "fig8", client)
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
    client: Any = None,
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
        (k, distance) first, then the automatic one, in a deterministic order. ``workers`` and
    ``client`` as for :func:`fig8_sweep`.
    """
    grids = {
        "k": [(float(k), PAPER_DISTANCE) for k in ks],
        "distance": [(float(k), float(d)) for k in distance_ks for d in distances],
    }
    out: dict[str, list[LawPoint]] = {}
    for name, grid in grids.items():
        tasks = [(k, d, "constant", float(e)) for k, d in grid for e in etas]
        tasks += [(k, d, "auto", PAPER_ETA) for k, d in grid]
        out[name] = parallel_map(_law_task, tasks, workers, f"laws-{name}", client)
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
