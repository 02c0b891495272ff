"""Time planning (Section III-B, comment 2): the fastest execution of a planned path within the
robot's limits (TOPP-RA over one object per limit), or the uniform slow-down."""

from .limits import (
    CONE_FACETS,
    DISC,
    LIMITS,
    FrictionCone,
    PathRates,
    RotorSpeedLimit,
    RotorTorqueLimit,
    TimeLimits,
)
from .options import FORCE_MARGIN, FRICTION_MARGIN, SPEED_MARGIN, TIME_LAWS, TimingOptions
from .retime import ACTIVE_RATIO, GRID_DENSITY, BindingSeries, RetimedPiece, StretchLaw, retime
from .time_plan import REPORT_POINTS, TimePlan, time_plan, time_plan_report
from .uniform import DEMAND_STEP, TIME_SCALES, UniformChoice, demand_of, plan_demand, uniform_choice

__all__ = [
    "ACTIVE_RATIO",
    "CONE_FACETS",
    "DEMAND_STEP",
    "DISC",
    "FORCE_MARGIN",
    "FRICTION_MARGIN",
    "GRID_DENSITY",
    "LIMITS",
    "REPORT_POINTS",
    "SPEED_MARGIN",
    "TIME_LAWS",
    "TIME_SCALES",
    "BindingSeries",
    "FrictionCone",
    "PathRates",
    "RetimedPiece",
    "RotorSpeedLimit",
    "RotorTorqueLimit",
    "StretchLaw",
    "TimeLimits",
    "TimePlan",
    "TimingOptions",
    "UniformChoice",
    "demand_of",
    "plan_demand",
    "retime",
    "time_plan",
    "time_plan_report",
    "uniform_choice",
]
