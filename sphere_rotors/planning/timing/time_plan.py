"""The execution timing of a plan: the time-optimal law or the uniform one, as a result with a
status (never an exception for an infeasible plan), and its report as plain data."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..params import check_positive
from ..plan import Plan
from ..results import Ended
from ..schema import option_named
from ..status import Status
from .limits import LIMITS, TimeLimits
from .options import TimingOptions
from .retime import GRID_DENSITY, BindingSeries, retime
from .uniform import UniformChoice, uniform_choice

#: Largest number of points of the binding series in the report.
REPORT_POINTS = 4000


@dataclass(frozen=True)
class TimePlan(Ended):
    """A plan with its execution timing: how the timing ended (:class:`Ended`: ``status`` ``ok``
    or ``infeasible``; the ``message`` names the binding limit when infeasible) and the timing.

    Attributes
    ----------
    law : str
        ``"optimal"`` or ``"uniform"``.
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


#: How a report names a time law: ``optimal`` is the time-optimal timing of the path (TOPP-RA),
#: not the minimum-time planner; ``uniform`` the plan slowed down by one factor.
LAW_LABELS = {"optimal": "time-optimal", "uniform": "uniform"}


def motion_seconds(seconds: float) -> str:
    """Seconds of executed motion as every report prints them (``play``, ``validate``, the
    reports, the demo): three decimals, a millisecond (two control steps of 0.5 ms)."""
    return f"{seconds:.3f}"


def time_plan(
    plan: Plan,
    limits: TimeLimits,
    law: str = "optimal",
    *,
    time_scale: float | None = None,
    density: float = GRID_DENSITY,
) -> TimePlan:
    """The execution timing of ``plan`` under ``limits``.

    Parameters
    ----------
    plan : Plan
        The planned path (any timing law; only its path is used by ``"optimal"``).
    limits : TimeLimits
        The limits with their margins (a simulated robot makes its own:
        ``SimRobot.time_limits``).
    law : str
        ``"optimal"``: time-optimal parametrisation under the limits (rest at both ends and
        where the path's tangent jumps). ``"uniform"``: the plan slowed down by one factor, the
        smallest of :data:`~sphere_rotors.planning.timing.uniform.TIME_SCALES` that fits (or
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
        A bad law, time scale or density (the message names it).
    """
    option_named(TimingOptions, "time_law").check(law)
    lim = limits
    uni = uniform_choice(plan, lim)
    empty = BindingSeries(np.zeros(0), np.zeros((0, 3)))
    if law == "uniform":
        if time_scale is not None:
            scale = check_positive("time_scale", time_scale)
            fits = all(f <= scale * (1 + 1e-12) for f in uni.factors.values())
            worst = max(uni.factors, key=uni.factors.__getitem__)
            status = Status.OK if fits else Status.INFEASIBLE
            msg = (
                f"uniform factor {scale:g} given"
                if fits
                else f"uniform factor {scale:g} given, but {worst} needs {uni.factors[worst]:.3g}"
            )
            return TimePlan(law="uniform", status=status, message=msg,
                            binding_limit=None if fits else worst, plan=plan, time_scale=scale,
                            source=plan, limits=lim, binding=empty, uniform=uni)  # fmt: skip
        status = Status.OK if uni.fits else Status.INFEASIBLE
        return TimePlan(law="uniform", status=status, message=uni.message,
                        binding_limit=None if uni.fits else uni.binding, plan=plan,
                        time_scale=uni.scale, source=plan, limits=lim, binding=empty,
                        uniform=uni)  # fmt: skip
    retimed, series, cause = retime(plan, lim, density=density)
    if retimed is None:
        msg = f"{Status.INFEASIBLE.message}: {cause} binds"
        return TimePlan(law="optimal", status=Status.INFEASIBLE, message=msg, binding_limit=cause,
                        plan=plan, time_scale=uni.scale, source=plan, limits=lim, binding=series,
                        uniform=uni)  # fmt: skip
    msg = (
        f"time-optimal: {motion_seconds(retimed.duration)} s of motion (uniform factor {uni.scale:g}: "
        f"{uni.scale * plan.duration:.4g} s)"
    )
    return TimePlan(law="optimal", status=Status.OK, message=msg, binding_limit=None,
                    plan=retimed, time_scale=1.0, source=plan, limits=lim, binding=series,
                    uniform=uni)  # fmt: skip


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
        "margins": {lim.setting: lim.margin for lim in tp.limits},
        "limits": {lim.value_key: lim.value for lim in tp.limits},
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
